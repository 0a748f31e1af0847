"""The drive loop end to end on the car's own wire protocols: the real serial bridge and RPLIDAR
driver against the emulated motor board (a kinematic car) and an emulated, backwards-mounted
RPLIDAR that sees one round obstacle computed analytically from the board's pose."""
import math
import threading
import time

import numpy as np
import pytest
from bridge_testing import wait_until

from deploy.bridge import BridgeParams, SerialBridge
from deploy.drive import DriveConfig, drive
from deploy.emulators import EmulatedJetRacerBoard, EmulatedRPLidar, LidarState, PtyLink
from deploy.emulators.jetracer_board import KinematicBoardModel
from deploy.lidar import RPLidar, RPLidarParams
from deploy.navigator import NavigatorConfig
from deploy.planner import Planner
from deploy.stack import build_tracker
from smartbsp.vehicle import JETRACER

OBSTACLE = (1.1, 0.05, 0.12)  # a post just left of the straight line to the goal: x, y, radius
GOAL = (1.8, 0.0)
OFFSET = (JETRACER.lidar_mount_x_m, JETRACER.lidar_mount_y_m)
ANGLES = np.linspace(-math.pi, math.pi, 360, endpoint=False)


def ray_circle(origin, angles, circle):
    """Distance along each ray to the circle (inf where it misses): the analytic LiDAR."""
    cx, cy, r = circle
    d = np.stack([np.cos(angles), np.sin(angles)], 1)
    oc = np.array([origin[0] - cx, origin[1] - cy])
    b = d @ oc
    disc = b * b - (oc @ oc - r * r)
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    return np.where((disc >= 0) & (t > 0), t, np.inf)


class World:
    """The board model's pose, shared with the emulated LiDAR; `frozen` stalls the LiDAR."""

    def __init__(self):
        self.model = KinematicBoardModel()
        self.frozen = False
        self.stamp = 0.0
        self.min_clearance = math.inf
        self.travelled = 0.0  # path length of the car, forward or back
        self.lock = threading.Lock()

    def board(self, command, now):
        with self.lock:
            before = (self.model.x, self.model.y)
            status = self.model(command, now)
            self.travelled += math.hypot(self.model.x - before[0], self.model.y - before[1])
            d = math.hypot(self.model.x - OBSTACLE[0], self.model.y - OBSTACLE[1]) - OBSTACLE[2]
            self.min_clearance = min(self.min_clearance, d)
            return status

    def lidar(self, now):
        with self.lock:
            x, y, yaw = self.model.x, self.model.y, self.model.yaw
            if not self.frozen:
                self.stamp = now
        origin = (x + math.cos(yaw) * OFFSET[0], y + math.sin(yaw) * OFFSET[0])
        return LidarState(ANGLES, ray_circle(origin, ANGLES + yaw, OBSTACLE), self.stamp)


@pytest.fixture
def rig(tmp_path):
    world = World()
    board = EmulatedJetRacerBoard(PtyLink(str(tmp_path / "ttyACM0")), world.board, watchdog_s=1.0)
    lidar = EmulatedRPLidar(PtyLink(str(tmp_path / "ttyUSB0")), world.lidar, mount_yaw_rad=math.pi,
                            watchdog_s=0.3)
    with board, lidar:
        bridge = SerialBridge(board.url, params=BridgeParams(status_timeout_s=0.3))
        scans = RPLidar(lidar.url, RPLidarParams(mount_yaw_rad=math.pi))
        with bridge, scans:
            yield world, board, bridge, scans


def test_drives_around_the_obstacle_to_the_goal_and_stops(rig):
    world, board, bridge, scans = rig
    planner = Planner(None)
    result = drive(bridge, scans, planner, build_tracker("pure_pursuit", JETRACER, 0.3), GOAL,
                   DriveConfig(time_limit_s=15.0, lidar_offset_m=OFFSET),
                   NavigatorConfig(goal_tolerance_m=0.15, planning_origin_m=OFFSET))
    assert result.outcome == "reached"
    assert math.hypot(world.model.x - GOAL[0], world.model.y - GOAL[1]) <= 0.2
    assert world.min_clearance > JETRACER.width_m / 2  # the straight line would have hit it
    assert planner.stats.by_source["exact"] > 0 and result.replans >= 10
    assert_stopped(board)


def assert_stopped(board):
    """The board's last velocity frame is a stop: zero speed and centred steering (vx, yaw rate 0)."""
    # the bridge's I/O thread sends within a 20 ms period
    wait_until(lambda: board.velocity_log and board.velocity_log[-1].vx == 0.0, 0.5, "a stop frame")
    last = board.velocity_log[-1]
    assert (last.vx, last.vy, last.yaw_rate) == (0.0, 0.0, 0.0)


def test_silent_lidar_stops_the_car(rig):
    world, board, bridge, scans = rig
    timer = threading.Timer(1.0, lambda: setattr(world, "frozen", True))
    timer.start()
    result = drive(bridge, scans, Planner(None), build_tracker("pid", JETRACER, 0.3), (5.0, 0.0),
                   DriveConfig(time_limit_s=3.0, lidar_offset_m=OFFSET),
                   NavigatorConfig(planning_origin_m=OFFSET))
    timer.join()
    assert result.outcome == "time_limit"
    # 1 s at up to 0.3 m/s (forward, or backing away from the post), then at most the emulator's
    # 0.3 s stall watchdog plus the navigator's 0.5 s scan timeout (and 0.1 m for start-up and
    # braking) before the stop
    assert 0.1 < world.travelled < 0.3 * (1.0 + 0.3 + 0.5) + 0.1
    tail = [c for c in board.velocity_log if c.stamp > board.velocity_log[-1].stamp - 1.0]
    assert tail and all(c.vx == 0.0 and c.yaw_rate == 0.0 for c in tail)


def test_an_exception_in_the_loop_stops_the_car_first(rig):
    world, board, bridge, scans = rig

    class Failing(Planner):
        def plan(self, points, goal, remembered=None):
            if self.stats.cycles >= 2:
                raise RuntimeError("planner crashed")
            return super().plan(points, goal, remembered)

    with pytest.raises(RuntimeError, match="planner crashed"):
        drive(bridge, scans, Failing(None), build_tracker("pid", JETRACER, 0.3), (5.0, 0.0),
              DriveConfig(time_limit_s=10.0, lidar_offset_m=OFFSET), NavigatorConfig(planning_origin_m=OFFSET))
    assert world.travelled > 0.0  # it was driving
    assert_stopped(board)


def test_a_stop_event_ends_the_loop_and_stops_the_car(rig):
    """HIL's supervisor ends a drive so: the loop returns its result ("stopped") and commands a stop."""
    world, board, bridge, scans = rig
    stop = threading.Event()
    timer = threading.Timer(1.0, stop.set)
    # set up before the timer starts (the first exact planner of a process takes over a second to
    # build), so that the stop ends a running loop
    planner, tracker = Planner(None), build_tracker("pure_pursuit", JETRACER, 0.3)
    bridge.wait_ready(5.0)
    started = time.monotonic()
    timer.start()
    result = drive(bridge, scans, planner, tracker, (5.0, 0.0),
                   DriveConfig(time_limit_s=10.0, lidar_offset_m=OFFSET), NavigatorConfig(planning_origin_m=OFFSET),
                   stop=stop)
    elapsed = time.monotonic() - started
    timer.join()
    # the drive's own clock starts a little after the timer: it ran a little less than `elapsed`
    assert result.outcome == "stopped" and 1.0 <= elapsed < 5.0 and 0.5 < result.time_s <= elapsed
    assert_stopped(board)


class SlowRunLog:
    """A run log that takes three control periods per tick (a slow SD card), so the loop overruns."""

    def __init__(self, seconds: float):
        self.seconds = seconds

    def watch(self, planner):
        return planner

    def tick(self, *args, **kwargs):
        time.sleep(self.seconds)


def test_a_loop_that_overruns_its_ticks_still_stops_within_the_scan_timeout_of_real_time(rig):
    """The navigator's clock is the loop's: each tick passes the time since the last one, not the
    nominal 20 ms, or a loop at 60 ms a tick would stretch the 0.5 s scan timeout to 1.5 s."""
    world, board, bridge, scans = rig
    frozen_at = []

    def freeze_once_driving():  # the first plan may take seconds in a cold process
        wait_until(lambda: world.travelled > 0.1, 30.0, "the car driving")
        world.frozen = True
        frozen_at.append(time.monotonic())

    watcher = threading.Thread(target=freeze_once_driving)
    watcher.start()
    drive(bridge, scans, Planner(None), build_tracker("pid", JETRACER, 0.3), (5.0, 0.0),
          DriveConfig(time_limit_s=4.0, lidar_offset_m=OFFSET), NavigatorConfig(planning_origin_m=OFFSET),
          runlog=SlowRunLog(0.06))
    watcher.join()
    moving = [c.stamp for c in board.velocity_log if c.vx != 0.0]
    assert moving and moving[0] < frozen_at[0]  # it drove before the LiDAR went silent
    # the emulator's 0.3 s stall watchdog, the navigator's 0.5 s scan timeout, two ticks of 60 ms
    # and the bridge's 20 ms period, with 0.3 s to spare; 1.8 s or more with the nominal period
    # (0.5 s of the navigator's time in 25 ticks of 60 ms)
    assert moving[-1] - frozen_at[0] < 0.3 + 0.5 + 0.12 + 0.02 + 0.3
