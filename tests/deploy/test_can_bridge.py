"""The CAN bridge: DBC against bytes written by hand, end to end on python-can's virtual bus
against the emulated CAN board, and across processes on slcan over socket://127.0.0.1."""
import itertools
import math
import subprocess
import sys
import time

import can
import pytest
from bridge_testing import FakeClock, drive_until, ready, tick, tick_until, wait_until

from deploy.bridge import BridgeDisconnectedError, BridgeParams, BridgeTimeoutError, make_bridge
from deploy.bridge.can_bridge import CanBridge, load_dbc
from deploy.emulators import EmulatedCanBoard, SlcanTcpPeer
from smartbsp.vehicle import JETRACER

FAST = BridgeParams(host_watchdog_s=0.3, status_timeout_s=0.15, reconnect_interval_s=0.05)
# On a FakeClock (tests/deploy/bridge_testing.py), a frame every 1/64 s: a command is stopped on the
# 20th period after it (0.3125 s > 0.3 s), the board's last status stale on the 10th (0.156 s > 0.15 s)
FAKE = BridgeParams(command_period_s=1 / 64, host_watchdog_s=0.3, status_timeout_s=0.15, reconnect_interval_s=0.05)
WATCHDOG_PERIODS = int(FAKE.host_watchdog_s / FAKE.command_period_s) + 1
SILENT_PERIODS = int(FAKE.status_timeout_s / FAKE.command_period_s) + 1
_channels = itertools.count()


@pytest.fixture
def channel():
    return f"test-can-{next(_channels)}-{time.monotonic_ns()}"


@pytest.fixture
def board(channel):
    with can.Bus(interface="virtual", channel=channel) as bus, EmulatedCanBoard(bus) as emu:
        yield emu


def test_dbc_messages_cycle_times_and_bytes_by_hand():
    db = load_dbc()
    cmd = db.get_message_by_name("HostCommand")
    assert (cmd.frame_id, cmd.length, cmd.cycle_time) == (0x100, 5, 20)
    assert db.get_message_by_name("BoardStatus").cycle_time == 20
    assert db.get_message_by_name("HostHeartbeat").cycle_time == 100
    assert db.get_message_by_name("BoardHeartbeat").cycle_time == 100
    # speed 0.25 m/s -> 250 = 0x00FA, little-endian FA 00; steer -0.1 rad -> -1000 = 0xFC18 -> 18 FC
    assert cmd.encode({"speed": 0.25, "steer": -0.1, "counter": 7}) == bytes([0xFA, 0x00, 0x18, 0xFC, 0x07])
    # wheel speed 0.2 -> 200 = C8 00, steer 0.3 -> 3000 = 0x0BB8 -> B8 0B, faults watchdog + sequence
    # (bits 0 and 4 of byte 4) = 0x11, counter 9
    status = db.decode_message(0x101, bytes([0xC8, 0x00, 0xB8, 0x0B, 0x11, 0x09]))
    assert status["wheel_speed"] == pytest.approx(0.2) and status["steer_angle"] == pytest.approx(0.3)
    assert (status["fault_watchdog"], status["fault_overcurrent"], status["fault_sequence"]) == (1, 0, 1)
    assert status["counter"] == 9


def test_virtual_bus_end_to_end(board, channel):
    with CanBridge("virtual", channel, params=FAST) as bridge:
        bridge.wait_ready(3.0)

        def steady():
            cmd, odo = board.command, bridge.odometry
            return (cmd.speed == pytest.approx(0.2) and cmd.steer == pytest.approx(0.3, abs=1e-4)
                    and odo.v == pytest.approx(0.2) and odo.yaw_rate == pytest.approx(0.2 * 0.3093 / 0.145, rel=0.01)
                    and odo.x > 0.01 and odo.yaw > 0.0 and bridge.board_state == "driving")

        drive_until(bridge, 0.2, 0.3, steady, what="the odometry at the commanded speed")
        cmd = board.command
        assert cmd.speed == pytest.approx(0.2) and cmd.steer == pytest.approx(0.3, abs=1e-4)
        odo = bridge.odometry
        assert odo.v == pytest.approx(0.2) and odo.yaw_rate == pytest.approx(0.2 * 0.3093 / 0.145, rel=0.01)
        assert odo.x > 0.01 and odo.yaw > 0.0
        assert bridge.board_state == "driving" and bridge.board_faults == frozenset()
        wait_until(lambda: board.host_state == 1, what="host heartbeat 'driving'")
    wait_until(lambda: board.command.speed == 0.0, what="stop on close")
    assert board.sequence_errors == 0
    seen = board.counters_seen
    assert all((b - a) % 256 == 1 for a, b in zip(seen, seen[1:]))


def test_clamp_and_host_watchdog(board, channel):
    clock = FakeClock()
    with CanBridge("virtual", channel, params=FAKE, clock=clock) as bridge:
        ready(bridge, clock)
        # 3 rad/s for 1/64 s a frame: the 0.6 rad limit on the 13th frame
        ramp = math.ceil(JETRACER.max_steer_rad / (JETRACER.max_steer_rate_radps * FAKE.command_period_s))
        for _ in range(ramp):
            bridge.send_command(9.0, -3.0)
            sent = tick(bridge, clock)
        assert (sent.reason, sent.speed) == ("command", JETRACER.max_speed_mps)
        assert sent.steer == pytest.approx(-JETRACER.max_steer_rad)
        wait_until(lambda: board.command.speed == pytest.approx(JETRACER.max_speed_mps)
                   and board.command.steer == pytest.approx(-JETRACER.max_steer_rad, abs=1e-4), what="full lock")
        # the frames since the last command, the loop's last one first
        after = [sent] + [tick(bridge, clock) for _ in range(WATCHDOG_PERIODS - 1)]
        assert [s.reason for s in after] == ["command"] * (WATCHDOG_PERIODS - 1) + ["watchdog"]
        assert bridge.counters["watchdog_stops"] == 1
        wait_until(lambda: board.command.speed == 0.0 and board.command.steer == 0.0, what="stopped")
        assert not board.command.watchdog


def test_board_watchdog_sets_its_fault_bit(channel):
    db = load_dbc()
    cmd = db.get_message_by_name("HostCommand")
    with can.Bus(interface="virtual", channel=channel) as bus, \
            can.Bus(interface="virtual", channel=channel) as host, \
            EmulatedCanBoard(bus, watchdog_s=0.1) as emu:
        host.send(can.Message(arbitration_id=0x100, is_extended_id=False,
                              data=cmd.encode({"speed": 0.2, "steer": 0.0, "counter": 0})))
        wait_until(lambda: emu.command.speed == pytest.approx(0.2), what="command")
        wait_until(lambda: emu.watchdog_trips == 1, what="board watchdog")
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            msg = host.recv(0.1)
            if msg is not None and msg.arbitration_id == 0x101:
                status = db.decode_message(0x101, msg.data)
                if status["fault_watchdog"]:
                    assert status["wheel_speed"] == 0.0
                    break
        else:
            raise AssertionError("no status with fault_watchdog")


def test_silent_board_and_bad_frames(board, channel):
    clock = FakeClock()
    with CanBridge("virtual", channel, params=FAKE, clock=clock) as bridge, \
            can.Bus(interface="virtual", channel=channel) as noise:
        ready(bridge, clock)
        noise.send(can.Message(arbitration_id=0x101, is_extended_id=False, data=b"\x01"))  # short status
        noise.send(can.Message(arbitration_id=0x555, is_extended_id=False, data=b"\x00" * 8))
        wait_until(lambda: bridge.rx_counters["bad_frame"] == 1 and bridge.rx_counters["unknown_id"] == 1,
                   what="bad frames counted")
        bridge.check()
        board.silent = True
        sent = []
        while not sent or sent[-1].reason == "command":
            bridge.check()
            bridge.send_command(0.2, 0.0)
            sent.append(tick(bridge, clock, status=False))
            # one status may still be on its way when the board goes silent: the window starts at the
            # last status the bridge read (checked exactly below)
            assert len(sent) <= SILENT_PERIODS + 1
        # held on the first frame more than status_timeout_s after the board's last status
        assert sent[-1].reason == "no_status" and sent[-1].speed == 0.0
        assert sent[-1].timestamp - bridge.odometry.timestamp == SILENT_PERIODS * FAKE.command_period_s
        with pytest.raises(BridgeTimeoutError, match="can virtual"):
            bridge.check()
        wait_until(lambda: board.command.speed == 0.0, what="held stopped")
        board.silent = False
        tick_until(bridge, clock, lambda s: s.reason == "watchdog", status=False, what="the status back")
        bridge.check()


def test_counter_gap_is_reported_by_the_board(board, channel):
    with CanBridge("virtual", channel, params=FAST) as bridge:
        bridge.wait_ready(3.0)
        bridge._counter = (bridge._counter + 5) & 0xFF  # a lost frame
        wait_until(lambda: "fault_sequence" in bridge.board_faults, what="sequence fault")
        wait_until(lambda: not bridge.board_faults, what="fault cleared")
    assert board.sequence_errors == 1


def test_slcan_peer_in_process_relays_both_ways(channel):
    with can.Bus(interface="virtual", channel=channel) as bus, \
            can.Bus(interface="virtual", channel=channel) as other, \
            SlcanTcpPeer(bus) as peer, \
            can.Bus(interface="slcan", channel=peer.url, bitrate=500000, sleep_after_open=0.0) as slcan:
        wait_until(lambda: peer.is_open, what="slcan open")
        assert peer.bitrate_code == "S6"
        slcan.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x01\x02"))
        got = other.recv(2.0)
        assert got.arbitration_id == 0x123 and bytes(got.data) == b"\x01\x02"
        other.send(can.Message(arbitration_id=0x1ABCDE, is_extended_id=True, data=b"\xff"))
        msg = None
        deadline = time.monotonic() + 2.0
        while msg is None and time.monotonic() < deadline:
            msg = slcan.recv(0.1)
        assert msg.arbitration_id == 0x1ABCDE and msg.is_extended_id and bytes(msg.data) == b"\xff"


def test_slcan_across_processes(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "deploy.emulators.can_board", "--slcan-port", "0"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        port = int(proc.stdout.readline())
        with make_bridge(f"can:slcan:socket://127.0.0.1:{port}", params=FAST) as bridge:
            bridge.wait_ready(5.0)
            # the other process echoes our command
            drive_until(bridge, 0.2, 0.0, lambda: bridge.odometry.v == pytest.approx(0.2)
                        and bridge.board_state == "driving", what="the command echoed")
            bridge.stop()
            wait_until(lambda: bridge.odometry.v == 0.0, what="stop echoed")
            proc.kill()  # the adapter disappears
            proc.wait(5)
            wait_until(lambda: not bridge.connected, what="disconnect detected")
            with pytest.raises(BridgeDisconnectedError):
                bridge.check()
    finally:
        if proc.poll() is None:
            proc.stdin.close()
            proc.wait(5)
        proc.stdout.close()
        proc.stderr.close()
