"""The fault hooks of the emulator layer (FaultyLink, FaultyBus, a board reset, a blinded
RPLIDAR) and what the car's side makes of a reset board (the serial bridge rebases its pose)."""
import collections
import math
import time

import pytest
from bridge_testing import wait_until

from deploy.bridge.jetracer_protocol import BoardStatus
from deploy.bridge.serial_bridge import StatusOdometry
from deploy.emulators import EmulatedJetRacerBoard, EmulatedRPLidar, FaultyLink, LidarState
from deploy.emulators.links import ByteLink

# 0x11 velocity frame vx 0.25, vy 0, yaw rate -0.5, by hand (as tests/deploy/test_jetracer_protocol.py)
VELOCITY_FRAME = bytes([0xAA, 0x55, 0x0B, 0x11, 0x00, 0xFA, 0x00, 0x00, 0xFE, 0x0C, 0x1F])


class MemoryLink(ByteLink):
    """The wire as two byte queues: what the device wrote, what the host will send it."""

    url = "memory"

    def __init__(self):
        self.written = bytearray()
        self.incoming = collections.deque()
        self.plugged = True

    def read(self, max_bytes, timeout):
        if self.incoming:
            return self.incoming.popleft()
        time.sleep(min(timeout, 0.001))
        return b""

    def write(self, data):
        self.written += data
        return len(data)

    def unplug(self):
        self.plugged = False

    def replug(self):
        self.plugged = True

    def close(self):
        self.unplug()


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_a_clean_faulty_link_passes_bytes_both_ways_unchanged():
    inner = MemoryLink()
    link = FaultyLink(inner)
    assert link.write(VELOCITY_FRAME) == len(VELOCITY_FRAME) and bytes(inner.written) == VELOCITY_FRAME
    inner.incoming.append(b"\xaa\x55")
    assert link.read(100, 0.0) == b"\xaa\x55"
    assert link.url == "memory"


def test_corruption_garbles_bytes_at_the_rate_and_repeats_for_a_seed():
    outs = []
    for _ in range(2):
        inner = MemoryLink()
        link = FaultyLink(inner, seed=7)
        link.corrupt_rate = 1.0
        link.write(VELOCITY_FRAME)
        out = bytes(inner.written)
        assert len(out) == len(VELOCITY_FRAME) and all(a != b for a, b in zip(out, VELOCITY_FRAME))
        outs.append(out)
    assert outs[0] == outs[1]
    inner = MemoryLink()
    link = FaultyLink(inner, seed=1)
    link.corrupt_rate = 0.1
    for _ in range(1000):
        link.write(VELOCITY_FRAME)
    changed = sum(a != b for a, b in zip(inner.written, VELOCITY_FRAME * 1000))
    assert 0.07 < changed / 11000 < 0.13 and link.counters["bytes_corrupted"] == changed
    link.corrupt_rate = 1.0
    inner.incoming.append(VELOCITY_FRAME)  # the host's bytes are garbled on the way in too
    got = link.read(100, 0.0)
    assert len(got) == len(VELOCITY_FRAME) and all(a != b for a, b in zip(got, VELOCITY_FRAME))


def test_dropping_loses_whole_writes_and_reads_and_silence_loses_the_writes_only():
    inner = MemoryLink()
    link = FaultyLink(inner)
    link.drop_rate = 1.0
    assert link.write(VELOCITY_FRAME) == len(VELOCITY_FRAME)  # accepted, as a UART would, and lost
    inner.incoming.append(VELOCITY_FRAME)
    assert link.read(100, 0.0) == b"" and inner.written == b"" and link.counters["chunks_dropped"] == 2
    link.drop_rate = 0.0
    link.silent = True
    link.write(VELOCITY_FRAME)
    inner.incoming.append(b"\x01")
    assert inner.written == b"" and link.read(100, 0.0) == b"\x01"


def test_latency_holds_bytes_back_either_way_in_order():
    inner, clock = MemoryLink(), Clock()
    link = FaultyLink(inner, clock=clock)
    link.latency_s = 0.1
    link.write(b"a")
    clock.t += 0.05
    link.write(b"b")
    inner.incoming.append(b"x")
    assert link.read(10, 0.0) == b"" and inner.written == b""
    clock.t += 0.06  # "a" is due, "b" not yet
    assert link.read(10, 0.0) == b"" and bytes(inner.written) == b"a"
    clock.t += 0.05
    assert link.read(10, 0.0) == b"x" and bytes(inner.written) == b"ab"
    link.latency_s = 0.0
    link.write(b"c")
    assert bytes(inner.written) == b"abc"


def test_faulty_bus_drops_frames_and_a_bus_off_board_hears_and_says_nothing():
    can = pytest.importorskip("can")
    from deploy.emulators.can_board import FaultyBus

    channel = f"faulty-bus-{time.monotonic_ns()}"
    board_side = can.Bus(interface="virtual", channel=channel)
    host_side = can.Bus(interface="virtual", channel=channel)
    clock = Clock()
    bus = FaultyBus(board_side, clock=clock)
    try:
        msg = can.Message(arbitration_id=0x101, data=b"\x01\x02", is_extended_id=False)
        bus.send(msg)
        assert host_side.recv(0.5).data == b"\x01\x02"
        host_side.send(msg)
        assert bus.recv(0.5).arbitration_id == 0x101
        bus.bus_off = True
        bus.send(msg)
        host_side.send(msg)
        assert host_side.recv(0.05) is None and bus.recv(0.05) is None
        assert bus.counters["frames_dropped"] == 2
        bus.bus_off = False
        bus.latency_s = 0.1
        bus.send(msg)
        assert host_side.recv(0.05) is None  # held back
        clock.t += 0.2
        bus.recv(0.0)  # the bus moves what is due on every call
        assert host_side.recv(0.5) is not None
    finally:
        bus.shutdown()
        host_side.shutdown()


def status(x, y=0.0, yaw=0.0):
    return BoardStatus(gyro=(0.0, 0.0, 0.0), accel=(0.0, 0.0, 9.8), angles_deg=(0.0, 0.0, 0.0), x=x, y=y,
                       yaw=yaw, d_x=0.0, d_y=0.0, d_yaw=0.0, wheel_speed_left=0, wheel_speed_right=0,
                       wheel_setpoint_left=0, wheel_setpoint_right=0)


def test_the_bridge_rebases_the_pose_when_the_board_restarts_its_odometry():
    odo = StatusOdometry(max_speed_mps=0.36, max_jump_m=0.05)
    t = 0.0
    for i in range(51):  # driving along y = 1 facing +x at 0.3 m/s, 50 Hz
        t = i * 0.02
        last = odo.update(status(0.3 * t, 1.0, 0.0), t)
    assert (last.x, last.y) == pytest.approx((0.3, 1.0)) and odo.resets == 0
    # the board reboots (0.5 s) and starts again from its origin, the car having rolled 2 cm
    after = odo.update(status(0.02, 0.0, 0.0), t + 0.52)
    assert odo.resets == 1
    assert (after.x, after.y, after.yaw) == pytest.approx((0.3, 1.0, 0.0))  # continuous, not back at 0
    moved = odo.update(status(0.12, 0.0, 0.0), t + 0.84)  # 10 cm further on the board's new origin
    assert (moved.x, moved.y) == pytest.approx((0.4, 1.0))
    assert odo.resets == 1


def test_legitimate_motion_after_a_gap_is_not_a_reset():
    odo = StatusOdometry(max_speed_mps=0.36, max_jump_m=0.05)
    odo.update(status(1.0), 0.0)
    got = odo.update(status(1.3), 1.0)  # 0.3 m in 1 s of lost frames: the car drove it
    assert odo.resets == 0 and got.x == pytest.approx(1.3)
    odo.update(status(1.3, yaw=3.1), 1.02)  # half a turn in 20 ms: no car does that
    assert odo.resets == 1


def test_a_reconnected_can_link_keeps_the_integrated_pose_and_skips_the_gap():
    from deploy.bridge.can_bridge import CanOdometry

    odo = CanOdometry(wheelbase_m=0.17)
    for i in range(51):  # 1 s straight at 0.5 m/s
        odo.update(0.5, 0.0, i * 0.02)
    assert odo.x == pytest.approx(0.5)
    odo.restart()  # the link came back (the bridge calls it after every reconnect)
    odo.update(0.5, 0.0, 1.4)  # the first frame after the gap starts afresh: nothing integrated
    assert odo.x == pytest.approx(0.5)
    got = odo.update(0.5, 0.0, 1.42)
    assert got.x == pytest.approx(0.51)


def test_can_odometry_times_frames_by_the_boards_counter_not_by_when_the_host_read_them():
    """1 s at 0.5 m/s in 50 frames of 20 ms: read in bursts (five frames at once, every 0.1 s),
    with two frames lost on the bus, the pose is still the 0.5 m driven; by the host's clock
    it would have been 0.1 m x 10 bursts for the first frame of each burst only."""
    from deploy.bridge.can_bridge import CanOdometry

    odo = CanOdometry(wheelbase_m=0.17, period_s=0.02)
    lost = {17, 33}
    for i in range(51):
        if i not in lost:
            odo.update(0.5, 0.0, 0.1 * (i // 5), counter=(i + 250) & 0xFF)  # wraps past 255
    assert odo.x == pytest.approx(0.5) and odo.y == pytest.approx(0.0)
    odo.update(0.5, 0.0, 5.0 + 0.02, counter=(50 + 250 + 1) & 0xFF)  # after a silence longer than max_gap_s
    assert odo.x == pytest.approx(0.5)
    odo.update(0.5, 0.0, 5.04, counter=(50 + 250 + 1) & 0xFF)  # a repeated counter: no time passed
    assert odo.x == pytest.approx(0.5)


def test_a_board_reset_stops_the_wheels_at_once_and_is_deaf_and_silent_while_it_boots():
    inner = MemoryLink()
    resets = []
    board = EmulatedJetRacerBoard(inner, on_reset=lambda: resets.append(1), status_period_s=0.01)
    with board:
        inner.incoming.append(VELOCITY_FRAME)
        wait_until(lambda: board.command.vx == pytest.approx(0.25), 2.0)
        board.reset(0.3)
        assert board.command.vx == 0.0 and board.command.watchdog and resets == [1]
        sent = board.status_sent
        inner.incoming.append(VELOCITY_FRAME)  # a command while it boots is not heard
        time.sleep(0.15)
        assert board.status_sent == sent and board.command.vx == 0.0
        wait_until(lambda: board.status_sent > sent, 2.0)  # up again
        inner.incoming.append(VELOCITY_FRAME)
        wait_until(lambda: board.command.vx == pytest.approx(0.25), 2.0)
    assert board.resets == 1


def test_a_blinded_rplidar_sends_every_sample_as_no_return():
    inner = MemoryLink()
    angles = [math.radians(a) for a in range(0, 360, 10)]
    lidar = EmulatedRPLidar(inner, lambda now: LidarState(angles, [1.0] * len(angles), now),
                            samples_per_rev=36, rev_hz=20.0)
    lidar.no_returns = True
    with lidar:
        inner.incoming.append(bytes([0xA5, 0x20]))  # SCAN
        wait_until(lambda: len(inner.written) > 7 + 5 * 40, 2.0)
    samples = bytes(inner.written[7:7 + 5 * 36])  # after the 7-byte descriptor
    for k in range(36):
        s = samples[5 * k:5 * k + 5]
        assert s[0] >> 2 == 0 and s[3] == 0 and s[4] == 0  # quality 0, distance 0
