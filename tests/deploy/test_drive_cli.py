"""`smartbsp drive` through the real command line against the emulated motor board: a bad argument
exits with status 2 in one line naming the option, before any port opens, and the board never
receives a moving command; a failure at run time is one line and exit status 1, the car stopped."""
import logging
import socket

import pytest

from deploy.emulators import EmulatedJetRacerBoard, PtyLink
from smartbsp.cli import main


@pytest.fixture(autouse=True)
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the run log's default folder, runs/drive/<time>, lands here


@pytest.fixture
def board(tmp_path):
    with EmulatedJetRacerBoard(PtyLink(str(tmp_path / "ttyACM0")), watchdog_s=1.0) as b:
        yield b


def free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def drive_args(board, *extra, lidar=None):
    return ["drive", "--bridge", "serial:" + board.url, "--lidar", lidar or f"udp://127.0.0.1:{free_udp_port()}",
            "--goal", "1", "0", "--planner", "exact", "--time-limit", "2", *extra]


def moving_commands(board):
    return [c for c in board.velocity_log if c.vx != 0.0 or c.vy != 0.0 or c.yaw_rate != 0.0]


def assert_one_line_error(caplog, capsys, *fragments):
    errors = [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1, errors
    assert "\n" not in errors[0]
    for fragment in fragments:
        assert fragment in errors[0]
    out = capsys.readouterr()
    assert "Traceback" not in out.out + out.err and "Traceback" not in caplog.text
    return errors[0]


BAD = [
    (["--goal", "nan", "0"], "--goal"),
    (["--goal", "inf", "0"], "--goal"),
    (["--goal", "1e308", "0"], "--goal"),
    (["--lidar-mount", "0.06", "0", "nan"], "--lidar-mount"),
    (["--lidar-mount", "5", "0", "180"], "--lidar-mount"),
    (["--goal-tolerance", "-1"], "--goal-tolerance"),
    (["--goal-tolerance", "nan"], "--goal-tolerance"),
    (["--time-limit", "0"], "--time-limit"),
    (["--time-limit", "inf"], "--time-limit"),
    (["--speed", "nan"], "--speed"),
    (["--speed", "5"], "--speed"),
    (["--fov-deg", "400"], "--fov-deg"),
    (["--range-m", "-3"], "--range-m"),
    (["--replan-fraction", "0"], "--replan-fraction"),
    (["--lidar-reconnect-timeout", "-1"], "--lidar-reconnect-timeout"),
    (["--bridge", "can:nosuchiface:x"], "nosuchiface"),
    (["--bridge", "can:socketcan:nosuchcan0"], "nosuchcan0"),
    (["--bridge", "usb:/dev/x"], "--bridge"),
    (["--lidar", "udp://127.0.0.1:99999"], "--lidar"),
    (["--lidar", "udp://127.0.0.1:0"], "--lidar"),
    (["--lidar", "tcp://x"], "--lidar"),
    (["--planner", "smartbsp", "--models", "/nonexistent/models"], "/nonexistent/models"),
    (["--log", "/proc/smartbsp/run.mcap"], "--log"),
    (["--out", "/proc/smartbsp"], "--out"),
    (["--providers", "NoSuchExecutionProvider"], "NoSuchExecutionProvider"),
]


@pytest.mark.parametrize("extra,fragment", BAD, ids=[" ".join(b[0]) for b in BAD])
def test_a_bad_argument_exits_2_before_the_car_moves(board, tmp_path, caplog, capsys, extra, fragment):
    assert main(drive_args(board, *extra)) == 2
    assert_one_line_error(caplog, capsys, fragment)
    assert moving_commands(board) == []
    assert not (tmp_path / "runs").exists()  # no run log either


def test_a_failure_at_run_time_is_one_line_exit_1_and_the_motor_link_never_opens(board, caplog, capsys):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        assert main(drive_args(board, lidar=f"udp://127.0.0.1:{port}")) == 1
    message = assert_one_line_error(caplog, capsys, "smartbsp drive failed", "cannot bind", "--debug")
    assert "LidarError" in message
    assert len(board.velocity_log) == 0  # the LiDAR opens first: the bridge was never opened


def test_without_scans_the_car_is_held_stopped_until_the_time_limit(board, tmp_path, caplog):
    caplog.set_level(logging.INFO)
    assert main(drive_args(board, "--time-limit", "1", "--out", str(tmp_path / "run"))) == 1  # not reached
    assert (tmp_path / "run" / "run.mcap").is_file()
    assert len(board.velocity_log) > 10  # the bridge talked to the board all along
    assert moving_commands(board) == []
    assert "time_limit" in caplog.text


def test_debug_prints_the_traceback(board, caplog):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        assert main(drive_args(board, "--debug", lidar=f"udp://127.0.0.1:{port}")) == 1
    assert "Traceback" in caplog.text
