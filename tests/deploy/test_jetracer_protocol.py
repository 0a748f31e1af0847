"""The JetRacer serial protocol against frames written by hand, and a fuzzed decoder."""
import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from deploy.bridge.jetracer_protocol import (
    GYRO_SCALE,
    TYPE_STATUS,
    BoardParams,
    BoardStatus,
    FrameDecoder,
    SteeringCoefficients,
    VelocityCommand,
    checksum,
    decode_coefficients,
    decode_params,
    decode_status,
    decode_velocity,
    encode_coefficients,
    encode_params,
    encode_status,
    encode_velocity,
)

# Written by hand from the protocol description (docs/protocols.md), checksums summed by hand.
# vx 0.25 m/s -> 250 = 00 FA; vy 0; yaw rate -0.5 rad/s -> -500 = FE 0C.
# 170+85+11+17+0+250+0+0+254+12 = 799 = 3*256 + 31 -> 1F
VELOCITY_FRAME = bytes([0xAA, 0x55, 0x0B, 0x11, 0x00, 0xFA, 0x00, 0x00, 0xFE, 0x0C, 0x1F])
# kp 350 = 01 5E, ki 120 = 00 78, kd 0, linear correction 1.0 -> 1000 = 03 E8, servo bias -20 = FF EC.
# 170+85+15+18 +1+94 +0+120 +0+0 +3+232 +255+236 = 1229 = 4*256 + 205 -> CD
PARAMS_FRAME = bytes([0xAA, 0x55, 0x0F, 0x12, 0x01, 0x5E, 0x00, 0x78, 0x00, 0x00,
                      0x03, 0xE8, 0xFF, 0xEC, 0xCD])
# a 1.0 = 3F800000, b -2.0 = C0000000, c 0.5 = 3F000000, d 1500.0 = 44BB8000, little-endian.
# 170+85+21+19 +128+63 +192 +63 +128+187+68 = 1124 = 4*256 + 100 -> 64
COEFF_FRAME = bytes([0xAA, 0x55, 0x15, 0x13,
                     0x00, 0x00, 0x80, 0x3F, 0x00, 0x00, 0x00, 0xC0,
                     0x00, 0x00, 0x00, 0x3F, 0x00, 0x80, 0xBB, 0x44, 0x64])
# Status: gyro z raw 1000 (03 E8), accel z raw 16384 (40 00) = 1 g * 9.8, yaw angle raw 900 (03 84)
# = 90.0 deg, x 1234 (04 D2) = 1.234 m, y -56 (FF C8), yaw 1571 (06 23), dx 5 (00 05), dy 0,
# dyaw -2 (FF FE), wheel speeds 300 (01 2C) / 310 (01 36), setpoints 305 (01 31) twice, 2 spare
# bytes 00 00. Sum of the 44 bytes: 170+85+45+1 +3+232 +64 +3+132 +4+210 +255+200 +6+35 +5
# +255+254 +1+44 +1+54 +1+49 +1+49 = 2159 = 8*256 + 111 -> 6F
STATUS_FRAME = bytes([0xAA, 0x55, 0x2D, 0x01,
                      0x00, 0x00, 0x00, 0x00, 0x03, 0xE8,  # gyro x y z
                      0x00, 0x00, 0x00, 0x00, 0x40, 0x00,  # accel x y z
                      0x00, 0x00, 0x00, 0x00, 0x03, 0x84,  # roll pitch yaw (0.1 deg)
                      0x04, 0xD2, 0xFF, 0xC8, 0x06, 0x23,  # x y yaw (1/1000)
                      0x00, 0x05, 0x00, 0x00, 0xFF, 0xFE,  # dx dy dyaw (1/1000)
                      0x01, 0x2C, 0x01, 0x36, 0x01, 0x31, 0x01, 0x31,  # wheels, setpoints
                      0x00, 0x00, 0x6F])


def test_checksum_is_low_byte_of_sum():
    assert checksum(b"") == 0
    assert checksum(bytes([0xFF, 0x02])) == 0x01


def test_velocity_frame_byte_by_byte():
    assert encode_velocity(0.25, 0.0, -0.5) == VELOCITY_FRAME
    assert decode_velocity(VELOCITY_FRAME[4:-1]) == VelocityCommand(0.25, 0.0, -0.5)


def test_params_frame_byte_by_byte():
    assert encode_params(BoardParams(350, 120, 0, 1.0, -20)) == PARAMS_FRAME
    assert decode_params(PARAMS_FRAME[4:-1]) == BoardParams(350, 120, 0, 1.0, -20)


def test_coefficients_frame_byte_by_byte():
    assert encode_coefficients(SteeringCoefficients(1.0, -2.0, 0.5, 1500.0)) == COEFF_FRAME
    assert decode_coefficients(COEFF_FRAME[4:-1]) == SteeringCoefficients(1.0, -2.0, 0.5, 1500.0)


def test_status_frame_decodes_with_published_scalings():
    frames = FrameDecoder().feed(STATUS_FRAME)
    assert len(frames) == 1 and frames[0].type == TYPE_STATUS
    s = decode_status(frames[0].payload)
    assert s.gyro[2] == pytest.approx(1000 / 32768 * 2000 / 180 * math.pi)
    assert s.accel[2] == pytest.approx(9.8)
    assert s.angles_deg == pytest.approx((0.0, 0.0, 90.0))
    assert (s.x, s.y, s.yaw) == pytest.approx((1.234, -0.056, 1.571))
    assert (s.d_x, s.d_y, s.d_yaw) == pytest.approx((0.005, 0.0, -0.002))
    assert (s.wheel_speed_left, s.wheel_speed_right) == (300, 310)
    assert (s.wheel_setpoint_left, s.wheel_setpoint_right) == (305, 305)
    # and the emulator's encoder writes the same bytes for the same values
    assert encode_status(s) == STATUS_FRAME


def test_vy_is_sent_as_given_and_out_of_range_names_the_field():
    assert encode_velocity(0.1, 0.0, 0.0)[6:8] == b"\x00\x00"
    with pytest.raises(ValueError, match="yaw_rate"):
        encode_velocity(0.0, 0.0, 40.0)
    with pytest.raises(ValueError, match="vx"):
        encode_velocity(float("nan"), 0.0, 0.0)
    with pytest.raises(ValueError, match="steering coefficient c"):
        encode_coefficients(SteeringCoefficients(c=float("inf")))


@pytest.mark.parametrize("encode,field", [
    (lambda: encode_coefficients(SteeringCoefficients(b=1e39)), "steering coefficient b"),  # beyond float32
    (lambda: encode_coefficients(SteeringCoefficients(d=-1e39)), "steering coefficient d"),
    (lambda: encode_params(BoardParams(linear_correction=1e307)), "linear_correction"),  # * 1000 overflows
    (lambda: encode_velocity(1e308, 0.0, 0.0), "vx"),
])
def test_values_beyond_the_wire_format_raise_value_error_naming_the_field(encode, field):
    with pytest.raises(ValueError, match=field) as info:
        encode()
    assert type(info.value) is ValueError  # not OverflowError


def test_a_truncated_status_frame_does_not_hold_back_the_frames_after_it():
    """A status frame cut after its type byte, then two velocity frames, then silence: both come
    out at once, not when 45 more bytes have arrived (found by the fuzz test below)."""
    stream = VELOCITY_FRAME + STATUS_FRAME[:4] + VELOCITY_FRAME + VELOCITY_FRAME
    for chunk in (1, 7, len(stream)):
        dec = FrameDecoder()
        frames = []
        for i in range(0, len(stream), chunk):
            frames.extend(dec.feed(stream[i:i + chunk]))
        assert [f.raw for f in frames] == [VELOCITY_FRAME] * 3
        assert dec.counters["truncated"] == 1 and dec.rejected == 1 and dec.buffered == 0
    # a frame still arriving, with nothing whole after its header, is awaited as before
    dec = FrameDecoder()
    assert dec.feed(STATUS_FRAME[:30]) == [] and dec.buffered == 30
    assert [f.raw for f in dec.feed(STATUS_FRAME[30:])] == [STATUS_FRAME] and dec.rejected == 0


def test_negative_values_are_twos_complement_big_endian():
    frame = encode_velocity(-0.001, 0.0, 32.767)
    assert frame[4:6] == b"\xff\xff" and frame[8:10] == b"\x7f\xff"


def test_decoder_resyncs_after_garbage_and_counts_reasons():
    bad_sum = VELOCITY_FRAME[:-1] + bytes([VELOCITY_FRAME[-1] ^ 0xFF])
    bad_len = bytes([0xAA, 0x55, 0x0C]) + VELOCITY_FRAME[3:]
    unknown = bytes([0xAA, 0x55, 0x0B, 0x7E]) + VELOCITY_FRAME[4:]
    stream = b"\x00\x01\xaa\x02" + VELOCITY_FRAME + bad_sum + bad_len + unknown + STATUS_FRAME
    dec = FrameDecoder()
    frames = []
    for i in range(len(stream)):  # one byte at a time: chunking must not matter
        frames.extend(dec.feed(stream[i:i + 1]))
    assert [f.raw for f in frames] == [VELOCITY_FRAME, STATUS_FRAME]
    c = dec.counters
    assert (c["frames"], c["bad_checksum"], c["bad_length"], c["unknown_type"]) == (2, 1, 1, 1)
    assert c["resync_bytes"] >= 4
    assert dec.buffered == 0


def test_frame_hidden_inside_a_truncated_frame_is_found():
    stream = STATUS_FRAME[:20] + VELOCITY_FRAME + STATUS_FRAME
    dec = FrameDecoder()
    frames = dec.feed(stream)
    assert [f.raw for f in frames] == [VELOCITY_FRAME, STATUS_FRAME]
    assert dec.counters["bad_checksum"] == 1


def test_trailing_header_byte_is_kept():
    dec = FrameDecoder()
    assert dec.feed(b"\x10\x20" + VELOCITY_FRAME[:1]) == []
    assert dec.counters["resync_bytes"] == 2
    assert [f.raw for f in dec.feed(VELOCITY_FRAME[1:])] == [VELOCITY_FRAME]


_status = st.builds(
    BoardStatus,
    gyro=st.tuples(*[st.floats(-30, 30)] * 3),
    accel=st.tuples(*[st.floats(-19, 19)] * 3),
    angles_deg=st.tuples(*[st.floats(-180, 180)] * 3),
    x=st.floats(-30, 30), y=st.floats(-30, 30), yaw=st.floats(-3.2, 3.2),
    d_x=st.floats(-1, 1), d_y=st.floats(-1, 1), d_yaw=st.floats(-1, 1),
    wheel_speed_left=st.integers(-32768, 32767), wheel_speed_right=st.integers(-32768, 32767),
)
_good_frame = st.one_of(
    st.builds(encode_velocity, st.floats(-32, 32), st.floats(-32, 32), st.floats(-32, 32)),
    st.builds(encode_status, _status),
)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400), st.lists(st.integers(1, 64), max_size=20))
def test_fuzz_random_bytes_never_raise(data, chunks):
    dec = FrameDecoder()
    pos = 0
    for size in chunks + [len(data)]:
        for frame in dec.feed(data[pos:pos + size]):
            assert frame.raw[:2] == b"\xaa\x55" and checksum(frame.raw[:-1]) == frame.raw[-1]
            assert len(frame.raw) == frame.raw[2]
        pos += size
    assert dec.buffered <= 45


def _common_subsequence(a, b) -> int:
    """Length of the longest common subsequence of two lists."""
    row = [0] * (len(b) + 1)
    for x in a:
        prev = 0
        for j, y in enumerate(b):
            prev, row[j + 1] = row[j + 1], prev + 1 if x == y else max(row[j + 1], row[j])
    return row[-1]


def test_common_subsequence():
    assert _common_subsequence([1, 2, 3, 4], [1, 2, 9, 4]) == 3
    assert _common_subsequence([1, 2, 3], [3, 2, 1]) == 1
    assert _common_subsequence([], [1]) == 0 and _common_subsequence([5, 5], [5, 5]) == 2


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(_good_frame, st.sampled_from(["ok", "truncate", "flip", "garbage"]),
                          st.integers(0, 10 ** 6), st.binary(min_size=1, max_size=12)),
                min_size=1, max_size=12),
       st.integers(1, 50))
def test_fuzz_corrupted_streams_keep_every_intact_frame(items, chunk):
    stream, intact, damaged = b"", [], 0
    for frame, how, r, junk in items:
        if how == "truncate":
            stream += frame[: 1 + r % (len(frame) - 1)]
            damaged += 1
        elif how == "flip":
            i = 2 + r % (len(frame) - 2)  # corrupt anything after the header
            bit = 1 << (r // 7 % 8)
            stream += frame[:i] + bytes([frame[i] ^ bit]) + frame[i + 1:]
            damaged += 1
        elif how == "garbage":
            stream += junk.replace(b"\xaa", b"\x00") + frame
            intact.append(frame)
        else:
            stream += frame
            intact.append(frame)
    dec = FrameDecoder()
    out = []
    for i in range(0, len(stream), chunk):
        out.extend(f.raw for f in dec.feed(stream[i:i + chunk]))
    # every intact frame comes out, in order, except that each damaged frame may cost one: a
    # truncated frame completed by the next frame's bytes passes the one-byte checksum 1 time in
    # 256 and swallows that frame's header. So: intact frames missing from the longest common
    # subsequence of intact and decoded frames, at most one per damaged frame.
    assert len(intact) - _common_subsequence(intact, out) <= damaged
    assert dec.counters["frames"] == len(out)
    if damaged == 0:
        assert out == intact
        assert dec.rejected == 0


def test_status_struct_layout_is_19_int16_and_2_spare():
    assert struct.calcsize(">19h") + 2 + 5 == 45
    assert GYRO_SCALE > 0
