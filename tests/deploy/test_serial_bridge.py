"""The real serial bridge against the emulated JetRacer board, end to end over a pty and TCP."""
import math
import os
import re
import signal
import subprocess
import sys
import textwrap
import time

import pytest
import serial
from bridge_testing import FakeClock, drive_until, ready, tick, tick_until, wait_until

from deploy.bridge import (
    BoardCalibration,
    BridgeDisconnectedError,
    BridgeError,
    BridgeParams,
    BridgeSpecError,
    BridgeTimeoutError,
    SerialBridge,
    load_board_calibration,
    make_bridge,
    parse_bridge_spec,
)
from deploy.bridge.jetracer_protocol import BoardParams, SteeringCoefficients, encode_velocity
from deploy.emulators import EmulatedJetRacerBoard, PtyLink, TcpLink
from smartbsp.errors import InputError
from smartbsp.vehicle import JETRACER, yaw_rate_from_steer

FAST = BridgeParams(host_watchdog_s=0.3, status_timeout_s=0.15, reconnect_interval_s=0.05)
# On a FakeClock (tests/deploy/bridge_testing.py), one frame every 1/64 s: a command still passes
# 19 periods after it was sent (0.297 s) and is stopped on the 20th (0.3125 s > 0.3 s); the board's
# last status still counts 9 periods on (0.141 s) and not on the 10th (0.156 s > 0.15 s)
FAKE = BridgeParams(command_period_s=1 / 64, host_watchdog_s=0.3, status_timeout_s=0.15, reconnect_interval_s=0.05)
WATCHDOG_PERIODS = int(FAKE.host_watchdog_s / FAKE.command_period_s) + 1
SILENT_PERIODS = int(FAKE.status_timeout_s / FAKE.command_period_s) + 1
L = JETRACER.wheelbase_m


@pytest.fixture
def board(tmp_path):
    with EmulatedJetRacerBoard(PtyLink(str(tmp_path / "ttyJETRACER")), watchdog_s=1.0) as emu:
        yield emu


@pytest.fixture(params=["pty", "tcp"])
def any_board(request, tmp_path):
    link = PtyLink(str(tmp_path / "ttyJETRACER")) if request.param == "pty" else TcpLink()
    with EmulatedJetRacerBoard(link, watchdog_s=1.0) as emu:
        yield emu


def test_commands_reach_the_board_as_bicycle_model_and_odometry_comes_back(any_board):
    board = any_board
    with SerialBridge(board.url, params=FAST) as bridge:
        bridge.wait_ready(3.0)

        def steady():
            odo = bridge.odometry
            cmd = board.command
            return (cmd.vx == pytest.approx(0.2)
                    and cmd.yaw_rate == pytest.approx(yaw_rate_from_steer(0.2, 0.3, L), abs=1e-3)
                    and odo.v == pytest.approx(0.2, abs=0.05) and odo.yaw_rate == pytest.approx(cmd.yaw_rate, abs=0.15)
                    and odo.x > 0.01 and odo.yaw > 0.0)

        drive_until(bridge, 0.2, 0.3, steady, what="the odometry at the commanded speed")
        cmd = board.command
        assert cmd.vx == pytest.approx(0.2)
        assert cmd.vy == 0.0  # never linear x copied into y
        assert cmd.yaw_rate == pytest.approx(yaw_rate_from_steer(0.2, 0.3, L), abs=1e-3)
        odo = bridge.odometry
        assert odo.v == pytest.approx(0.2, abs=0.05)
        assert odo.yaw_rate == pytest.approx(cmd.yaw_rate, abs=0.15)
        assert odo.x > 0.01 and odo.yaw > 0.0  # driving forward and turning left
        assert bridge.latest_status.wheel_speed_right > bridge.latest_status.wheel_speed_left
    assert all(c.vy == 0.0 for c in board.velocity_log)


def test_commands_are_clamped_and_steering_is_rate_limited(board):
    clock = FakeClock()
    with SerialBridge(board.url, params=FAKE, clock=clock) as bridge:
        ready(bridge, clock)
        sent = []
        for _ in range(16):
            bridge.send_command(5.0, 2.0)
            sent.append(tick(bridge, clock))
        assert bridge.counters["clamped"] == 16
        assert all(s.reason == "command" and s.speed == JETRACER.max_speed_mps for s in sent)
        # 3 rad/s for 1/64 s a frame: 0.047 rad more each frame, the 0.6 rad limit on the 13th
        step = JETRACER.max_steer_rate_radps * FAKE.command_period_s
        ramp = math.ceil(JETRACER.max_steer_rad / step)
        assert [s.steer for s in sent[:ramp - 1]] == pytest.approx([step * (i + 1) for i in range(ramp - 1)])
        assert [s.steer for s in sent[ramp - 1:]] == pytest.approx([JETRACER.max_steer_rad] * (17 - ramp))
        want = yaw_rate_from_steer(JETRACER.max_speed_mps, JETRACER.max_steer_rad, L)
        wait_until(lambda: board.command.yaw_rate == pytest.approx(want, abs=1e-3), what="the board at full lock")


def test_host_watchdog_stops_the_car_without_fresh_commands(board):
    clock = FakeClock()
    with SerialBridge(board.url, params=FAKE, clock=clock) as bridge:
        ready(bridge, clock)
        bridge.send_command(0.2, 0.0)
        sent = [tick(bridge, clock)]
        wait_until(lambda: board.command.vx > 0, what="car moving")
        sent += [tick(bridge, clock) for _ in range(WATCHDOG_PERIODS - 1)]
        assert [s.reason for s in sent] == ["command"] * (WATCHDOG_PERIODS - 1) + ["watchdog"]
        assert sent[-2].speed == 0.2 and (sent[-1].speed, sent[-1].steer) == (0.0, 0.0)
        assert tick(bridge, clock).reason == "watchdog"  # held
        assert bridge.counters["watchdog_stops"] == 1
        wait_until(lambda: board.command.vx == 0.0, what="board stopped")
        assert not board.command.watchdog  # stopped by the host's zeros, not the board's own watchdog


def test_board_watchdog_stops_wheels_when_the_host_goes_quiet():
    with EmulatedJetRacerBoard(TcpLink(), watchdog_s=0.1) as emu:
        with serial.serial_for_url(emu.url, timeout=0.1) as port:
            port.write(encode_velocity(0.2, 0.0, 0.1))
            wait_until(lambda: emu.command.vx == pytest.approx(0.2), what="command received")
            wait_until(lambda: emu.watchdog_trips == 1, what="board watchdog")
            assert emu.command.vx == 0.0 and emu.command.watchdog


def test_silent_board_is_reported_and_the_car_held_until_a_fresh_command(board):
    clock = FakeClock()
    with SerialBridge(board.url, params=FAKE, clock=clock) as bridge:
        ready(bridge, clock)
        bridge.send_command(0.2, 0.0)
        tick(bridge, clock)
        wait_until(lambda: board.command.vx == pytest.approx(0.2), what="car moving")
        board.silent = True
        sent = []
        while not sent or sent[-1].reason == "command":
            bridge.check()
            bridge.send_command(0.2, 0.0)  # the planner keeps going...
            sent.append(tick(bridge, clock, status=False))
            # one status may still be on its way when the board goes silent: the window starts at the
            # last status the bridge read (checked exactly below)
            assert len(sent) <= SILENT_PERIODS + 1
        # held on the first frame more than status_timeout_s after the board's last status
        assert sent[-1].reason == "no_status" and (sent[-1].speed, sent[-1].steer) == (0.0, 0.0)
        assert sent[-1].timestamp - bridge.odometry.timestamp == SILENT_PERIODS * FAKE.command_period_s
        with pytest.raises(BridgeTimeoutError, match=bridge.name):
            bridge.check()
        bridge.send_command(0.2, 0.0)
        assert tick(bridge, clock, status=False).reason == "no_status"  # ...the car does not
        wait_until(lambda: board.command.vx == 0.0, what="stop while silent")
        board.silent = False
        tick_until(bridge, clock, lambda s: s.reason == "watchdog", status=False, what="the status back")
        bridge.check()
        assert [tick(bridge, clock).reason for _ in range(3)] == ["watchdog"] * 3  # the old command is not resumed
        assert board.command.vx == 0.0
        bridge.send_command(0.2, 0.0)
        assert tick(bridge, clock).reason == "command"
        wait_until(lambda: board.command.vx == pytest.approx(0.2), what="driving again")
        assert bridge.counters["status_timeouts"] == 1


def test_a_board_that_comes_back_is_seen_while_the_caller_asks_for_a_stop_on_every_tick(board):
    """The drive loop answers a silent board by sending stop() each tick and checking again; the
    bridge must still notice the status come back (it once answered the stop request first and
    skipped its own bookkeeping, so a caller that asked faster than the bridge's 20 ms frame period
    kept the car held for good: seen as HIL's board-reset runs that never drove again)."""
    clock = FakeClock()
    with SerialBridge(board.url, params=FAKE, clock=clock) as bridge:
        ready(bridge, clock)
        board.silent = True
        tick_until(bridge, clock, lambda s: s.reason == "no_status", status=False, what="the silence noticed")
        assert bridge.counters["status_timeouts"] == 1
        board.silent = False
        end = time.monotonic() + 5.0
        while True:
            bridge.stop()  # a stop request before every frame the bridge sends
            try:
                bridge.check()
                break
            except BridgeTimeoutError:
                assert time.monotonic() < end, "the board's status came back but the bridge still reports it silent"
            tick(bridge, clock, status=False)
        assert bridge.last_sent.reason == "stop"


def test_garbage_on_the_line_is_counted_and_status_still_decoded(board):
    with SerialBridge(board.url, params=FAST) as bridge:
        bridge.wait_ready(3.0)
        before = bridge.statuses
        for i in range(20):
            board.inject(bytes([0xAA, 0x55, 0x2D, 0x01]) + bytes(range(i, i + 30)) + b"\x13\x37" * i)
            time.sleep(0.005)
        wait_until(lambda: bridge.statuses > before + 20, what="status after garbage")
        c = bridge.decoder.counters
        assert c["bad_checksum"] + c["bad_length"] + c["unknown_type"] > 0
        assert c["resync_bytes"] > 0
        bridge.check()


@pytest.mark.parametrize("kind", ["pty", "tcp"])
def test_port_that_disappears_is_reported_retried_and_reconnected(kind, tmp_path):
    link = PtyLink(str(tmp_path / "ttyJETRACER")) if kind == "pty" else TcpLink()
    with EmulatedJetRacerBoard(link) as emu, SerialBridge(emu.url, params=FAST) as bridge:
        bridge.wait_ready(3.0)
        drive_until(bridge, 0.2, 0.0, lambda: emu.command.vx == pytest.approx(0.2), what="moving")
        link.unplug()
        wait_until(lambda: not bridge.connected, what="disconnect detected")
        with pytest.raises(BridgeDisconnectedError, match=bridge.name):
            bridge.check()
        bridge.send_command(0.2, 0.0)  # not an error: the bridge holds the car and retries
        # (pyserial's socket:// sleeps 0.3 s in close() before the first retry)
        wait_until(lambda: bridge.counters["open_failures"] >= 2, what="retries")
        link.replug()
        bridge.wait_ready(3.0)
        assert bridge.counters["disconnects"] == 1 and bridge.counters["reconnects"] == 1, bridge.counters
        n = len(emu.velocity_log)
        wait_until(lambda: len(emu.velocity_log) >= n + 3, what="frames after the reconnect")
        after = list(emu.velocity_log)[n - 1:]
        assert all(c.vx == 0.0 for c in after)  # stopped until a fresh command
        drive_until(bridge, 0.15, 0.0, lambda: emu.command.vx == pytest.approx(0.15), what="driving again")


def test_receive_thread_failure_is_handed_to_the_caller_after_a_stop(board):
    bridge = SerialBridge(board.url, params=FAST)
    with bridge:
        bridge.wait_ready(3.0)
        drive_until(bridge, 0.2, 0.0, lambda: board.command.vx > 0, what="moving")

        def broken(status, t):
            raise RuntimeError("odometry exploded")

        bridge._odom.update = broken  # a bug in the receive path
        wait_until(lambda: bridge.error is not None, what="thread failure")
        with pytest.raises(BridgeError, match="odometry exploded") as info:
            bridge.send_command(0.2, 0.0)
        assert isinstance(info.value.__cause__, RuntimeError)
        wait_until(lambda: board.command.vx == 0.0, what="stop after failure")
        assert bridge.last_sent.reason == "stop"


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_leaving_the_block_by_exception_sends_a_stop(board, exc):
    with pytest.raises(exc):
        with SerialBridge(board.url, params=FAST) as bridge:
            bridge.wait_ready(3.0)
            drive_until(bridge, 0.2, 0.1, lambda: board.command.vx > 0, what="moving")
            raise exc()
    wait_until(lambda: board.command.vx == 0.0, what="stopped")
    last = board.velocity_log[-1]
    assert (last.vx, last.yaw_rate) == (0.0, 0.0)
    assert not bridge.running


def test_stop_is_immediate_and_holds(board):
    clock = FakeClock()
    with SerialBridge(board.url, params=FAKE, clock=clock) as bridge:
        ready(bridge, clock)
        for _ in range(5):
            bridge.send_command(0.2, 0.3)
            moving = tick(bridge, clock)
        assert moving.reason == "command" and moving.speed == 0.2 and moving.steer > 0.2
        bridge.stop()
        stop = tick(bridge, clock)
        assert (stop.reason, stop.speed, stop.steer) == ("stop", 0.0, 0.0)  # the next frame, steering centred at once
        assert [tick(bridge, clock).reason for _ in range(3)] == ["watchdog"] * 3  # held until a fresh command
        wait_until(lambda: board.command.vx == 0.0, what="stopped")


def test_non_finite_command_stops_and_names_the_field(board):
    with SerialBridge(board.url, params=FAST) as bridge:
        bridge.wait_ready(3.0)
        with pytest.raises(ValueError, match="steer"):
            bridge.send_command(0.1, float("nan"))


# Written by hand from docs/protocols.md. The vendor driver's default parameters: kp 350 = 01 5E,
# ki 120 = 00 78, kd 0, linear correction 1.0 -> 1000 = 03 E8, servo bias 0.
# 170+85+15+18 +1+94 +0+120 +0+0 +3+232 +0+0 = 738 = 2*256 + 226 -> E2
DEFAULT_PARAMS_FRAME = bytes.fromhex("AA 55 0F 12 01 5E 00 78 00 00 03 E8 00 00 E2")
# kp 400 = 01 90, ki 100 = 00 64, kd 5 = 00 05, linear correction 0.95 -> 950 = 03 B6, bias -20 = FF EC.
# 170+85+15+18 +1+144 +0+100 +0+5 +3+182 +255+236 = 1214 = 4*256 + 190 -> BE
CAR_PARAMS_FRAME = bytes.fromhex("AA 55 0F 12 01 90 00 64 00 05 03 B6 FF EC BE")
# a 1.0 = 3F800000, b -2.0 = C0000000, c 0.5 = 3F000000, d 1500.0 = 44BB8000, little-endian.
# 170+85+21+19 +128+63 +192 +63 +128+187+68 = 1124 = 4*256 + 100 -> 64
CAR_COEFF_FRAME = bytes.fromhex("AA 55 15 13 00 00 80 3F 00 00 00 C0 00 00 00 3F 00 80 BB 44 64")


def test_start_sends_the_vendor_default_params_and_coefficients_before_driving(board):
    with SerialBridge(board.url, params=FAST) as bridge:
        bridge.wait_ready(3.0)
        wait_until(lambda: len(board.velocity_log) > 0, what="a velocity frame")
    assert board.config_frames[0] == DEFAULT_PARAMS_FRAME  # parameters first, as the vendor's driver
    assert board.config_frames[1][:4] == bytes.fromhex("AA 55 15 13")
    c = board.coefficients  # float32 of the published launch file's a, b, c, d
    assert c.a == pytest.approx(-0.016073, rel=1e-7) and c.b == pytest.approx(0.176183, rel=1e-7)
    assert c.c == pytest.approx(-23.428084, rel=1e-7) and c.d == 1500.0
    assert board.params == BoardParams(350, 120, 0, 1.0, 0)
    assert board.velocity_before_config == 0 and board.config_rejects == 0


def test_a_cars_calibration_file_goes_out_at_start_and_again_after_a_reconnect(tmp_path):
    path = tmp_path / "car.json"
    path.write_text('{"kp": 400, "ki": 100, "kd": 5, "linear_correction": 0.95, "servo_bias": -20,'
                    ' "a": 1.0, "b": -2.0, "c": 0.5, "d": 1500}')
    link = PtyLink(str(tmp_path / "ttyJETRACER"))
    with EmulatedJetRacerBoard(link) as board:
        with make_bridge("serial:" + board.url, calibration=load_board_calibration(path), params=FAST) as bridge:
            bridge.wait_ready(3.0)
            wait_until(lambda: len(board.config_frames) >= 2, what="the calibration")
            assert board.config_frames == [CAR_PARAMS_FRAME, CAR_COEFF_FRAME]
            link.unplug()
            wait_until(lambda: not bridge.connected, what="the unplug noticed")
            link.replug()
            wait_until(lambda: len(board.config_frames) == 4, timeout=5.0, what="calibration after the reconnect")
            bridge.wait_ready(3.0)
        assert board.config_frames[2:] == [CAR_PARAMS_FRAME, CAR_COEFF_FRAME]
        assert board.params == BoardParams(400, 100, 5, 0.95, -20)
        assert board.velocity_before_config == 0


def test_set_params_and_coefficients_reach_the_board(board):
    coeffs = SteeringCoefficients(1.0, -2.0, 0.5, 1500.0)
    with SerialBridge(board.url, params=FAST) as bridge:
        bridge.wait_ready(3.0)
        bridge.set_params(BoardParams(400, 100, 5, 0.95, -20))
        bridge.set_steering_coefficients(coeffs)
        wait_until(lambda: board.config_frames[-2:] == [CAR_PARAMS_FRAME, CAR_COEFF_FRAME], what="params")
    assert board.params == BoardParams(400, 100, 5, 0.95, -20) and board.coefficients == coeffs


def test_the_board_refuses_params_outside_the_published_ranges(board):
    # kp 5000 = 13 88 (above 2000): 170+85+15+18 +19+136 +0+120 +0+0 +3+232 +0+0 = 798 = 3*256 + 30 -> 1E
    with serial.Serial(board.url, 115200, timeout=0.1) as port:
        port.write(bytes.fromhex("AA 55 0F 12 13 88 00 78 00 00 03 E8 00 00 1E"))
        wait_until(lambda: board.config_rejects == 1, what="the refusal")
    assert board.params is None


@pytest.mark.parametrize("doc,field", [
    ('{"kp": 5000}', "kp = 5000 not in 0..2000"),
    ('{"servo_bias": -501}', "servo_bias"),
    ('{"kp": 1.5}', "kp must be an integer"),
    ('{"linear_correction": 0}', "linear_correction"),
    ('{"a": 1e39}', "steering coefficient a"),
    ('{"d": "1500"}', "d must be a number"),
    ('{"speed": 1}', "unknown field 'speed'"),
    ('[1, 2]', "JSON object"),
    ('{"kp": ', "not JSON"),
])
def test_bad_calibration_file_names_the_file_and_field(tmp_path, doc, field):
    path = tmp_path / "car.json"
    path.write_text(doc)
    with pytest.raises(InputError, match=re.escape(field)) as info:
        load_board_calibration(path)
    assert str(path) in str(info.value)


def test_calibration_is_for_the_serial_board_only():
    with pytest.raises(BridgeSpecError, match="serial"):
        make_bridge("can:virtual:x", calibration=BoardCalibration())


def test_sigterm_unwinds_and_sends_a_stop():
    with EmulatedJetRacerBoard(TcpLink()) as emu:
        script = textwrap.dedent("""
            import sys, time
            from deploy.bridge import make_bridge, sigterm_raises
            with sigterm_raises(), make_bridge(sys.argv[1]) as bridge:
                bridge.wait_ready(5.0)
                while True:
                    bridge.send_command(0.2, 0.0)
                    time.sleep(0.02)
        """)
        proc = subprocess.Popen([sys.executable, "-c", script, "serial:" + emu.url],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            wait_until(lambda: emu.command.vx > 0, timeout=20.0, what="child driving")
            proc.send_signal(signal.SIGTERM)
            _, err = proc.communicate(timeout=10)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        assert proc.returncode == 128 + signal.SIGTERM, err.decode()
        last = emu.velocity_log[-1]
        assert (last.vx, last.yaw_rate) == (0.0, 0.0)


def test_bridge_specs():
    assert parse_bridge_spec("serial:///dev/ttyACM0") == ("serial", "/dev/ttyACM0")
    assert parse_bridge_spec("serial:/dev/ttyACM0") == ("serial", "/dev/ttyACM0")
    assert parse_bridge_spec("serial:loop://") == ("serial", "loop://")
    assert parse_bridge_spec("can:socketcan:can0") == ("can", "socketcan", "can0")
    assert parse_bridge_spec("can:slcan:socket://127.0.0.1:7000") == ("can", "slcan", "socket://127.0.0.1:7000")
    for bad in ("usb:/dev/ttyACM0", "/dev/ttyACM0", "serial:", "can:virtual", "can::x"):
        with pytest.raises(BridgeSpecError, match="bridge spec") as info:
            make_bridge(bad)
        assert isinstance(info.value, InputError) and isinstance(info.value, ValueError)


def test_loop_url_sends_frames_but_never_drives_without_status():
    params = BridgeParams(status_timeout_s=0.05)
    with make_bridge("serial:loop://", params=params) as bridge:
        bridge.send_command(0.2, 0.0)
        wait_until(lambda: bridge.unexpected_frames > 3, what="own frames looped back")
        with pytest.raises(BridgeTimeoutError):
            bridge.wait_ready(0.1)
        assert all(s.speed == 0.0 for s in bridge.sent_log)


def test_pty_link_survives_a_host_that_never_reads(tmp_path):
    with EmulatedJetRacerBoard(PtyLink(), status_period_s=0.001) as emu:
        wait_until(lambda: emu.status_sent > 200, what="status with nobody listening")
    assert os.path.exists("/dev/ptmx")


def test_unknown_fields_are_named_in_errors():
    assert "yaw" in str(pytest.raises(ValueError, encode_velocity, 0.0, 0.0, math.inf).value)


def test_drive_refuses_a_bad_calibration_file_before_opening_anything(tmp_path, caplog):
    from smartbsp.cli import main

    path = tmp_path / "car.json"
    path.write_text('{"kp": 9999}')
    assert main(["drive", "--bridge", "serial:loop://", "--lidar", "udp://127.0.0.1:9", "--goal", "1", "0",
                 "--board-calibration", str(path)]) == 2
    assert f"board calibration {path}: kp = 9999 not in 0..2000" in caplog.text
