"""`smartbsp emulate` as a subprocess, talked to through its printed ports only: our own drivers
(the serial and CAN bridges, the RPLIDAR driver) and bytes written by hand. The twin's physics
is the oracle: the wall ahead comes closer by exactly what the board's odometry says it drove."""
import json
import math
import os
import queue
import re
import select
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from deploy.bridge import BridgeParams, make_bridge
from deploy.lidar import RPLidar, RPLidarParams
from smartbsp.cli import main
from smartbsp.vehicle import JETRACER

pytest.importorskip("pybullet")

WALL_X = 2.0  # the near face of a wall across the way, 2 m ahead of the start
WORLD = {"name": "emulate_wall", "start": [0.0, 0.0, 0.0], "goal": [1.5, 0.0], "goal_tolerance": 0.3,
         "time_limit": 60.0,
         "obstacles": [{"type": "box", "center": [WALL_X + 0.1, 0.0], "size": [0.2, 3.0], "yaw": 0.0}]}
BRIDGE = BridgeParams(status_timeout_s=1.0)  # the twin may lag on a loaded machine


def start_emulate(tmp_path, *args):
    world = tmp_path / "wall.json"
    world.write_text(json.dumps(WORLD))
    proc = subprocess.Popen([sys.executable, "-m", "smartbsp.cli", "emulate", *args, "--world", str(world)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stdout], daemon=True).start()
    endpoints = {}
    while len(endpoints) < sum(a in ("rplidar", "board", "can-board") for a in args):
        try:
            device, url = lines.get(timeout=60.0).split()
        except queue.Empty:
            proc.kill()
            pytest.fail(f"emulate printed no port: {proc.communicate()[1][-2000:]}")
        endpoints[device] = url
    return proc, endpoints


def end(proc, sig):
    proc.send_signal(sig)
    try:
        err = proc.stderr.read() if proc.wait(timeout=20) is not None else ""
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode == 0, err[-2000:]
    assert "every emulator closed" in err


def drive_until(bridge, speed, done, timeout=15.0):
    deadline = time.monotonic() + timeout
    while not done(bridge.odometry):
        assert time.monotonic() < deadline, f"not there after {timeout} s: {bridge.odometry}"
        bridge.send_command(speed, 0.0)
        time.sleep(0.02)


def wait_for(predicate, what, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"no {what} after {timeout} s"
        time.sleep(0.05)


def range_ahead(lidar) -> float:
    lidar.read_scan(timeout=5.0)  # the newest whole revolution after this moment
    scan = lidar.read_scan(timeout=5.0)
    ahead = np.abs(scan.angles) < math.radians(3)
    return float(np.nanmedian(scan.ranges[ahead]))


def test_board_drives_the_car_and_the_lidar_sees_the_wall_come_closer(tmp_path):
    proc, ports = start_emulate(tmp_path, "board", "rplidar")
    try:
        assert ports["board"].startswith("/dev/pts/") and ports["rplidar"].startswith("/dev/pts/")
        with RPLidar(ports["rplidar"], RPLidarParams(mount_yaw_rad=JETRACER.lidar_mount_yaw_rad)) as lidar, \
                make_bridge("serial:" + ports["board"], JETRACER, params=BRIDGE) as bridge:
            before = range_ahead(lidar)
            assert before == pytest.approx(WALL_X - JETRACER.lidar_mount_x_m, abs=0.01)
            bridge.wait_ready(10.0)
            x0 = bridge.odometry.x
            # drive until the board says 0.3 m (the twin runs in real time, slower on a loaded machine)
            drive_until(bridge, 0.3, lambda odom: odom.x - x0 >= 0.3)
            bridge.stop()
            wait_for(lambda: abs(bridge.odometry.v) < 0.005, "the car at rest")
            driven = bridge.odometry.x - x0
            after = range_ahead(lidar)
        assert 0.3 <= driven < 0.5
        assert before - after == pytest.approx(driven, abs=0.02)
    finally:
        if proc.poll() is None:
            end(proc, signal.SIGTERM)


def _exchange(sock, request: bytes, n: int) -> bytes:
    sock.sendall(request)
    data = b""
    deadline = time.monotonic() + 5.0
    while len(data) < n and time.monotonic() < deadline:
        ready, _, _ = select.select([sock], [], [], 0.2)
        if ready:
            data += sock.recv(n - len(data))
    return data


def test_can_board_over_slcan_and_rplidar_over_tcp_by_hand_then_sigint(tmp_path):
    proc, ports = start_emulate(tmp_path, "can-board", "rplidar", "--link", "tcp://127.0.0.1:0",
                                "--link", "tcp://127.0.0.1:0")
    try:
        assert ports["can-board"].startswith("socket://127.0.0.1:")
        host, port = ports["rplidar"][len("socket://"):].rsplit(":", 1)
        with socket.create_connection((host, int(port)), timeout=5.0) as sock:
            # GET_INFO: A5 50 -> descriptor A5 5A, length 20 (14 00 00 00, mode 0), type 04; then model
            # 0x18 (A1), firmware 1.29 (minor 1D, major 01), hardware 07 and the 16-byte serial
            info = _exchange(sock, bytes.fromhex("A5 50"), 27)
            assert info[:11] == bytes.fromhex("A5 5A 14 00 00 00 04 18 1D 01 07")
            # GET_HEALTH: A5 52 -> length 3, type 06: status 0 (good), error code 0
            assert _exchange(sock, bytes.fromhex("A5 52"), 10) == bytes.fromhex("A5 5A 03 00 00 00 06 00 00 00")
        with make_bridge("can:slcan:" + ports["can-board"], JETRACER, params=BRIDGE) as bridge:
            bridge.wait_ready(10.0)
            # the twin's wheel speed, from BoardStatus, comes up to the command
            drive_until(bridge, 0.25, lambda odom: abs(odom.v - 0.25) < 0.02 and odom.x > 0.1)
            bridge.stop()
            wait_for(lambda: abs(bridge.odometry.v) < 0.005, "the wheels stopped")
    finally:
        if proc.poll() is None:
            end(proc, signal.SIGINT)


@pytest.mark.parametrize("args,message", [
    (["rplidar", "--link", "tcp://10.0.0.1:5"], "loopback"),
    (["board", "can-board"], "one motor board"),
    (["can-board", "--link", "pty"], "can-board"),
    (["rplidar", "--link", "pty", "--link", "pty"], "one per DEVICE"),
])
def test_bad_devices_or_links_exit_2_naming_them(tmp_path, caplog, args, message):
    world = tmp_path / "wall.json"
    world.write_text(json.dumps(WORLD))
    assert main(["emulate", *args, "--world", str(world)]) == 2
    assert message in caplog.text


SDK_BIN = os.environ.get("SMARTBSP_RPLIDAR_SDK_BIN", "")


@pytest.mark.skipif(not os.path.isfile(os.path.join(SDK_BIN, "ultra_simple")),
                    reason="SMARTBSP_RPLIDAR_SDK_BIN does not name a folder with Slamtec's ultra_simple")
def test_slamtec_sdk_streams_the_twins_scans_from_smartbsp_emulate(tmp_path):
    """Slamtec's ultra_simple, unmodified, against `smartbsp emulate rplidar`: the wall 2 m ahead
    of the car is behind the backwards-mounted sensor, at its 180 degrees."""
    proc, ports = start_emulate(tmp_path, "rplidar")
    try:
        log = tmp_path / "ultra_simple.txt"
        with open(log, "w") as out:
            sdk = subprocess.Popen([os.path.join(SDK_BIN, "ultra_simple"), "--channel", "--serial", ports["rplidar"],
                                    "115200"], stdout=out, stderr=subprocess.STDOUT)
            deadline = time.monotonic() + 20.0  # 11 revolutions printed, however slow the machine
            while log.read_text().count("theta") < 360 * 11 and time.monotonic() < deadline:
                time.sleep(0.2)
            sdk.send_signal(signal.SIGINT)
            assert sdk.wait(timeout=10) == 0
        samples = np.array([(float(t), float(d)) for t, d in
                            re.findall(r"theta: ([\d.]+) Dist: ([\d.]+)", log.read_text())])
        assert len(samples) >= 360 * 10
        behind = np.abs(samples[:, 0] - 180.0) < 1.5
        assert np.all(np.abs(samples[behind, 1] - (WALL_X - JETRACER.lidar_mount_x_m) * 1000.0) <= 5.0)
    finally:
        end(proc, signal.SIGTERM)
