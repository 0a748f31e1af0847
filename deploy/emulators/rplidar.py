"""An emulated RPLIDAR A1 (firmware 1.29): answers STOP, RESET, SCAN / FORCE_SCAN, GET_INFO,
GET_HEALTH, GET_SAMPLERATE, GET_LIDAR_CONF (the scan modes, as Slamtec's SDK asks for them) and
EXPRESS_SCAN, and streams ``samples_per_rev * rev_hz`` samples per second while scanning: 5-byte
samples after SCAN, 84-byte capsules of 32 samples after EXPRESS_SCAN (docs/protocols.md).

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
import struct
import threading
import time
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numpy as np

from deploy.lidar.protocol import (
    CAPSULE_SAMPLES,
    CMD_EXPRESS_SCAN,
    CMD_FORCE_SCAN,
    CMD_GET_HEALTH,
    CMD_GET_INFO,
    CMD_GET_LIDAR_CONF,
    CMD_GET_SAMPLERATE,
    CMD_RESET,
    CMD_SCAN,
    CMD_STOP,
    CONF_DESIRED_ROT_FREQ,
    CONF_SCAN_MODE_ANS_TYPE,
    CONF_SCAN_MODE_COUNT,
    CONF_SCAN_MODE_MAX_DISTANCE,
    CONF_SCAN_MODE_NAME,
    CONF_SCAN_MODE_TYPICAL,
    CONF_SCAN_MODE_US_PER_SAMPLE,
    MODE_MULTIPLE,
    MODE_SINGLE,
    SCAN_DESCRIPTOR,
    SYNC,
    TYPE_CAPSULED,
    TYPE_HEALTH,
    TYPE_INFO,
    TYPE_LIDAR_CONF,
    TYPE_SAMPLE_RATE,
    TYPE_SCAN,
    DeviceHealth,
    DeviceInfo,
    encode_capsule,
    encode_descriptor,
    encode_health,
    encode_info,
    encode_sample,
    xor_checksum,
)

from .device import EmulatedDevice
from .links import ByteLink

log = logging.getLogger(__name__)

RESET_BANNER = b"RP LIDAR System.\r\nFirmware Ver 1.29 - rc9, HW Ver 7\r\nModel: 18\r\n"

# The A1's scan modes as GET_LIDAR_CONF lists them: (id, name, response type). A real A1 also
# lists "Boost" (id 2, ultra capsules, 8 kHz), which is not emulated; both modes here stream at
# the emulator's one sample rate. EXPRESS_SCAN with working mode 0 is the legacy express scan.
# GET_LIDAR_CONF came with firmware 1.24: an emulator given older firmware in its info ignores it,
# so a host takes the legacy route (GET_SAMPLERATE, legacy EXPRESS_SCAN).
SCAN_MODES = ((0, b"Standard", TYPE_SCAN), (1, b"Express", TYPE_CAPSULED))
TYPICAL_SCAN_MODE = 1
CAPSULE_DESCRIPTOR = encode_descriptor(84, MODE_MULTIPLE, TYPE_CAPSULED)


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
        max_distance_m: float = 12.0,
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
        self.max_distance_m = max_distance_m
        self._clock = clock
        self.scanning = False
        self.express = False  # scanning with capsules (EXPRESS_SCAN), not 5-byte samples
        self.bad_requests = 0  # payload requests with a wrong checksum (dropped, as the A1 does)
        self.stalled = False
        self.no_returns = False  # fault hook: every sample goes out as "no return" (a blinded sensor)
        self.requests = []  # commands received, in order
        self.samples_sent = 0
        self._pending = bytearray()
        self._lock = threading.Lock()
        self._rx = bytearray()
        self._tx = bytearray()
        self._index = 0
        self._capsule = []  # express: samples (slot, distance mm) of the capsule being filled
        self._new_scan = False  # express: the next capsule is the first of the scan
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
                frame = bytes(rx[: 4 + rx[2]])
                del rx[: len(frame)]
                if xor_checksum(frame[:-1]) != frame[-1]:
                    self.bad_requests += 1
                    log.warning("emulated RPLIDAR: request 0x%02X with a bad checksum dropped", cmd)
                    continue
                self.requests.append(cmd)
                self._payload_request(cmd, frame[3:-1], out)
                continue
            del rx[:2]
            self.requests.append(cmd)
            if cmd == CMD_STOP:
                self.scanning = False
                self._tx.clear()  # samples not yet written go no further (a UART's FIFO is bytes long)
            elif cmd == CMD_RESET:
                self.scanning = False
                self._tx.clear()
                out += RESET_BANNER
            elif cmd in (CMD_SCAN, CMD_FORCE_SCAN):
                self._start_scan(express=False)
                out += SCAN_DESCRIPTOR
            elif cmd == CMD_GET_INFO:
                out += encode_descriptor(20, MODE_SINGLE, TYPE_INFO) + encode_info(self.info)
            elif cmd == CMD_GET_HEALTH:
                out += encode_descriptor(3, MODE_SINGLE, TYPE_HEALTH) + encode_health(self.health)
            elif cmd == CMD_GET_SAMPLERATE:
                us = int(round(self._us_per_sample()))
                out += encode_descriptor(4, MODE_SINGLE, TYPE_SAMPLE_RATE) + struct.pack("<HH", us, us)
            else:
                log.info("emulated RPLIDAR: request 0x%02X not emulated, ignored", cmd)

    def _us_per_sample(self) -> float:
        return 1e6 / (self.samples_per_rev * self.rev_hz)

    def _start_scan(self, express: bool) -> None:
        self.scanning = True
        self.express = express
        self._index = 0
        self._capsule = []
        self._new_scan = True

    def _payload_request(self, cmd: int, payload: bytes, out: bytearray) -> None:
        if cmd == CMD_EXPRESS_SCAN and payload and payload[0] in (0, 1):
            self._start_scan(express=True)
            out += CAPSULE_DESCRIPTOR
        elif cmd == CMD_GET_LIDAR_CONF and len(payload) >= 4 and self.info.firmware >= (1, 24):
            value = self._lidar_conf(struct.unpack("<I", payload[:4])[0], payload[4:])
            if value is not None:
                answer = payload[:4] + value
                out += encode_descriptor(len(answer), MODE_SINGLE, TYPE_LIDAR_CONF) + answer
        else:
            log.info("emulated RPLIDAR: request 0x%02X %s not emulated, ignored", cmd, payload.hex())

    def _lidar_conf(self, entry: int, arg: bytes) -> Optional[bytes]:
        """The value of one GET_LIDAR_CONF entry, or None (not answered) for an entry or scan mode
        the emulated A1 does not have."""
        if entry == CONF_SCAN_MODE_COUNT:
            return struct.pack("<H", len(SCAN_MODES))
        if entry == CONF_SCAN_MODE_TYPICAL:
            return struct.pack("<H", TYPICAL_SCAN_MODE)
        if entry == CONF_DESIRED_ROT_FREQ:
            return struct.pack("<HH", int(round(self.rev_hz * 60.0)), 0)
        per_mode = (CONF_SCAN_MODE_US_PER_SAMPLE, CONF_SCAN_MODE_MAX_DISTANCE, CONF_SCAN_MODE_ANS_TYPE,
                    CONF_SCAN_MODE_NAME)
        if entry not in per_mode or len(arg) < 2 or struct.unpack("<H", arg[:2])[0] >= len(SCAN_MODES):
            log.info("emulated RPLIDAR: lidar conf entry 0x%X (%s) not emulated, ignored", entry, arg.hex())
            return None
        _, name, ans_type = SCAN_MODES[struct.unpack("<H", arg[:2])[0]]
        if entry == CONF_SCAN_MODE_US_PER_SAMPLE:
            return struct.pack("<I", int(round(self._us_per_sample() * 256)))
        if entry == CONF_SCAN_MODE_MAX_DISTANCE:
            return struct.pack("<I", int(round(self.max_distance_m * 256)))
        if entry == CONF_SCAN_MODE_ANS_TYPE:
            return bytes((ans_type,))
        return name + b"\0"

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
            valid = math.isfinite(r) and 0.0 < r <= self.max_distance_m and not self.no_returns
            mm = r * 1000.0 if valid else 0.0
            if self.express:
                self._capsule.append((k, mm))
                if len(self._capsule) == CAPSULE_SAMPLES:
                    out += encode_capsule(self._capsule[0][0] * 360.0 / n, [d for _, d in self._capsule],
                                          self._new_scan)
                    self._capsule, self._new_scan = [], False
            else:
                out += encode_sample(k == 0, self.quality if valid else 0, k * 360.0 / n, mm)
            self._index += 1
            if self._index % n == 0:
                self._revolution(self._clock())
        return bytes(out)

    def _late_requests(self, out: bytearray, head: int) -> bool:
        """Requests that came while the samples in ``out[head:]`` were made (a thread scheduled
        late makes a burst of them): after a STOP, or a scan started again, they are dropped (True),
        as a real sensor stops streaming at once (Slamtec's SDK closes right after its STOP)."""
        late = self.link.read(256, 0.0)
        if not late:
            return False
        self._rx.extend(late)
        replies = bytearray()
        index = self._index
        self._handle_requests(replies)
        dropped = not self.scanning or self._index < index
        if dropped:
            del out[head:]
        out += replies
        return dropped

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
                        head = len(out)
                        out += self._samples(count)
                        if not self._late_requests(out, head):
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
