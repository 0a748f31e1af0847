"""The HIL vehicle side: the car's own drive loop (`deploy.drive.drive`, what `smartbsp drive` runs on
the Jetson) on the real bridge and LiDAR driver, opened on the emulators' endpoints: in a thread
(`VehicleSide`) or, for the faults that kill it, in a process of its own (`VehicleProcess`).
`RecordingPlanner` keeps what the planner saw and planned, placed at the twin's true pose.
"""
import logging
import math
import signal
import subprocess
import sys
import threading
import time
from typing import TYPE_CHECKING, List, Optional, Sequence

import numpy as np

from smartbsp.frames import to_parent
from smartbsp.vehicle import JETRACER
from twin.closed_loop import planner_spec
from twin.hil_rig import TwinHardware
from twin.lidar import filter_to_fov
from twin.world import World

if TYPE_CHECKING:  # twin.hil imports this module; its config is only read here
    from twin.hil import HilConfig

log = logging.getLogger(__name__)


class RecordingPlanner:
    """The car's Planner, unchanged, with every plan() timed and its path and the points it binned
    kept for the result and the picture, placed in the world at the twin's true pose (the car's
    belief may differ: that is what the picture should show against the obstacles)."""

    def __init__(self, planner, hardware: TwinHardware, origin: Sequence[float], spec):
        self._planner = planner
        self._hw = hardware
        self._origin = origin
        self._fov = math.radians(spec.fov_deg)
        self._range = spec.range_m
        self.latencies_s: List[float] = []
        self.world_paths: List[np.ndarray] = []  # not `paths`: that is the planner's PathSet
        self.points: List[np.ndarray] = []
        self.last_source: Optional[str] = None

    def __getattr__(self, name):  # stats, config, ...: the planner's own
        if name.startswith("__") or name == "_planner":
            raise AttributeError(name)
        return getattr(self._planner, name)

    def plan(self, points_body, goal_body, remembered=None):
        x, y, yaw = self._hw.state.pose
        ox, oy = self._origin
        c, s = math.cos(yaw), math.sin(yaw)
        frame = (x + c * ox - s * oy, y + s * ox + c * oy, yaw)
        t0 = time.perf_counter()
        plan = self._planner.plan(points_body, goal_body, remembered)
        self.latencies_s.append(time.perf_counter() - t0)
        self.last_source = plan.source
        if plan.ok:
            self.world_paths.append(to_parent(plan.path, frame))
        view = filter_to_fov(points_body, self._fov, self._range)
        if len(view):
            self.points.append(to_parent(view, frame))
        return plan


class VehicleSide(threading.Thread):
    """`deploy.drive.drive` in a thread, on the real bridge and LiDAR driver. The supervisor ends it
    with `end()`, which sets the drive loop's `stop` event: the loop returns its DriveResult
    ("stopped") and commands a stop on the way out, as when its own time limit runs out on the car."""

    def __init__(self, bridge_spec: str, lidar_spec: str, planner, tracker, goal_rel, drive_config, nav_config,
                 on_ready, startup_timeout_s: float, runlog=None):
        super().__init__(name="hil vehicle (deploy.drive)", daemon=True)
        self.bridge_spec, self.lidar_spec = bridge_spec, lidar_spec
        self.planner, self.tracker, self.goal_rel = planner, tracker, goal_rel
        self.drive_config, self.nav_config = drive_config, nav_config
        self.on_ready, self.startup_timeout_s = on_ready, startup_timeout_s
        self.runlog = runlog
        self.ready = threading.Event()
        self.result = None
        self.error: Optional[BaseException] = None
        self.bridge = None
        self.scans = None
        self.startup_extra_s = 0.0
        self.ended = threading.Event()

    def end(self) -> None:
        self.ended.set()

    def run(self) -> None:
        from deploy.bridge import make_bridge
        from deploy.drive import drive
        from deploy.lidar import RPLidarParams, make_scan_source

        try:
            scan_source = make_scan_source(self.lidar_spec, RPLidarParams(mount_yaw_rad=JETRACER.lidar_mount_yaw_rad))
            with make_bridge(self.bridge_spec, JETRACER) as bridge, scan_source as scans:
                self.bridge, self.scans = bridge, scans
                bridge.wait_ready(self.startup_timeout_s)
                scans.read_scan(self.startup_timeout_s)
                self.ready.set()
                self.on_ready()
                if not self.ended.is_set():
                    # its ticks wait on `ended` too: the run's end cuts the last one short
                    self.result = drive(bridge, scans, self.planner, self.tracker, self.goal_rel, self.drive_config,
                                        self.nav_config, sleep=self.ended.wait, runlog=self.runlog, stop=self.ended)
        except BaseException as exc:  # noqa: BLE001 - reported in the result / by the supervisor
            self.error = exc
            if not self.ended.is_set():
                log.error("HIL vehicle side failed: %r", exc)


class VehicleProcess:
    """`smartbsp drive` in a process of its own, on the emulators' ports, for the faults that kill
    it (SIGKILL: no last stop, no closing of the ports; only the board's watchdog can stop the car).
    The same interface as VehicleSide, without the planner's record (replans, paths, points)."""

    def __init__(self, bridge_spec: str, lidar_spec: str, planner: str, models: Optional[str], config: "HilConfig",
                 goal_rel, world: World, time_limit_s: float, on_ready):
        spec = planner_spec(world)
        self.command = [sys.executable, "-m", "smartbsp.cli", "drive", "--bridge", bridge_spec, "--lidar", lidar_spec,
                        "--goal", repr(goal_rel[0]), repr(goal_rel[1]), "--planner", planner,
                        "--tracker", config.tracker, "--speed", repr(config.speed_mps),
                        "--fov-deg", repr(spec.fov_deg), "--range-m", repr(spec.range_m),
                        "--goal-tolerance", repr(world.goal_tolerance), "--time-limit", repr(time_limit_s),
                        "--no-log"]  # it is killed: a run log would be cut off mid-record anyway
        if models:
            self.command += ["--models", models]
        if config.deskew:
            self.command.append("--deskew")
        self.on_ready = on_ready
        self.ready = threading.Event()
        self.result = None
        self.error: Optional[BaseException] = None
        self.bridge = self.scans = None
        self.killed = False
        self.startup_extra_s = 30.0  # a fresh interpreter imports onnxruntime, pyserial, python-can...
        self.proc: Optional[subprocess.Popen] = None
        self._reader: Optional[threading.Thread] = None

    def start(self) -> None:
        self.proc = subprocess.Popen(self.command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, text=True)
        self._reader = threading.Thread(target=self._read_log, name="hil drive process log", daemon=True)
        self._reader.start()

    def _read_log(self) -> None:
        for line in self.proc.stderr:  # the drive's own log; it says when it starts driving
            log.debug("drive process: %s", line.rstrip())
            if not self.ready.is_set() and "driving to" in line:
                self.ready.set()
                self.on_ready()

    def is_alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def kill(self) -> None:
        if self.is_alive():
            self.killed = True  # first: the supervisor must not take the death for the drive ending on its own
            self.proc.send_signal(signal.SIGKILL)
            log.info("HIL: drive process %d killed with SIGKILL", self.proc.pid)

    def end(self) -> None:
        if self.is_alive():
            self.proc.send_signal(signal.SIGTERM)  # `smartbsp drive` stops the car and exits

    def join(self, timeout: float) -> None:
        if self.proc is None:
            return
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        if self._reader is not None:
            self._reader.join(1.0)


