"""Whole 360-degree scans, the scan-source interface, and assembling samples into scans."""
import math
import threading
from dataclasses import dataclass, field
from typing import Callable, List, Optional

import numpy as np

from .protocol import Sample, to_body_angle


class LidarError(Exception):
    """A LiDAR that cannot deliver scans."""


class LidarTimeoutError(LidarError, TimeoutError):
    """No whole scan within the timeout."""


class LidarDisconnectedError(LidarError, ConnectionError):
    """The port failed (read error, closed, or silent): the driver reconnects, or fails with it."""


@dataclass(frozen=True, eq=False)
class LaserScan:
    """One revolution, body frame (REP-103: x forward, y left, angles counter-clockwise).

    ``angles`` (rad, [-pi, pi), ascending), ``ranges`` (m, NaN where the sensor had no return),
    ``quality`` (0..63 for an RPLIDAR, 0 when unknown), float32/uint8 arrays of equal length,
    read-only. ``timestamp`` is the host's monotonic time when the scan was completed."""

    angles: np.ndarray
    ranges: np.ndarray
    quality: np.ndarray
    timestamp: float
    counters: dict = field(default_factory=dict)  # the source's reject counters when emitted
    sample_times: Optional[np.ndarray] = None  # host time of each sample (float64), when the source knows

    def __post_init__(self):
        n = len(self.angles)
        if len(self.ranges) != n or len(self.quality) != n:
            raise ValueError(f"LaserScan arrays differ in length: {n}, {len(self.ranges)}, {len(self.quality)}")
        if self.sample_times is not None and len(self.sample_times) != n:
            raise ValueError(f"LaserScan sample_times has {len(self.sample_times)} entries for {n} samples")
        for arr in (self.angles, self.ranges, self.quality, self.sample_times):
            if arr is not None:
                arr.setflags(write=False)

    def __len__(self) -> int:
        return len(self.angles)

    def points(self) -> np.ndarray:
        """[N, 2] x, y (m) of the valid returns."""
        ok = np.isfinite(self.ranges)
        r, a = self.ranges[ok].astype(np.float64), self.angles[ok].astype(np.float64)
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)

    def point_times(self) -> Optional[np.ndarray]:
        """[N] the sample time of each of ``points()``, or None when the source gave none."""
        if self.sample_times is None:
            return None
        return self.sample_times[np.isfinite(self.ranges)]


def make_scan(angles, ranges, quality=None, timestamp: float = 0.0, counters=None, sample_times=None) -> LaserScan:
    """A LaserScan from array-likes, sorted by angle."""
    a = np.asarray(angles, dtype=np.float32)
    r = np.asarray(ranges, dtype=np.float32)
    q = np.zeros(len(a), dtype=np.uint8) if quality is None else np.asarray(quality, dtype=np.uint8)
    order = np.argsort(a, kind="stable")
    t = None if sample_times is None else np.asarray(sample_times, dtype=np.float64)[order]
    return LaserScan(a[order], r[order], q[order], timestamp, dict(counters or {}), t)


class ScanAssembler:
    """Collects samples into scans at every start flag. The samples before the first start flag
    are dropped (``partial_scans``); scans with fewer than ``min_samples`` are dropped
    (``short_scans``); ``invalid_distance`` counts samples without a return (kept as NaN). A scan
    with fewer than ``min_returns`` returns is dropped too (``blind_scans``): a sensor that sees
    nothing all round (a dead laser, a covered window) must not read as an empty world, so its
    scans stop coming and the navigator's scan timeout stops the car.

    Each sample gets its time (``LaserScan.sample_times``): the head turns at a steady rate, so
    the samples of a revolution are spread evenly, by index, between the previous revolution's
    completion and this one's (the first scan after a reset spreads them over the samples' own
    read times, the best it knows)."""

    def __init__(self, mount_yaw_rad: float = 0.0, min_samples: int = 10, max_range_m: float = math.inf,
                 min_returns: int = 1):
        self.mount_yaw_rad = mount_yaw_rad
        self.min_samples = min_samples
        self.max_range_m = max_range_m
        self.min_returns = min_returns
        self._cur = None  # type: Optional[List[Sample]]
        self._cur_first = None  # type: Optional[float]  # read time of the current revolution's first sample
        self._last_end = None  # type: Optional[float]  # completion time of the previous revolution
        self._skipping = False
        self.counters = {"scans": 0, "partial_scans": 0, "short_scans": 0, "invalid_distance": 0,
                         "blind_scans": 0}

    def reset(self) -> None:
        self._cur = None
        self._cur_first = self._last_end = None
        self._skipping = False

    def add(self, samples: List[Sample], timestamp: float, extra_counters=None) -> List[LaserScan]:
        scans = []
        for s in samples:
            if s.start:
                if self._cur is not None:
                    if len(self._cur) >= self.min_samples:
                        scan = self._emit(self._cur, timestamp, extra_counters)
                        if scan is not None:
                            scans.append(scan)
                    else:
                        self.counters["short_scans"] += 1
                    self._last_end = timestamp
                elif self._skipping:
                    self.counters["partial_scans"] += 1
                    self._skipping = False
                self._cur = []
                self._cur_first = timestamp
            elif self._cur is None:
                self._skipping = True
                continue
            self._cur.append(s)
        return scans

    def _emit(self, samples: List[Sample], timestamp: float, extra_counters) -> Optional[LaserScan]:
        n = len(samples)
        angles = np.empty(n, dtype=np.float64)
        ranges = np.empty(n, dtype=np.float64)
        quality = np.empty(n, dtype=np.uint8)
        invalid = 0
        for i, s in enumerate(samples):
            angles[i] = to_body_angle(s.angle_deg, self.mount_yaw_rad)
            r = s.distance_mm / 1000.0
            if s.distance_mm == 0 or r > self.max_range_m:
                r = math.nan
                invalid += 1
            ranges[i] = r
            quality[i] = s.quality
        self.counters["invalid_distance"] += invalid
        if n - invalid < self.min_returns:
            self.counters["blind_scans"] += 1
            return None
        self.counters["scans"] += 1
        begin = self._last_end if self._last_end is not None else self._cur_first
        times = begin + (np.arange(n) + 0.5) / n * (timestamp - begin)
        counters = dict(self.counters)
        counters.update(extra_counters or {})
        return make_scan(angles, ranges, quality, timestamp, counters, times)


class ScanSource:
    """Base of LiDAR drivers: a background reader keeps the latest whole scan; ``read_scan``
    waits for the next one and raises the reader's exception (as LidarError) in the caller."""

    name = "lidar"

    def __init__(self, clock: Callable[[], float]):
        self._clock = clock
        self._cond = threading.Condition()
        self._latest = None  # type: Optional[LaserScan]
        self._seq = 0
        self._consumed = 0
        self._fatal = None  # type: Optional[BaseException]
        self._stop = threading.Event()
        self._thread = None  # type: Optional[threading.Thread]

    # backend: start the device (called in the caller's thread), read loop body, stop the device
    def _start_device(self) -> None:
        raise NotImplementedError

    def _read_some(self) -> List[LaserScan]:
        raise NotImplementedError

    def _stop_device(self) -> None:
        raise NotImplementedError

    def open(self) -> "ScanSource":
        if self._thread is None:
            self._stop.clear()  # before starting: a driver may abort its start-up on a set stop event
            self._start_device()
            self._thread = threading.Thread(target=self._run, name="lidar " + self.name, daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self._thread = None
            self._stop_device()

    def __enter__(self) -> "ScanSource":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def latest_scan(self) -> Optional[LaserScan]:
        return self._latest

    @property
    def error(self) -> Optional[BaseException]:
        return self._fatal

    def read_scan(self, timeout: float = 1.0) -> LaserScan:
        """The newest whole scan not yet returned by read_scan (older unread ones are skipped),
        waiting up to ``timeout`` s for one; LidarTimeoutError after that."""
        deadline = self._clock() + timeout
        with self._cond:
            while self._seq == self._consumed:
                self._raise_fatal()
                remaining = deadline - self._clock()
                if remaining <= 0:
                    raise LidarTimeoutError(f"{self.name}: no whole scan within {timeout:.2f} s")
                self._cond.wait(min(remaining, 0.05))
            self._consumed = self._seq
            return self._latest

    def _raise_fatal(self) -> None:
        if self._fatal is not None:
            raise LidarError(f"{self.name}: reader failed: {self._fatal!r}") from self._fatal

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                for scan in self._read_some():
                    with self._cond:
                        self._latest = scan
                        self._seq += 1
                        self._cond.notify_all()
        except BaseException as exc:  # noqa: BLE001 - handed to read_scan
            self._fatal = exc
            with self._cond:
                self._cond.notify_all()
