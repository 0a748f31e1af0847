"""Hardware in the loop: the car's own runtime drives the PyBullet twin through the car's wire protocols.

What runs where (all in this process, in threads, on the wall clock)::

    vehicle side (exactly what `smartbsp drive` runs on the Jetson; twin.hil_vehicle)
      deploy.drive.drive  ── deploy.bridge (make_bridge spec) ──► serial 0xAA55 over a pty, or
        Navigator/Planner/tracker                                CAN frames over slcan on TCP
                          ◄─ deploy.lidar (make_scan_source) ◄── RPLIDAR protocol over a pty
    hardware side (the twin plays the car; twin.hil_rig)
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
import time
from dataclasses import dataclass, field
from typing import Any, Dict, Optional, Tuple

import numpy as np

from deploy.stack import DEFAULT_TRACKER, PLANNERS, TRACKERS, build_planner, build_tracker, navigator_config
from smartbsp.errors import InputError
from smartbsp.frames import to_child, to_parent
from smartbsp.vehicle import JETRACER
from twin.closed_loop import open_run_log, planner_spec, result_models
from twin.faults import Fault, FaultCampaign, check_faults
from twin.hil_rig import Emulators, FaultRig, HilError, TwinHardware
from twin.hil_vehicle import RecordingPlanner, VehicleProcess, VehicleSide
from twin.outcome import RunResult, record, run_result
from twin.sim import Twin, TwinConfig
from twin.timing import Timing
from twin.world import World

log = logging.getLogger(__name__)

BRIDGES = ("serial", "can")
ODOMETRY_RANGE_M = 32.0  # the serial board sends x and y as int16 millimetres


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
    rec = RecordingPlanner(inner, hw, mount, planner_spec(world))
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
        emulators = Emulators(hw, config, seed)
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
                navigator_config(JETRACER, mount, world.goal_tolerance, real_time=True),
                hw.begin_run, config.startup_timeout_s, runlog)
        extras["drive_process"] = isinstance(vehicle, VehicleProcess)
        if config.faults:
            hw.campaign = FaultCampaign(config.faults, FaultRig(hw, emulators, vehicle))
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


def _shut_down(hw: TwinHardware, vehicle: Optional[VehicleSide], emulators: Optional[Emulators]) -> Dict[str, Any]:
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
            # at rest: stopped, and the steering centred (it slews at its rate limit, which can take
            # longer than the braking when the car stopped mid-turn)
            while time.monotonic() < deadline and (hw.board_command != (0.0, 0.0) or abs(hw.state.speed) > 0.005
                                                   or getattr(hw.twin.vehicle, "steer", 0.0) != 0.0):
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
            rec: RecordingPlanner, extras: Dict[str, Any]) -> HilResult:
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

