"""An emulated RPLIDAR A1/A2: answers STOP, RESET, SCAN, GET_INFO and GET_HEALTH, and streams
5-byte scan samples at ``samples_per_rev * rev_hz`` per second while scanning.

Its state comes from a callback ``scan_fn(now) -> LidarState``: ranges (m, NaN/inf/<=0 for no
return) at body-frame angles (rad, REP-103, counter-clockwise), and the ``stamp`` of the
simulation step they belong to. The emulator's watchdog: when ``stamp`` has not advanced for
``watchdog_s`` (1 s; the simulation stalled) it stops sending samples rather than replay a stale
world to the car, and resumes when the stamp moves again.

By default the callback is sampled once per revolution, at its start. With ``live=True`` it is
sampled for every batch of samples sent (every few milliseconds), so each sample carries the
state of the moment it goes out, as the real sensor's spinning head measures each one in turn
(the twin's hardware-in-the-loop run uses this: a moving car then sees the scan distortion and
age the real one sees, not a whole revolution's worth of extra delay).
"""
import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numpy as np

from deploy.lidar.protocol import (
    CMD_GET_HEALTH,
    CMD_GET_INFO,
    CMD_RESET,
    CMD_SCAN,
    CMD_STOP,
    MODE_SINGLE,
    SCAN_DESCRIPTOR,
    SYNC,
    TYPE_HEALTH,
    TYPE_INFO,
    DeviceHealth,
    DeviceInfo,
    encode_descriptor,
    encode_health,
    encode_info,
    encode_sample,
)

from .device import EmulatedDevice
from .links import ByteLink

log = logging.getLogger(__name__)

RESET_BANNER = b"RP LIDAR System.\r\nFirmware Ver 1.29 - rc9, HW Ver 7\r\nModel: 18\r\n"


@dataclass(frozen=True)
class LidarState:
    angles: Sequence[float]  # rad, body frame
    ranges: Sequence[float]  # m
    stamp: float  # simulation time of this state


class EmulatedRPLidar(EmulatedDevice):
    device_name = "emulated RPLIDAR"

    def __init__(
        self,
        link: ByteLink,
        scan_fn: Callable[[float], LidarState],
        samples_per_rev: int = 360,
        rev_hz: float = 10.0,
        watchdog_s: float = 1.0,
        info: Optional[DeviceInfo] = None,
        health: Optional[DeviceHealth] = None,
        mount_yaw_rad: float = 0.0,
        quality: int = 47,
        clock: Callable[[], float] = time.monotonic,
        live: bool = False,
    ):
        super().__init__()
        if samples_per_rev < 2 or not rev_hz > 0 or not watchdog_s > 0:
            raise ValueError("samples_per_rev >= 2, rev_hz > 0 and watchdog_s > 0 required")
        self.link = link
        self.scan_fn = scan_fn
        self.samples_per_rev = samples_per_rev
        self.rev_hz = rev_hz
        self.watchdog_s = watchdog_s
        self.info = info or DeviceInfo(24, (1, 29), 7, "0123456789ABCDEF0123456789ABCDEF")
        self.health = health or DeviceHealth(0, 0)
        self.mount_yaw_rad = mount_yaw_rad
        self.quality = quality
        self._clock = clock
        self.scanning = False
        self.stalled = False
        self.requests = []  # commands received, in order
        self.samples_sent = 0
        self._pending = bytearray()
        self._lock = threading.Lock()
        self._rx = bytearray()
        self._tx = bytearray()
        self._index = 0
        self._state = None  # type: Optional[LidarState]
        self._stamp_changed = 0.0
        self._rev_ranges = None
        self.live = live
        self._nearest = None  # type: Optional[tuple]  # live: (angles object, slot -> ray index)

    def _release(self) -> None:
        self.link.close()

    @property
    def url(self) -> str:
        return self.link.url

    def inject(self, data: bytes) -> None:
        """Raw bytes (garbage) to go out before the next samples."""
        with self._lock:
            self._pending.extend(data)
    # -- protocol
    def _handle_requests(self, out: bytearray) -> None:
        rx = self._rx
        while len(rx) >= 2:
            if rx[0] != SYNC:
                del rx[0]
                continue
            cmd = rx[1]
            if cmd >= 0x80:  # request with payload: A5 cmd size payload checksum
                if len(rx) < 3 or len(rx) < 4 + rx[2]:
                    return
                del rx[: 4 + rx[2]]
                self.requests.append(cmd)
                continue  # EXPRESS_SCAN and friends are not emulated
            del rx[:2]
            self.requests.append(cmd)
            if cmd == CMD_STOP:
                self.scanning = False
            elif cmd == CMD_RESET:
                self.scanning = False
                out += RESET_BANNER
            elif cmd == CMD_SCAN:
                self.scanning = True
                self._index = 0
                out += SCAN_DESCRIPTOR
            elif cmd == CMD_GET_INFO:
                out += encode_descriptor(20, MODE_SINGLE, TYPE_INFO) + encode_info(self.info)
            elif cmd == CMD_GET_HEALTH:
                out += encode_descriptor(3, MODE_SINGLE, TYPE_HEALTH) + encode_health(self.health)

    def _revolution(self, now: float) -> None:
        """Sample the state callback (at the start of each revolution; live: for every batch of
        samples): distance per sample slot."""
        state = self.scan_fn(now)
        if self._state is None or state.stamp != self._state.stamp:
            self._stamp_changed = now
        self._state = state
        angles = np.asarray(state.angles, dtype=np.float64)
        ranges = np.asarray(state.ranges, dtype=np.float64)
        n = self.samples_per_rev
        # sample slot k is at k * 360/n degrees clockwise; find the nearest state ray in body frame
        slot_cw = np.arange(n) * (360.0 / n)
        body = self.mount_yaw_rad - np.radians(slot_cw)
        if len(angles) == 0:
            self._rev_ranges = np.full(n, np.nan)
            return
        if self.live and self._nearest is not None and self._nearest[0] is state.angles:
            nearest = self._nearest[1]  # the same angles object as last time: same slot mapping
        else:
            diff = np.abs(np.angle(np.exp(1j * (body[:, None] - angles[None, :]))))
            nearest = np.argmin(diff, axis=1)
            if self.live:
                self._nearest = (state.angles, nearest)
        self._rev_ranges = ranges[nearest]

    def _samples(self, count: int) -> bytes:
        out = bytearray()
        n = self.samples_per_rev
        if self.live:
            self._revolution(self._clock())
        for _ in range(count):
            k = self._index % n
            r = float(self._rev_ranges[k])
            valid = math.isfinite(r) and 0.0 < r < 16.0
            out += encode_sample(k == 0, self.quality if valid else 0, k * 360.0 / n,
                                 r * 1000.0 if valid else 0.0)
            self._index += 1
            if self._index % n == 0:
                self._revolution(self._clock())
        return bytes(out)

    def _run(self) -> None:
        rate = self.samples_per_rev * self.rev_hz
        last = self._clock()
        owed = 0.0
        try:
            while not self._stop.is_set():
                data = self.link.read(256, 0.005)
                now = self._clock()
                out = bytearray()
                if data:
                    self._rx.extend(data)
                    was_scanning = self.scanning
                    self._handle_requests(out)
                    if self.scanning and not was_scanning:
                        self._revolution(now)
                        owed = 0.0
                if self.scanning:
                    owed += (now - last) * rate
                    stalled = now - self._stamp_changed > self.watchdog_s
                    if stalled != self.stalled:
                        self.stalled = stalled
                        log.info("emulated RPLIDAR: state %s", "stale: samples paused" if stalled else "fresh again")
                    if stalled:
                        owed = 0.0
                        self._revolution(now)  # keep polling the callback for a fresh stamp
                    elif owed >= 1.0:
                        count = int(owed)
                        owed -= count
                        out += self._samples(count)
                        self.samples_sent += count
                last = now
                with self._lock:
                    if self._pending:
                        out[:0] = self._pending
                        self._pending.clear()
                self._tx += out
                if self._tx:
                    sent = self.link.write(bytes(self._tx))
                    del self._tx[:sent]
                    if len(self._tx) > 65536:  # nobody reads: drop, as the UART would
                        self._tx.clear()
        except BaseException as exc:  # noqa: BLE001 - re-raised by close()
            self.error = exc
            log.error("emulated RPLIDAR failed: %r", exc)
