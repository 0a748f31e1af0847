"""Hardware in the loop: the car's own runtime drives the PyBullet twin through the car's wire protocols.

What runs where (all in this process, in threads, on the wall clock)::

    vehicle side (exactly what `smartbsp drive` runs on the Jetson)
      deploy.drive.drive  ── deploy.bridge (make_bridge spec) ──► serial 0xAA55 over a pty, or
        Navigator/Planner/tracker                                CAN frames over slcan on TCP
                          ◄─ deploy.lidar (make_scan_source) ◄── RPLIDAR protocol over a pty
    hardware side (the twin plays the car)
      deploy.emulators.EmulatedJetRacerBoard / EmulatedCanBoard: decode the commands, set the twin's
        speed and steering, report the twin's odometry (serial: pose and increments; CAN: wheel speed
        and steering angle, which the host integrates itself)
      deploy.emulators.EmulatedRPLidar (live): streams the twin's ray-cast ranges, each sample from
        the twin's latest scan when it goes out (as a spinning head measures them in turn), mounted
        backwards like the Waveshare kit's (the driver turns it round again with its mount yaw)
      twin physics thread: steps the twin in real time (one control tick of physics, then sleeps
        until the wall clock catches up), casts a scan every control tick, records the ground truth

Only the physics thread touches PyBullet; the emulators' callbacks read the state it publishes.
The outcome is judged on the twin's ground truth by twin.outcome, as in `twin.closed_loop` (collision
from PyBullet contacts after every physics step, min clearance from the twin's footprint, reached
within the world's goal tolerance of the true pose, stuck, timeout on the wall clock), never on the
car's belief.
The run clock starts when the vehicle side is up (bridge ready, first whole scan received).

`run_hil(world, out_dir, ...)` writes result.json (the keys of `smartbsp twin run`, plus the HIL
extras in docs/twin.md) and path.png and returns the JSON dict; `hil_run(...)` returns the
`HilResult` without writing anything. Whatever happens, the car ends stopped: the drive loop and the
bridge send zero speed and centred steering on the way out, the twin is commanded to a stop, and
every thread and emulator is closed.
"""
import logging
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from deploy.emulators.can_board import CanBoardCommand, CanBoardState
from deploy.emulators.jetracer_board import BoardCommand
from deploy.emulators.rplidar import LidarState
from deploy.stack import DEFAULT_TRACKER, PLANNERS, TRACKERS, build_planner, build_tracker, navigator_config
from smartbsp.errors import InputError
from smartbsp.frames import to_child, to_parent, wrap_angle
from smartbsp.lidar import beam_angles, filter_to_fov
from smartbsp.vehicle import JETRACER, steer_from_yaw_rate
from twin.closed_loop import open_run_log, planner_spec, result_models
from twin.faults import Fault, FaultCampaign, check_faults
from twin.outcome import Judge, RunResult, record, run_result
from twin.sim import Twin, TwinConfig
from twin.timing import Timing
from twin.world import World

log = logging.getLogger(__name__)

BRIDGES = ("serial", "can")
ODOMETRY_RANGE_M = 32.0  # the serial board sends x and y as int16 millimetres
CAN_SPEED_LIMIT_MPS = 3.0  # BoardStatus.wheel_speed's range (deploy/jetracer_can.dbc)
CAN_STATUS_PERIOD_S = 0.02  # BoardStatus's cycle time (deploy/jetracer_can.dbc)


class HilError(RuntimeError):
    """The HIL rig itself failed (an emulator or the physics thread died, the vehicle never came up)."""


@dataclass(frozen=True)
class HilConfig:
    """Everything about a HIL run besides the world and the planner."""

    bridge: str = "serial"  # "serial": the JetRacer board over a pty; "can": the CAN controller over slcan/TCP
    tracker: str = DEFAULT_TRACKER  # `smartbsp drive`'s
    speed_mps: float = 0.3
    max_time_s: Optional[float] = None  # wall-clock cap below the world's time_limit (ends as "timeout")
    stuck_time_s: float = 10.0
    stuck_progress_m: float = 0.05
    timing: Timing = field(default_factory=Timing)
    board_watchdog_s: float = 1.0  # the emulated board's own watchdog (the real board's host driver: 1 s)
    lidar_watchdog_s: float = 0.5  # the emulated LiDAR pauses when the twin's scan is this old
    startup_timeout_s: float = 10.0  # for the vehicle side to connect and get its first scan
    deskew: bool = False  # the drive loop's de-skewing of scans (deploy.drive.DriveConfig.deskew)
    faults: Tuple[Fault, ...] = ()  # the fault campaign (twin.faults, docs/faults.md)
    end_when_settled_s: Optional[float] = None  # end the run (as a timeout) this long after every fault settled

    def __post_init__(self):
        if self.bridge not in BRIDGES:
            raise InputError("--bridge: expected {}, got {!r}".format(" | ".join(BRIDGES), self.bridge))
        if self.tracker not in TRACKERS:
            raise InputError("--tracker: expected {}, got {!r}".format(" | ".join(TRACKERS), self.tracker))
        if not 0.0 < self.speed_mps <= JETRACER.max_speed_mps:
            raise InputError(f"--speed must be in (0, {JETRACER.max_speed_mps}] m/s, got {self.speed_mps}")
        if self.max_time_s is not None and not self.max_time_s > 0:
            raise InputError(f"--max-time must be > 0, got {self.max_time_s}")
        if not self.stuck_time_s > 0 or not self.stuck_progress_m > 0:
            raise InputError("--stuck-time and the stuck progress must be > 0")
        check_faults(self.faults, self.bridge)


@dataclass(frozen=True)
class HilResult:
    """A HIL run: the closed loop's RunResult (result.json's contract keys, the picture) plus HIL extras."""

    run: RunResult
    extras: Dict[str, Any]

    @property
    def reached(self) -> bool:
        return self.run.reached

    def to_json(self) -> Dict[str, Any]:
        data = self.run.to_json()
        data.update(self.extras)
        return data


# ---------------------------------------------------------------------------------------------
# The hardware side: the twin in real time


@dataclass(frozen=True)
class _State:
    """What the physics thread publishes for the emulators after every control tick."""

    time_s: float
    pose: Tuple[float, float, float]  # world frame, ground truth
    odom: Tuple[float, float, float]  # the same pose in the odometry frame (the start pose is the origin)
    speed: float  # forward speed of the body origin, m/s
    yaw_rate: float
    steer: float  # the applied (rate-limited) bicycle steering angle


class TwinHardware:
    """The twin as the car's hardware: physics stepped in real time in a thread of its own, the
    state callbacks of the emulated board and LiDAR, and the ground-truth record of the run."""

    def __init__(self, twin: Twin, world: World, config: HilConfig):
        self.twin = twin
        self.world = world
        self.config = config
        self.limit_s = world.time_limit if config.max_time_s is None else min(world.time_limit, config.max_time_s)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._begin = threading.Event()
        self._finish = threading.Event()
        self.finished = threading.Event()
        self.error: Optional[BaseException] = None
        self._thread: Optional[threading.Thread] = None
        p = twin.lidar.params
        self._angles = beam_angles(p) + p.mount_yaw_rad  # body-frame directions of the twin's beams
        self._command = (0.0, 0.0, time.monotonic())  # speed, steer, when the board last reported it
        self.board_command = (0.0, 0.0)  # the board's effective command, as it last reported it
        self._last_reported: Optional[Tuple[float, float, float]] = None
        self._odom_origin = tuple(world.start)  # the board's odometry frame (a board reset moves it)
        self._encoder: Optional[Tuple[Tuple[float, float, float], float]] = None  # CAN: pose, carry
        self.scans_frozen = False  # fault: the twin's scans stop advancing
        self.board_zero_since: Optional[float] = 0.0  # monotonic time the board's command became zero speed
        self._applied_zero_since: Optional[float] = 0.0  # twin time the physics began applying a zero speed
        self.campaign: Optional[FaultCampaign] = None
        self.lost_time_s = 0.0
        self._state = self._snapshot()
        self._scan = LidarState(self._angles, twin.lidar.scan(self._state.pose), twin.time_s)
        # the run (written by the physics thread only)
        self.t_start: Optional[float] = None
        self.wall_start: Optional[float] = None
        self.wall_end: Optional[float] = None
        self.trajectory: List[Tuple[float, float, float, float]] = []
        self.judge: Optional[Judge] = None
        self.outcome: Optional[str] = None
        self.end_speed_mps = 0.0
        self.max_lag_s = 0.0
        self.scans_cast = 0

    # -- the run, from the supervisor -------------------------------------------------------------
    def start(self) -> "TwinHardware":
        self._thread = threading.Thread(target=self._main, name="hil twin physics", daemon=True)
        self._thread.start()
        return self

    def begin_run(self) -> None:
        """The vehicle side is up: the run clock (trajectory, stuck rule, time limit) starts now."""
        self._begin.set()

    def finish(self) -> None:
        """End the run at the next tick (the vehicle side stopped on its own): judged on the truth."""
        self._finish.set()

    def command_stop(self) -> None:
        with self._lock:
            self._command = (0.0, 0.0, time.monotonic())

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        self.twin.stop()  # whatever the board said last, the twin's car ends commanded to a stop

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def state(self) -> _State:
        return self._state

    # -- emulator callbacks (their threads) -------------------------------------------------------
    def board_state(self, command: BoardCommand, now: float):
        """EmulatedJetRacerBoard's callback: (vx, yaw rate) -> the twin's (speed, steer); the status
        frame carries the twin's pose in the odometry frame and the increments since the last frame."""
        from deploy.bridge.jetracer_protocol import BoardStatus

        steer = steer_from_yaw_rate(command.vx, command.yaw_rate, self.twin.vehicle.params.wheelbase_m)
        self._set_command(command.vx, steer)
        s = self._state
        x, y, yaw = s.odom
        px, py, pyaw = self._last_reported if self._last_reported is not None else s.odom
        self._last_reported = s.odom
        c, sn = math.cos(pyaw), math.sin(pyaw)
        dx, dy = c * (x - px) + sn * (y - py), -sn * (x - px) + c * (y - py)
        track = self.twin.vehicle.params.track_m
        left = int(round((s.speed - s.yaw_rate * track / 2.0) * 1000.0))
        right = int(round((s.speed + s.yaw_rate * track / 2.0) * 1000.0))
        set_l = int(round((command.vx - command.yaw_rate * track / 2.0) * 1000.0))
        set_r = int(round((command.vx + command.yaw_rate * track / 2.0) * 1000.0))
        return BoardStatus(gyro=(0.0, 0.0, s.yaw_rate), accel=(0.0, 0.0, 9.8), angles_deg=(0.0, 0.0, math.degrees(yaw)),
                           x=x, y=y, yaw=yaw, d_x=dx, d_y=dy, d_yaw=wrap_angle(yaw - pyaw),
                           wheel_speed_left=left, wheel_speed_right=right,
                           wheel_setpoint_left=set_l, wheel_setpoint_right=set_r)

    def can_state(self, command: CanBoardCommand, now: float) -> CanBoardState:
        """EmulatedCanBoard's callback, once per status period: (speed, steer) straight to the twin;
        the twin's wheel speed and steering angle back (the host integrates its own odometry).

        The wheel speed is what the board's encoder counts in one status period: the distance the
        twin's car moved since the previous frame over the nominal 20 ms, which is the time step the
        host integrates it over (the frame counter, see CanOdometry). On a loaded machine neither
        the board's thread nor the host keeps to 20 ms and the twin falls behind real time; the
        integral stays the twin's own path whatever the timing (before this, dead reckoning timed
        by the host's clock ran 0.1-0.5 m ahead of the car and a CAN HIL run ended short)."""
        self._set_command(command.speed, command.steer)
        s = self._state
        speed = s.speed
        last = self._encoder
        if last is not None:
            x0, y0, yaw0 = last[0]
            mid = yaw0 + 0.5 * wrap_angle(s.pose[2] - yaw0)
            moved = (s.pose[0] - x0) * math.cos(mid) + (s.pose[1] - y0) * math.sin(mid) + last[1]
            speed = max(-CAN_SPEED_LIMIT_MPS, min(CAN_SPEED_LIMIT_MPS, moved / CAN_STATUS_PERIOD_S))
            carry = moved - speed * CAN_STATUS_PERIOD_S  # beyond the frame's range: reported in the next ones
        else:
            carry = 0.0
        self._encoder = (s.pose, carry)
        return CanBoardState(wheel_speed=speed, steer_angle=s.steer)

    def lidar_state(self, now: float) -> LidarState:
        """EmulatedRPLidar's callback: the twin's latest scan (ranges from the LiDAR, body-frame angles)."""
        return self._scan

    def block_goal(self) -> None:
        """A post appears on the goal, wider than the goal tolerance (the goal cannot be reached)."""
        from twin.world import Circle

        self.twin.add_obstacles([Circle(tuple(self.world.goal), self.world.goal_tolerance + 0.25)])
        self.world = self.twin.world

    def reset_odometry(self) -> None:
        """The serial board rebooted: its odometry restarts from zero at the car's pose now."""
        self._odom_origin = self._state.pose
        self._last_reported = None

    def _set_command(self, speed: float, steer: float) -> None:
        now = time.monotonic()
        with self._lock:
            self._command = (float(speed), float(steer), now)
        if speed != 0.0:
            self.board_zero_since = None
        elif self.board_zero_since is None:
            self.board_zero_since = now  # the board's own clock: when its effective command became a stop
        self.board_command = (float(speed), float(steer))

    # -- the physics thread -----------------------------------------------------------------------
    def _snapshot(self) -> _State:
        tw = self.twin
        pose = tw.pose()
        sx, sy, syaw = self._odom_origin
        odom_xy = to_child(np.array([pose[:2]]), (sx, sy, syaw))[0]
        v, _, w = tw.vehicle.velocity()
        return _State(tw.time_s, pose, (float(odom_xy[0]), float(odom_xy[1]), wrap_angle(pose[2] - syaw)), v, w,
                      float(tw.vehicle.steer))

    def _main(self) -> None:
        tw, cfg = self.twin, self.config
        clock = time.monotonic
        sim0, wall0 = tw.time_s, clock()
        try:
            while not self._stop.is_set():
                with self._lock:
                    speed, steer, stamp = self._command
                if clock() - stamp > cfg.board_watchdog_s + 0.5:  # the board's thread is gone: no stale command
                    speed = steer = 0.0
                tw.command(speed, steer)
                if speed != 0.0:
                    self._applied_zero_since = None
                elif self._applied_zero_since is None:
                    self._applied_zero_since = tw.time_s
                tw.step_control()
                self._state = state = self._snapshot()
                if self._begin.is_set() and self.t_start is None:
                    self._start_run(state)
                # a fresh scan every control tick, not only on the twin's 10 Hz LiDAR ticks: the live
                # emulator takes the latest for every batch of samples it sends (its own 10 Hz revolution
                # on the wall clock), so each sample is at most one control tick old when it goes out
                if not self.scans_frozen:
                    self._scan = LidarState(self._angles, tw.lidar.scan(state.pose), state.time_s)
                    self.scans_cast += 1
                if self.t_start is not None and self.outcome is None:
                    if self.campaign is not None:
                        self.campaign.tick(self._fault_clock(state))
                    self._judge(state)
                ahead = (tw.time_s - sim0) - (clock() - wall0)
                self.max_lag_s = max(self.max_lag_s, -ahead)
                if ahead > 0.0:
                    self._stop.wait(ahead)
                elif ahead < -0.1:  # fell behind real time (a loaded machine): carry on from now
                    log.warning("HIL: the twin fell %.2f s behind real time", -ahead)
                    self.lost_time_s += -ahead  # the wheels did not turn in that time (see can_state)
                    sim0, wall0 = tw.time_s, clock()
        except BaseException as exc:  # noqa: BLE001 - re-raised by the supervisor
            self.error = exc
            log.error("HIL twin physics failed: %r", exc)
        finally:
            self.finished.set()

    def _fault_clock(self, state: _State):
        """What the fault campaign reads at a tick: real time (the emulators' clock) since the run
        began, and the wheels' state. `board_stopped_s`: when the board's command became a stop
        (None while it drives); `braking_s`: how long the twin's physics have applied that stop
        and `stopped`: whether the wheels are at rest (twin time: on a loaded machine the twin
        lags real time, and the braking is the twin's physics, not the wall clock's)."""
        from twin.faults import Tick

        zero = self.board_zero_since
        braking = None if self._applied_zero_since is None else state.time_s - self._applied_zero_since
        return Tick(time.monotonic() - self.wall_start, None if zero is None else zero - self.wall_start,
                    braking, state.speed)

    def _start_run(self, state: _State) -> None:
        self.t_start = state.time_s
        self.wall_start = time.monotonic()
        self.twin.watch_contacts = True
        self.twin.collided_since_check()  # contacts before the start (none: the car stood still) do not count
        cfg = self.config
        self.judge = Judge(self.world, cfg.stuck_time_s, cfg.stuck_progress_m, self.twin.distance_to_goal())

    def _judge(self, state: _State) -> None:
        cfg = self.config
        t = state.time_s - self.t_start
        x, y, yaw = state.pose
        self.trajectory.append((t, x, y, yaw))
        outcome = self.judge(t, state.pose, self.twin.collided_since_check())
        if outcome is None and self._finish.is_set():
            outcome = "stuck"  # the vehicle side stopped short of the goal (or failed)
        if outcome is None:
            wall = time.monotonic() - self.wall_start
            if wall >= self.limit_s:
                outcome = "timeout"
            elif cfg.end_when_settled_s is not None and self.campaign is not None:
                settled = self.campaign.settled_s()
                if settled is not None and wall >= settled + cfg.end_when_settled_s:
                    outcome = "timeout"  # the faults' story is told: cut the run as --max-time would
        if outcome is not None:
            self.outcome = outcome
            self.wall_end = time.monotonic()
            self.end_speed_mps = state.speed
            self.finished.set()


# ---------------------------------------------------------------------------------------------
# The vehicle side: deploy.drive against the emulators' endpoints


class _RecordingPlanner:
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

    def __init__(self, bridge_spec: str, lidar_spec: str, planner: str, models: Optional[str], config: HilConfig,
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


class _FaultRig:
    """What the fault campaign acts on and watches: the emulators' fault hooks, the twin, the
    vehicle side. Called from the physics thread."""

    def __init__(self, hw: TwinHardware, emulators: "_Emulators", vehicle):
        self.hw, self.emulators, self.vehicle = hw, emulators, vehicle

    def board_watchdog_trips(self) -> int:
        return int(self.emulators.board.watchdog_trips)

    def host_resets_seen(self) -> int:
        """Board resets the car's bridge noticed (serial: its odometry jumped)."""
        bridge = self.vehicle.bridge
        return int(bridge.counters.get("board_resets", 0)) if bridge is not None else 0

    def host_holding(self) -> bool:
        """The car's bridge is holding it stopped (its last frame was not a drive command)."""
        bridge = self.vehicle.bridge
        sent = bridge.last_sent if bridge is not None else None
        return sent is not None and sent.reason != "command"

    def inject(self, fault: Fault, on: bool) -> None:
        em, hw, kind, value = self.emulators, self.hw, fault.kind, fault.value
        motor_link = em.board_link if em.board_link is not None else em.board_bus
        if kind == "lidar-silent":
            em.lidar_link.silent = on
        elif kind == "lidar-unplug":
            em.lidar_link.unplug() if on else em.lidar_link.replug()
        elif kind == "lidar-nan":
            em.lidar.no_returns = on
        elif kind == "lidar-stale":
            hw.scans_frozen = on
        elif kind == "board-silent":
            em.board.silent = on
        elif kind == "board-reset":
            if on:
                em.board.reset(value)
        elif kind == "serial-corrupt":
            em.board_link.corrupt_rate = value if on else 0.0
        elif kind in ("serial-drop", "can-drop"):
            motor_link.drop_rate = value if on else 0.0
        elif kind == "latency":
            motor_link.latency_s = value if on else 0.0
        elif kind == "can-bus-off":
            em.board_bus.bus_off = on
        elif kind == "kill-drive":
            if on:
                self.vehicle.kill()
        elif kind == "goal-unreachable":
            if on:
                hw.block_goal()
        else:  # pragma: no cover - twin.faults.KINDS and this list go together
            raise ValueError(f"no injector for fault {kind!r}")
        log.info("HIL fault %s %s", fault, "injected" if on else "cleared")


# ---------------------------------------------------------------------------------------------
# The emulators


def serial_board_emulator(hw: TwinHardware, link, watchdog_s: float):
    """The twin as the JetRacer's serial board on ``link`` (not started)."""
    from deploy.emulators import EmulatedJetRacerBoard

    return EmulatedJetRacerBoard(link, hw.board_state, watchdog_s=watchdog_s, on_reset=hw.reset_odometry)


def can_board_emulator(hw: TwinHardware, bus, watchdog_s: float):
    """The twin as the CAN motor controller on the python-can ``bus`` (not started)."""
    from deploy.emulators import EmulatedCanBoard

    return EmulatedCanBoard(bus, hw.can_state, watchdog_s=watchdog_s)


def lidar_emulator(hw: TwinHardware, link, watchdog_s: float):
    """The twin's LiDAR as an RPLIDAR A1 on ``link`` (not started): its beams, rate and mount,
    every sample from the latest scan (live)."""
    from deploy.emulators import EmulatedRPLidar

    lp = hw.twin.lidar.params
    return EmulatedRPLidar(link, hw.lidar_state, samples_per_rev=lp.beams, rev_hz=lp.rate_hz, watchdog_s=watchdog_s,
                           mount_yaw_rad=lp.mount_yaw_rad, live=True)


class _Emulators:
    """The emulated board (serial or CAN) and RPLIDAR, started, with the specs the car opens."""

    def __init__(self, hw: TwinHardware, config: HilConfig, seed: int = 0):
        import tempfile

        from deploy.emulators import FaultyLink, PtyLink

        self.devices: List[Any] = []  # closed in reverse order
        self.buses: List[Any] = []
        self.board = None
        self.board_link = self.board_bus = None  # the motor link's fault hooks (FaultyLink / FaultyBus)
        # stable port names (like udev's /dev/serial/by-id links), so an unplugged port comes back as itself
        self._dir = tempfile.TemporaryDirectory(prefix="smartbsp-hil-")
        try:
            if config.bridge == "serial":
                self.board_link = FaultyLink(PtyLink(os.path.join(self._dir.name, "ttyACM0")), seed=seed)
                self.board = self._add(serial_board_emulator(hw, self.board_link, config.board_watchdog_s))
                self.bridge_spec = "serial://" + self.board.url
            else:
                import can

                from deploy.emulators import SlcanTcpPeer
                from deploy.emulators.can_board import FaultyBus

                channel = f"smartbsp-hil-{id(self)}-{time.monotonic_ns()}"
                board_bus = can.Bus(interface="virtual", channel=channel)
                self.buses.append(board_bus)
                peer_bus = can.Bus(interface="virtual", channel=channel)
                self.buses.append(peer_bus)
                self.board_bus = FaultyBus(board_bus, seed=seed)
                self.board = self._add(can_board_emulator(hw, self.board_bus, config.board_watchdog_s))
                peer = self._add(SlcanTcpPeer(peer_bus))
                self.bridge_spec = "can:slcan:" + peer.url  # a USB-CAN adapter on the loopback
            self.lidar_link = FaultyLink(PtyLink(os.path.join(self._dir.name, "ttyUSB0")), seed=seed + 1)
            self.lidar = self._add(lidar_emulator(hw, self.lidar_link, config.lidar_watchdog_s))
            self.lidar_spec = "rplidar://" + self.lidar.url
        except BaseException:
            self.close()
            raise

    def _add(self, device):
        self.devices.append(device)
        return device.start()

    def counters(self) -> Dict[str, int]:
        board = self.board
        out = {"lidar_samples": int(self.lidar.samples_sent)}
        if hasattr(board, "velocity_log"):
            out["board_commands"] = int(len(board.velocity_log))
            out["board_watchdog_trips"] = int(board.watchdog_trips)
        else:
            out["board_commands"] = int(board.commands)
            out["board_watchdog_trips"] = int(board.watchdog_trips)
            out["can_sequence_errors"] = int(board.sequence_errors)
        return out

    def close(self) -> None:
        errors = close_devices(self.devices, self.buses)
        self.devices, self.buses = [], []
        self._dir.cleanup()
        if errors:
            raise HilError(f"HIL emulator failed: {errors[0]}") from errors[0]


def close_devices(devices, buses) -> list:
    """Close the emulated devices (the last opened first), then shut the CAN buses down; every one
    is closed whatever the others do, and their errors are returned for the caller to report."""
    errors = []
    for device in reversed(devices):
        try:
            device.close()
        except Exception as exc:  # noqa: BLE001 - close them all, then report
            errors.append(exc)
    for bus in buses:
        bus.shutdown()
    return errors


# ---------------------------------------------------------------------------------------------
# One run


def _goal_in_start_frame(world: World) -> Tuple[float, float]:
    g = to_child(np.array([world.goal]), world.start)[0]
    return float(g[0]), float(g[1])


def hil_run(world: World, models: Optional[str] = None, planner: str = "smartbsp",
            config: HilConfig = HilConfig(), seed: int = 0, world_file: Optional[str] = None,
            log_path: Optional[str] = None) -> HilResult:
    """Drive `world` with deploy.drive over the emulated JetRacer hardware played by the twin;
    `log_path`: the vehicle side logs the run there (deploy.runlog, the car's odometry frame)."""
    from deploy.drive import DriveConfig

    if (world.vehicle or "jetracer") != "jetracer":
        raise InputError(f"{world.name}: HIL emulates the JetRacer's boards; the world asks for {world.vehicle!r}")
    goal_rel = _goal_in_start_frame(world)
    if config.bridge == "serial" and math.hypot(*goal_rel) > ODOMETRY_RANGE_M - 2.0:
        raise InputError(f"{world.name}: goal {math.hypot(*goal_rel):.1f} m from the start; the serial board's "
                         f"odometry (int16 mm) reaches {ODOMETRY_RANGE_M:.0f} m")
    if planner not in PLANNERS:
        raise InputError("--planner: expected {}, got {!r}".format(" | ".join(PLANNERS), planner))
    inner = build_planner(planner, planner_spec(world), JETRACER, models)  # `smartbsp drive`'s own stack
    tracker = build_tracker(config.tracker, JETRACER, config.speed_mps)
    mount = (JETRACER.lidar_mount_x_m, JETRACER.lidar_mount_y_m)
    twin = Twin(world, TwinConfig(vehicle="jetracer", timing=config.timing), rng=np.random.default_rng(seed))
    try:
        hw = TwinHardware(twin, world, config)
    except BaseException:
        twin.close()
        raise
    rec = _RecordingPlanner(inner, hw, mount, planner_spec(world))
    runlog = None
    if log_path is not None:
        runlog = open_run_log(log_path, world, "hil", planner, "jetracer", config.tracker, seed, world_file, mount,
                              odometry_start=world.start)
    emulators = vehicle = None
    wall_launch = time.monotonic()
    extras: Dict[str, Any] = {"mode": "hil", "bridge": config.bridge, "deskew": config.deskew}
    failed = True
    try:
        hw.start()
        emulators = _Emulators(hw, config, seed)
        extras.update({"bridge_spec": emulators.bridge_spec, "lidar_spec": emulators.lidar_spec})
        log.info("HIL: vehicle side = smartbsp drive --bridge %s --lidar %s --goal %.2f %.2f --planner %s "
                 "--tracker %s", emulators.bridge_spec, emulators.lidar_spec, goal_rel[0], goal_rel[1], planner,
                 config.tracker)
        if any(f.kind == "kill-drive" for f in config.faults):  # SIGKILL needs a process of its own
            vehicle = VehicleProcess(emulators.bridge_spec, emulators.lidar_spec, planner, models, config, goal_rel,
                                     world, hw.limit_s + 30.0, hw.begin_run)
        else:
            vehicle = VehicleSide(
                emulators.bridge_spec, emulators.lidar_spec, rec, tracker, goal_rel,
                DriveConfig(time_limit_s=hw.limit_s + 30.0, ready_timeout_s=config.startup_timeout_s,
                            lidar_offset_m=mount, deskew=config.deskew),
                navigator_config(JETRACER, mount, world.goal_tolerance),
                hw.begin_run, config.startup_timeout_s, runlog)
        extras["drive_process"] = isinstance(vehicle, VehicleProcess)
        if config.faults:
            hw.campaign = FaultCampaign(config.faults, _FaultRig(hw, emulators, vehicle))
        vehicle.start()
        _supervise(hw, vehicle, config, wall_launch)
        extras["startup_s"] = round(hw.wall_start - wall_launch, 3)
        extras.update(emulators.counters())  # over the run, before the shutdown's own frames and timeouts
        failed = False
    finally:
        try:
            stopped = _shut_down(hw, vehicle, emulators)
        finally:
            if failed and runlog is not None:  # after the shutdown: the drive loop has stopped writing
                runlog.close()
    extras.update(stopped)
    result = _result(world, world_file, planner, models, config, seed, hw, vehicle, rec, extras)
    if runlog is not None:
        runlog.close(result.to_json())
    return result


def _supervise(hw: TwinHardware, vehicle: VehicleSide, config: HilConfig, wall_launch: float) -> None:
    """Wait for the twin's verdict; end the run early when the vehicle side stops on its own."""
    while not hw.finished.wait(0.02):
        allowed = config.startup_timeout_s + 5.0 + vehicle.startup_extra_s
        if hw.t_start is None and time.monotonic() - wall_launch > allowed:
            raise HilError(f"HIL: the vehicle side did not come up within {config.startup_timeout_s:.0f} s")
        if not vehicle.is_alive() and not getattr(vehicle, "killed", False):
            if not vehicle.ready.is_set():
                raise HilError(f"HIL: the vehicle side failed to start: {vehicle.error!r}") from vehicle.error
            hw.finish()  # drove to its own idea of the goal, or failed: the truth decides at the next tick
            if not hw.finished.wait(2.0):
                raise HilError("HIL: the twin did not end the run")
            break
    if hw.error is not None:
        raise HilError(f"HIL twin physics failed: {hw.error!r}") from hw.error


def _shut_down(hw: TwinHardware, vehicle: Optional[VehicleSide], emulators: Optional[_Emulators]) -> Dict[str, Any]:
    """Stop the car and close everything, in order: the drive loop (which commands a stop and closes
    the bridge: its last frames are stops), the twin coming to rest under that stop, the physics
    thread, the emulators, the twin. Returns the final state for the result."""
    out: Dict[str, Any] = {}
    try:
        if vehicle is not None and vehicle.is_alive():
            vehicle.end()
            vehicle.join(10.0)
            if vehicle.is_alive():
                log.error("HIL: the drive loop did not stop within 10 s")
        if hw.alive:
            deadline = time.monotonic() + 1.5
            while time.monotonic() < deadline and (hw.board_command != (0.0, 0.0) or abs(hw.state.speed) > 0.005):
                time.sleep(0.02)
            out["stopped_by_vehicle"] = hw.board_command == (0.0, 0.0)
        hw.command_stop()
    finally:
        try:
            hw.stop()
            out["final_speed_mps"] = round(float(hw.state.speed), 4)
            out["final_steer_rad"] = round(float(hw.twin.vehicle.steer), 4)
            out["final_command"] = {"speed": hw.board_command[0], "steer": hw.board_command[1]}
        finally:
            try:
                if emulators is not None:
                    emulators.close()
            finally:
                hw.twin.close()
    return out


def _result(world, world_file, planner, models, config, seed, hw: TwinHardware, vehicle: VehicleSide,
            rec: _RecordingPlanner, extras: Dict[str, Any]) -> HilResult:
    traj = np.array(hw.trajectory, dtype=np.float64).reshape(-1, 4)
    drive_result = vehicle.result
    x, y, yaw = traj[-1, 1:] if len(traj) else world.start
    final_dist = math.hypot(world.goal[0] - x, world.goal[1] - y)
    wall = (hw.wall_end or time.monotonic()) - hw.wall_start
    truth = record(hw.outcome, traj, hw.twin, rec.points, rec.world_paths, wall, final_dist)
    run = run_result(truth, hw.world, world_file, planner,
                     result_models(models, rec.actors if planner == "smartbsp" else None), "jetracer", config.tracker,
                     seed, rec.stats, len(rec.latencies_s), rec.latencies_s, rec.last_source,
                     drive_result.recoveries if drive_result is not None else 0)
    odo = vehicle.bridge.odometry if vehicle.bridge is not None else None
    if odo is not None and len(traj):
        believed = to_parent(np.array([[odo.x, odo.y]]), world.start)[0]
        extras["odometry_error_m"] = round(float(math.hypot(believed[0] - x, believed[1] - y)), 4)
    extras.update({
        "drive_outcome": ("killed" if getattr(vehicle, "killed", False) else "error" if vehicle.error is not None else
                          drive_result.outcome if drive_result is not None and drive_result.outcome != "stopped"
                          else "ended"),
        "vehicle_error": repr(vehicle.error) if vehicle.error is not None else None,
        "link_outage_ticks": drive_result.link_outage_ticks if drive_result is not None else None,
        "scan_age_ms_p50": (round(drive_result.scan_age_ms_p50, 1)
                            if drive_result is not None and math.isfinite(drive_result.scan_age_ms_p50) else None),
        "end_speed_mps": round(float(hw.end_speed_mps), 4),
        "max_lag_s": round(hw.max_lag_s, 3),
        "scans_cast": hw.scans_cast,
    })
    extras["lost_time_s"] = round(hw.lost_time_s, 3)
    extras["faults"] = hw.campaign.to_json(hw.outcome) if hw.campaign is not None else []
    return HilResult(run, extras)


def write_hil(result: HilResult, out_dir: str) -> Dict[str, Any]:
    """result.json and path.png in `out_dir` (atomically, result.json first); returns the JSON dict."""
    from twin.cmd_twin import write_run

    return write_run(result.run, out_dir, extra=result.extras)


def run_hil(world: World, out_dir: str, models: Optional[str] = None, planner: str = "smartbsp",
            bridge: str = "serial", config: Optional[HilConfig] = None, seed: int = 0,
            world_file: Optional[str] = None) -> Dict[str, Any]:
    """One HIL run of `world`, written to `out_dir` (result.json, path.png); returns result.json's dict.
    `bridge` picks the motor link ("serial" or "can") unless `config` is given."""
    config = config if config is not None else HilConfig(bridge=bridge)
    return write_hil(hil_run(world, models, planner, config, seed, world_file), out_dir)
