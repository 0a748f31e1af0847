"""The Waveshare JetRacer ROS board's serial protocol (0xAA 0x55 frames): pure encoders and a decoder.

Frame, both directions: ``0xAA 0x55 <length> <type> <payload> <checksum>``; ``length`` counts the
whole frame, ``checksum`` is the low 8 bits of the sum of every preceding byte. Integers are
big-endian int16 unless stated. See docs/protocols.md for every field and scaling.

Nothing here does I/O or raises on bad bytes: :class:`FrameDecoder` counts every rejected frame by
reason. Encoders raise ``ValueError`` (naming the field) for values that do not fit the wire format.
"""
import math
import struct
from dataclasses import dataclass
from typing import List, Mapping, Optional, Tuple

HEAD = b"\xaa\x55"
TYPE_STATUS = 0x01  # board -> host
TYPE_VELOCITY = 0x11  # host -> board
TYPE_PARAMS = 0x12  # host -> board
TYPE_COEFFICIENTS = 0x13  # host -> board

#: Total frame length (header, length, type, payload, checksum) for every known type.
FRAME_LENGTHS = {TYPE_STATUS: 45, TYPE_VELOCITY: 11, TYPE_PARAMS: 15, TYPE_COEFFICIENTS: 21}
MIN_FRAME_LENGTH = 5

# Published scalings (Waveshare jetracer_ros, src/jetracer.cpp). The C driver uses 3.1415 for pi;
# we use math.pi (a 0.003 % difference), see docs/protocols.md.
GYRO_SCALE = 2000.0 / 32768.0 * math.pi / 180.0  # raw -> rad/s (+-2000 deg/s full scale)
ACCEL_SCALE = 2.0 * 9.8 / 32768.0  # raw -> m/s^2 (+-2 g full scale, g = 9.8 as published)
ANGLE_SCALE = 0.1  # raw -> deg
ODOM_SCALE = 0.001  # raw -> m or rad
VELOCITY_SCALE = 1000.0  # m/s or rad/s -> raw

_INT16_MIN, _INT16_MAX = -32768, 32767


def checksum(data: bytes) -> int:
    """Low 8 bits of the sum of ``data``."""
    return sum(data) & 0xFF


def build_frame(frame_type: int, payload: bytes) -> bytes:
    """Header, length, type, payload and checksum around ``payload``."""
    length = len(payload) + MIN_FRAME_LENGTH
    if length > 0xFF:
        raise ValueError(f"payload of {len(payload)} bytes does not fit a frame")
    body = HEAD + bytes((length, frame_type & 0xFF)) + bytes(payload)
    return body + bytes((checksum(body),))


def _to_int16(value: float, scale: float, field: str) -> int:
    scaled = value * scale
    if not math.isfinite(scaled):  # also a finite value the scaling overflows (1e307 * 1000)
        raise ValueError(f"{field} is not finite after scaling by {scale}: {value!r}")
    raw = int(round(scaled))
    if not _INT16_MIN <= raw <= _INT16_MAX:
        raise ValueError(
            f"{field} = {value!r} does not fit int16 after scaling by {scale} (raw {raw})"
        )
    return raw


@dataclass(frozen=True)
class VelocityCommand:
    """Type 0x11. vx, vy in m/s, yaw rate in rad/s (as decoded: multiples of 1/1000)."""

    vx: float
    vy: float
    yaw_rate: float


@dataclass(frozen=True)
class BoardParams:
    """Type 0x12: PID gains (raw int16), linear correction (dimensionless) and servo bias (raw).

    Defaults are the published driver's (dynamic_reconfigure defaults kp=350, ki=120, kd=0,
    servo_bias=0; launch file linear_correction=1.0)."""

    kp: int = 350
    ki: int = 120
    kd: int = 0
    linear_correction: float = 1.0
    servo_bias: int = 0


@dataclass(frozen=True)
class SteeringCoefficients:
    """Type 0x13: coefficients a, b, c, d of the board's steering calibration polynomial.

    Defaults are the published driver's (a=-0.016073, b=0.176183, c=-23.428084, d=1500)."""

    a: float = -0.016073
    b: float = 0.176183
    c: float = -23.428084
    d: float = 1500.0


@dataclass(frozen=True)
class BoardStatus:
    """Type 0x01, scaled to SI units (angles in degrees as the board sends them).

    ``d_x, d_y, d_yaw`` are the board's odometry increments in the body frame since its previous
    status frame. Wheel speeds and setpoints are raw int16 (the board's own units, undocumented).
    """

    gyro: Tuple[float, float, float] = (0.0, 0.0, 0.0)  # rad/s
    accel: Tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s^2
    angles_deg: Tuple[float, float, float] = (0.0, 0.0, 0.0)  # roll, pitch, yaw
    x: float = 0.0  # m
    y: float = 0.0  # m
    yaw: float = 0.0  # rad
    d_x: float = 0.0  # m
    d_y: float = 0.0  # m
    d_yaw: float = 0.0  # rad
    wheel_speed_left: int = 0
    wheel_speed_right: int = 0
    wheel_setpoint_left: int = 0
    wheel_setpoint_right: int = 0


@dataclass(frozen=True)
class Frame:
    """One checked frame: its type, payload (between type and checksum) and the raw bytes."""

    type: int
    payload: bytes
    raw: bytes


def encode_velocity(vx: float, vy: float, yaw_rate: float) -> bytes:
    """Type 0x11, 11 bytes. For the JetRacer, vy is always 0 (the car cannot move sideways)."""
    raw = (
        _to_int16(vx, VELOCITY_SCALE, "vx"),
        _to_int16(vy, VELOCITY_SCALE, "vy"),
        _to_int16(yaw_rate, VELOCITY_SCALE, "yaw_rate"),
    )
    return build_frame(TYPE_VELOCITY, struct.pack(">hhh", *raw))


def encode_params(params: BoardParams) -> bytes:
    """Type 0x12, 15 bytes: kp, ki, kd, linear correction * 1000, servo bias."""
    raw = (
        _to_int16(params.kp, 1.0, "kp"),
        _to_int16(params.ki, 1.0, "ki"),
        _to_int16(params.kd, 1.0, "kd"),
        _to_int16(params.linear_correction, 1000.0, "linear_correction"),
        _to_int16(params.servo_bias, 1.0, "servo_bias"),
    )
    return build_frame(TYPE_PARAMS, struct.pack(">hhhhh", *raw))


def encode_coefficients(coefficients: SteeringCoefficients) -> bytes:
    """Type 0x13, 21 bytes: four little-endian IEEE-754 float32 (the board's native order)."""
    packed = b""
    for name in "abcd":
        value = getattr(coefficients, name)
        if not math.isfinite(value):
            raise ValueError(f"steering coefficient {name} is not finite: {value!r}")
        try:
            packed += struct.pack("<f", value)
        except (OverflowError, struct.error) as exc:  # beyond float32 (|value| > 3.4e38), or not a number
            raise ValueError(f"steering coefficient {name} = {value!r} does not fit float32: {exc}") from exc
    return build_frame(TYPE_COEFFICIENTS, packed)


def encode_status(status: BoardStatus) -> bytes:
    """Type 0x01, 45 bytes (used by the emulated board). The two bytes after the setpoints are
    sent as zero (the published driver does not read them)."""
    g = [_to_int16(v, 1.0 / GYRO_SCALE, f"gyro[{i}]") for i, v in enumerate(status.gyro)]
    a = [_to_int16(v, 1.0 / ACCEL_SCALE, f"accel[{i}]") for i, v in enumerate(status.accel)]
    ang = [_to_int16(v, 1.0 / ANGLE_SCALE, f"angles_deg[{i}]") for i, v in enumerate(status.angles_deg)]
    odom = [
        _to_int16(getattr(status, name), 1.0 / ODOM_SCALE, name)
        for name in ("x", "y", "yaw", "d_x", "d_y", "d_yaw")
    ]
    wheels = [
        _to_int16(getattr(status, name), 1.0, name)
        for name in ("wheel_speed_left", "wheel_speed_right", "wheel_setpoint_left", "wheel_setpoint_right")
    ]
    payload = struct.pack(">19h", *(g + a + ang + odom + wheels)) + b"\x00\x00"
    return build_frame(TYPE_STATUS, payload)


def decode_velocity(payload: bytes) -> VelocityCommand:
    vx, vy, yaw = struct.unpack(">hhh", payload)
    return VelocityCommand(vx / VELOCITY_SCALE, vy / VELOCITY_SCALE, yaw / VELOCITY_SCALE)


def decode_params(payload: bytes) -> BoardParams:
    kp, ki, kd, corr, bias = struct.unpack(">hhhhh", payload)
    return BoardParams(kp, ki, kd, corr / 1000.0, bias)


def decode_coefficients(payload: bytes) -> SteeringCoefficients:
    return SteeringCoefficients(*struct.unpack("<4f", payload))


def decode_status(payload: bytes) -> BoardStatus:
    r = struct.unpack(">19h", payload[:38])
    return BoardStatus(
        gyro=(r[0] * GYRO_SCALE, r[1] * GYRO_SCALE, r[2] * GYRO_SCALE),
        accel=(r[3] * ACCEL_SCALE, r[4] * ACCEL_SCALE, r[5] * ACCEL_SCALE),
        angles_deg=(r[6] * ANGLE_SCALE, r[7] * ANGLE_SCALE, r[8] * ANGLE_SCALE),
        x=r[9] * ODOM_SCALE,
        y=r[10] * ODOM_SCALE,
        yaw=r[11] * ODOM_SCALE,
        d_x=r[12] * ODOM_SCALE,
        d_y=r[13] * ODOM_SCALE,
        d_yaw=r[14] * ODOM_SCALE,
        wheel_speed_left=r[15],
        wheel_speed_right=r[16],
        wheel_setpoint_left=r[17],
        wheel_setpoint_right=r[18],
    )


REJECT_REASONS = ("bad_checksum", "bad_length", "unknown_type", "truncated")


class FrameDecoder:
    """Streaming decoder: feed it bytes in any chunking, get back whole checked frames.

    It never raises on input. Counters (``counters`` dict):
      - ``frames``: frames accepted;
      - ``bad_checksum``, ``bad_length`` (length byte differs from the type's known length),
        ``unknown_type``, ``truncated`` (a whole valid frame starts before the one awaited could
        end): frames rejected, by reason;
      - ``resync_bytes``: bytes skipped while hunting for the ``0xAA 0x55`` header.
    After a rejected frame the decoder drops its two header bytes and searches again from the next
    byte, so a real frame hidden inside a corrupted one is still found.
    """

    def __init__(self, frame_lengths: Optional[Mapping[int, int]] = None):
        self._lengths = dict(FRAME_LENGTHS if frame_lengths is None else frame_lengths)
        self._buf = bytearray()
        self.counters = {"frames": 0, "resync_bytes": 0}  # type: Dict[str, int]
        for reason in REJECT_REASONS:
            self.counters[reason] = 0

    @property
    def buffered(self) -> int:
        """Bytes held waiting for the rest of a frame."""
        return len(self._buf)

    @property
    def rejected(self) -> int:
        return sum(self.counters[r] for r in REJECT_REASONS)

    def reset(self) -> None:
        """Forget a partial frame (after a reconnect, for instance)."""
        self._buf.clear()

    def _whole_frame_in(self, buf: bytearray, start: int) -> int:
        """Offset of the first complete, valid frame in `buf` at or after `start`, or -1."""
        at = buf.find(HEAD, start)
        while at >= 0 and len(buf) - at >= 4:
            length = self._lengths.get(buf[at + 3])
            if length == buf[at + 2] and at + length <= len(buf) and \
                    checksum(bytes(buf[at:at + length - 1])) == buf[at + length - 1]:
                return at
            at = buf.find(HEAD, at + 1)
        return -1

    def feed(self, data: bytes) -> List[Frame]:
        buf = self._buf
        buf.extend(data)
        frames = []  # type: List[Frame]
        counters = self.counters
        while True:
            start = buf.find(HEAD)
            if start < 0:
                # keep a trailing 0xAA: it may be the first half of a header
                keep = 1 if buf and buf[-1] == HEAD[0] else 0
                counters["resync_bytes"] += len(buf) - keep
                del buf[: len(buf) - keep]
                return frames
            if start:
                counters["resync_bytes"] += start
                del buf[:start]
            if len(buf) < 4:
                return frames
            length, frame_type = buf[2], buf[3]
            expected = self._lengths.get(frame_type)
            if expected is None:
                counters["unknown_type"] += 1
                del buf[:2]
                continue
            if length != expected:
                counters["bad_length"] += 1
                del buf[:2]
                continue
            if len(buf) < length:
                # a frame cut short runs into the next one: do not hold a whole frame back
                # waiting for bytes that may never come (a status frame is 45 bytes)
                inner = self._whole_frame_in(buf, 2)
                if inner < 0:
                    return frames
                counters["truncated"] += 1
                del buf[:inner]
                continue
            raw = bytes(buf[:length])
            if checksum(raw[:-1]) != raw[-1]:
                counters["bad_checksum"] += 1
                del buf[:2]
                continue
            del buf[:length]
            counters["frames"] += 1
            frames.append(Frame(frame_type, raw[4:-1], raw))
