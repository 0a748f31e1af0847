"""The RPLIDAR A1/A2 serial protocol (115200 8N1): requests, response descriptors, scan samples.

Pure functions and a streaming sample decoder; nothing here does I/O or raises on bad bytes.
RPLIDAR angles are clockwise seen from above, 0 at the sensor's front (the side opposite its
cable on the A1); :func:`to_body_angle` converts them to the REP-103 body convention
(counter-clockwise positive). See docs/protocols.md.
"""
import math
import struct
from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

from smartbsp.frames import wrap_angle

SYNC = 0xA5
DESCRIPTOR_SYNC = b"\xa5\x5a"
DESCRIPTOR_LENGTH = 7

CMD_STOP = 0x25
CMD_RESET = 0x40
CMD_SCAN = 0x20
CMD_FORCE_SCAN = 0x21
CMD_GET_INFO = 0x50
CMD_GET_HEALTH = 0x52
CMD_GET_SAMPLERATE = 0x59  # firmware 1.17+
CMD_EXPRESS_SCAN = 0x82  # firmware 1.17+; payload: working mode u8, flags u16, param u16
CMD_GET_LIDAR_CONF = 0x84  # firmware 1.24+; payload: entry type u32 [, scan mode id u16]

MODE_SINGLE = 0  # one response
MODE_MULTIPLE = 1  # a stream of responses (SCAN)

TYPE_SCAN = 0x81
TYPE_CAPSULED = 0x82  # express scan capsules
TYPE_INFO = 0x04
TYPE_HEALTH = 0x06
TYPE_SAMPLE_RATE = 0x15
TYPE_LIDAR_CONF = 0x20

# GET_LIDAR_CONF entries (the answer repeats the u32 type, then the value, little-endian)
CONF_DESIRED_ROT_FREQ = 0x01  # rpm u16, pwm u16
CONF_SCAN_MODE_COUNT = 0x70  # u16
CONF_SCAN_MODE_US_PER_SAMPLE = 0x71  # per mode: u32, microseconds * 256
CONF_SCAN_MODE_MAX_DISTANCE = 0x74  # per mode: u32, metres * 256
CONF_SCAN_MODE_ANS_TYPE = 0x75  # per mode: u8, the response type its scan streams
CONF_SCAN_MODE_TYPICAL = 0x7C  # u16, the mode id to use by default
CONF_SCAN_MODE_NAME = 0x7F  # per mode: NUL-terminated ASCII

CAPSULE_LENGTH = 84
CAPSULE_SAMPLES = 32
CAPSULE_MAX_MM = 0x3FFF

SAMPLE_LENGTH = 5
HEALTH_GOOD, HEALTH_WARNING, HEALTH_ERROR = 0, 1, 2


def request(cmd: int) -> bytes:
    """A request without payload: ``0xA5 <cmd>``."""
    return bytes((SYNC, cmd & 0xFF))


def request_with_payload(cmd: int, payload: bytes) -> bytes:
    """``0xA5 <cmd> <size> <payload> <checksum>``, checksum = XOR of every byte before it."""
    if not 0x80 <= cmd <= 0xFF or len(payload) > 0xFF:
        raise ValueError(f"command 0x{cmd:02X} with {len(payload)} payload bytes cannot carry a payload")
    frame = bytes((SYNC, cmd, len(payload))) + bytes(payload)
    return frame + bytes((xor_checksum(frame),))


def xor_checksum(data: bytes) -> int:
    out = 0
    for b in data:
        out ^= b
    return out


@dataclass(frozen=True)
class Descriptor:
    length: int  # bytes per response (30 bits)
    mode: int  # 2 bits: 0 single, 1 multiple
    type: int


def encode_descriptor(length: int, mode: int, data_type: int) -> bytes:
    if not 0 <= length < 1 << 30 or not 0 <= mode < 4:
        raise ValueError(f"descriptor length {length} / mode {mode} out of range")
    return DESCRIPTOR_SYNC + struct.pack("<I", length | (mode << 30)) + bytes((data_type & 0xFF,))


def decode_descriptor(data: bytes) -> Optional[Descriptor]:
    """A 7-byte response descriptor, or None if ``data`` is not one."""
    if len(data) != DESCRIPTOR_LENGTH or data[:2] != DESCRIPTOR_SYNC:
        return None
    word = struct.unpack("<I", data[2:6])[0]
    return Descriptor(word & 0x3FFFFFFF, word >> 30, data[6])


SCAN_DESCRIPTOR = encode_descriptor(SAMPLE_LENGTH, MODE_MULTIPLE, TYPE_SCAN)


@dataclass(frozen=True)
class DeviceInfo:
    model: int
    firmware: Tuple[int, int]  # major, minor
    hardware: int
    serial_number: str  # 32 hex digits


@dataclass(frozen=True)
class DeviceHealth:
    status: int  # 0 good, 1 warning, 2 error
    error_code: int


def encode_info(info: DeviceInfo) -> bytes:
    serial = bytes.fromhex(info.serial_number)
    return bytes((info.model, info.firmware[1], info.firmware[0], info.hardware)) + serial


def decode_info(payload: bytes) -> DeviceInfo:
    return DeviceInfo(payload[0], (payload[2], payload[1]), payload[3], payload[4:20].hex().upper())


def encode_health(health: DeviceHealth) -> bytes:
    return struct.pack("<BH", health.status, health.error_code)


def decode_health(payload: bytes) -> DeviceHealth:
    status, code = struct.unpack("<BH", payload[:3])
    return DeviceHealth(status, code)


@dataclass(frozen=True)
class Sample:
    start: bool  # first sample of a new 360-degree scan
    quality: int  # 0..63
    angle_deg: float  # clockwise, [0, 360)
    distance_mm: float  # 0 = no return


def encode_sample(start: bool, quality: int, angle_deg: float, distance_mm: float) -> bytes:
    """5 bytes: S and not-S in bits 0-1 and quality in bits 2-7; check bit (1) and angle_q6 bits
    0-6; angle_q6 bits 7-14; distance_q2 little-endian (1/4 mm)."""
    if not (math.isfinite(angle_deg) and math.isfinite(distance_mm)):
        raise ValueError(f"sample angle {angle_deg!r} deg / distance {distance_mm!r} mm not finite")
    angle_q6 = int(round(angle_deg * 64.0)) % (360 * 64)
    dist_q2 = int(round(distance_mm * 4.0))
    if not 0 <= dist_q2 <= 0xFFFF:
        raise ValueError(f"distance {distance_mm} mm does not fit distance_q2")
    if not 0 <= quality <= 63:
        raise ValueError(f"quality {quality} not in 0..63")
    b0 = (quality << 2) | (0b01 if start else 0b10)
    return bytes((b0, ((angle_q6 & 0x7F) << 1) | 1, angle_q6 >> 7)) + struct.pack("<H", dist_q2)


def encode_capsule(start_angle_deg: float, distances_mm: Sequence[float], new_scan: bool) -> bytes:
    """An express scan capsule (84 bytes) of 32 samples, the first at ``start_angle_deg``.

    Bytes 0-1: sync nibbles 0xA and 0x5 in the high halves, the checksum's low and high nibbles in
    the low halves (checksum = XOR of bytes 2-83). Bytes 2-3: start angle_q6 in bits 0-14, bit 15
    set on the first capsule of a scan. Then 16 cabins of 5 bytes: two u16 whose bits 2-15 are a
    distance in mm (0 = no return) and bits 0-1 the high bits of that sample's 6-bit angle offset,
    and a byte with the two offsets' low nibbles. The host spreads the 32 samples evenly from this
    start angle to the next capsule's, so the offsets (angle correction) are 0 here.
    """
    if len(distances_mm) != CAPSULE_SAMPLES:
        raise ValueError(f"a capsule holds {CAPSULE_SAMPLES} samples, not {len(distances_mm)}")
    if not (math.isfinite(start_angle_deg) and all(math.isfinite(d) for d in distances_mm)):
        raise ValueError(f"capsule start angle {start_angle_deg!r} deg or a distance is not finite")
    start_q6 = int(round(start_angle_deg * 64.0)) % (360 * 64)
    body = bytearray(struct.pack("<H", start_q6 | (0x8000 if new_scan else 0)))
    for i in range(0, CAPSULE_SAMPLES, 2):
        d1, d2 = (int(round(d)) for d in distances_mm[i:i + 2])
        if not (0 <= d1 <= CAPSULE_MAX_MM and 0 <= d2 <= CAPSULE_MAX_MM):
            raise ValueError(f"capsule distances {d1}, {d2} mm not in 0..{CAPSULE_MAX_MM}")
        body += struct.pack("<HHB", d1 << 2, d2 << 2, 0)
    checksum = xor_checksum(body)
    return bytes((0xA0 | (checksum & 0x0F), 0x50 | (checksum >> 4))) + bytes(body)


def to_body_angle(angle_deg_cw: float, mount_yaw_rad: float = 0.0) -> float:
    """RPLIDAR clockwise degrees -> body-frame radians, counter-clockwise, in [-pi, pi)."""
    return wrap_angle(mount_yaw_rad - math.radians(angle_deg_cw))


SAMPLE_REJECTS = ("bad_start_flag", "bad_check_bit", "bad_angle")


class SampleDecoder:
    """Splits a scan response stream into samples. Never raises.

    A 5-byte window is a valid sample when S != not-S, the check bit is 1 and the angle is below
    360 degrees. These checks are weak (about one random window in six passes), so the decoder
    locks onto the stream: out of lock it accepts a window only when the ``lock_samples`` - 1
    windows after it are valid too; in lock it accepts every valid window. An invalid window
    drops the lock, counts its reason (``bad_start_flag``, ``bad_check_bit``, ``bad_angle``) and
    skips one byte (``resync_bytes``). ``samples`` counts accepted samples.
    """

    def __init__(self, lock_samples: int = 3):
        self.lock_samples = max(1, lock_samples)
        self._buf = bytearray()
        self._locked = False
        self.counters = {"samples": 0, "resync_bytes": 0}
        for reason in SAMPLE_REJECTS:
            self.counters[reason] = 0

    @property
    def rejected(self) -> int:
        return sum(self.counters[r] for r in SAMPLE_REJECTS)

    @property
    def buffered(self) -> int:
        return len(self._buf)

    def reset(self) -> None:
        self._buf.clear()
        self._locked = False

    @staticmethod
    def _check(buf, i) -> Optional[str]:
        s = buf[i] & 0x03
        if s not in (0b01, 0b10):
            return "bad_start_flag"
        if not buf[i + 1] & 0x01:
            return "bad_check_bit"
        if ((buf[i + 2] << 7) | (buf[i + 1] >> 1)) >= 360 * 64:
            return "bad_angle"
        return None

    def feed(self, data: bytes) -> List[Sample]:
        buf = self._buf
        buf.extend(data)
        out = []  # type: List[Sample]
        c = self.counters
        i, n = 0, len(buf)
        while n - i >= SAMPLE_LENGTH:
            reason = self._check(buf, i)
            if reason is None and not self._locked:
                need = SAMPLE_LENGTH * self.lock_samples
                if n - i < need:
                    break  # wait for the bytes that confirm the lock
                for k in range(1, self.lock_samples):
                    if self._check(buf, i + k * SAMPLE_LENGTH) is not None:
                        reason = "unconfirmed"
                        break
                else:
                    self._locked = True
            if reason is not None:
                if reason != "unconfirmed":
                    c[reason] += 1
                self._locked = False
                c["resync_bytes"] += 1
                i += 1
                continue
            b0, b1 = buf[i], buf[i + 1]
            angle_q6 = (buf[i + 2] << 7) | (b1 >> 1)
            dist_q2 = buf[i + 3] | (buf[i + 4] << 8)
            out.append(Sample((b0 & 0x03) == 0b01, b0 >> 2, angle_q6 / 64.0, dist_q2 / 4.0))
            c["samples"] += 1
            i += SAMPLE_LENGTH
        del buf[:i]
        return out
