"""The closed loop: the deploy runtime (Algorithm 1 via `deploy.navigator.Navigator`) driving the twin.

One run, on the twin's one time base (twin.timing.Timing, default physics 250 Hz, control 50 Hz,
LiDAR 10 Hz)::

    scan at t = 0
    every control tick:   pose -> Navigator.update(pose, dt, planner view of the new scan or None)
                          -> (speed, steer) -> Twin.command; physics up to the next tick
    every LiDAR tick:     Twin.scan() filtered to the planner's fov and range (Twin.planner_view)

The Navigator replans (Algorithm 1, `deploy.planner.Planner`) whenever 10% of the current path has
been driven, and stops the car when the planner reports no free path ("blocked"), a point lies in
the stop zone ("safety_stop"), or the goal is reached. The twin adds nothing to the planning: it
only decides the outcome (twin.outcome, as HIL does):

- "collision": any PyBullet contact point between the car and an obstacle (checked every physics
  step), ends the run at once;
- "reached": within the world's goal tolerance;
- "timeout": the world's time_limit (or `ClosedLoopConfig.max_sim_time_s`, if smaller) ran out;
- "stuck": for `stuck_time_s` the car has neither got `stuck_progress_m` closer to the goal than
  ever before nor entered ground it had not covered (twin.outcome.Judge); also how a run ends
  that the planner keeps stopped, or backing up and blocked again in one place.

`run_closed_loop` returns a frozen RunResult (twin.outcome): the result.json keys of docs/twin.md
(`to_json()`), plus the driven trajectory, the LiDAR points the planner saw (world frame) and every
planned path (world frame) for the picture (twin/plot.py). docs/twin.md describes every field.
"""
import logging
import math
import os
import time
from dataclasses import dataclass, field
from typing import Optional, Tuple

import numpy as np

from deploy.navigator import STOP_REASONS, Navigator
from deploy.planner import PlannerConfig
from deploy.stack import PLANNERS, build_planner, build_tracker, models_label, navigator_config, tracker_name
from smartbsp.errors import InputError
from smartbsp.frames import to_child, to_parent
from smartbsp.grid import GridSpec
from smartbsp.lidar import LidarParams
from smartbsp.vehicle import VEHICLES
from twin.outcome import Judge, Record, RunResult, record, run_result
from twin.sim import Twin, TwinConfig
from twin.timing import Timing
from twin.world import World

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ClosedLoopConfig:
    """Everything about a closed-loop run besides the world, the planner and the vehicle."""

    timing: Timing = field(default_factory=Timing)
    lidar: Optional[LidarParams] = None  # None: an RPLIDAR A1 (360 beams, 10 Hz) at the vehicle's mount
    replan_fraction: float = 0.1  # Algorithm 1: replan once this fraction of the path has been driven
    stuck_time_s: float = 10.0
    stuck_progress_m: float = 0.05
    max_sim_time_s: Optional[float] = None  # cap below the world's time_limit (ends as "timeout")
    inflation_m: float = PlannerConfig.inflation  # the planner's path collision inflation
    speed_mps: Optional[float] = None  # tracker speed; None: the tracker's default (0.3 m/s)
    lookahead_m: Optional[float] = None  # tracker look-ahead; None: the tracker's default
    realtime_gui: bool = True  # with gui, pace the loop at real time so it can be watched

    def __post_init__(self):
        if self.stuck_time_s <= 0 or self.stuck_progress_m <= 0:
            raise ValueError("stuck_time_s and stuck_progress_m must be > 0")


# ---------------------------------------------------------------------------------------------
# Pieces


def planner_spec(world: World) -> GridSpec:
    """The planner's grid from the world's sensor override, else the paper's 100 deg / 3 m, 5 x 5."""
    s = world.sensor
    fov = s.fov_deg if s is not None and s.fov_deg is not None else 100.0
    rng = s.range_m if s is not None and s.range_m is not None else 3.0
    sectors = s.sectors if s is not None and s.sectors is not None else GridSpec().sectors
    rings = s.rings if s is not None and s.rings is not None else GridSpec().rings
    return GridSpec(fov_deg=fov, range_m=rng, sectors=sectors, rings=rings)


# ---------------------------------------------------------------------------------------------
# The loop


def run_closed_loop(world: World, planner_kind: str = "smartbsp", models: Optional[str] = None,
                    vehicle: Optional[str] = None, tracker: Optional[str] = None, seed: int = 0, gui: bool = False,
                    config: ClosedLoopConfig = ClosedLoopConfig(), world_file: Optional[str] = None,
                    actors=None, log_path: Optional[str] = None) -> RunResult:
    """Drive `world` with the deploy runtime and return the RunResult.

    planner_kind "smartbsp" runs the ONNX actors of `models` (default: the shipped models trained for
    the world's sensor, `deploy.actors.shipped_models_for`; or pass loaded `actors`), "exact" the
    625-path exact planner. `vehicle` None: the world's, else the JetRacer. `tracker` None: the
    vehicle's default (`deploy.stack.build_tracker`: pure pursuit for the car, as on the car).
    `seed` seeds the LiDAR's noise generator (np.random.default_rng(seed)). `log_path`: write the
    run's MCAP log there (deploy.runlog, stamped with the twin's simulated time).
    """
    if planner_kind not in PLANNERS:
        raise InputError("--planner: expected {}, got {!r}".format(" | ".join(PLANNERS), planner_kind))
    vehicle = vehicle if vehicle is not None else (world.vehicle or "jetracer")
    if vehicle not in VEHICLES:
        raise InputError("--vehicle: expected {}, got {!r}".format(" | ".join(VEHICLES), vehicle))
    params = VEHICLES[vehicle]
    spec = planner_spec(world)
    try:
        planner = build_planner(planner_kind, spec, params, models, actors,
                                inflation_m=config.inflation_m)
        trk = build_tracker(tracker, params, config.speed_mps, config.lookahead_m)
    except InputError:
        raise
    except ValueError as exc:  # the builder names the setting ("tracker: ..."): the option is --tracker
        raise InputError(f"--{exc}") from None
    rng = np.random.default_rng(seed)
    twin_cfg = TwinConfig(vehicle=vehicle, lidar=config.lidar, timing=config.timing, gui=gui)
    with Twin(world, twin_cfg, rng=rng) as twin:
        lidar = twin.lidar.params
        runlog = None
        if log_path is not None:
            runlog = open_run_log(log_path, world, "twin run", planner_kind, vehicle, tracker_name(trk), seed,
                                  world_file, (lidar.mount_x_m, lidar.mount_y_m), lambda: int(round(twin.time_s * 1e9)))
            planner = runlog.watch(planner)
        nav = Navigator(planner, trk, world.goal, navigator_config(
            params, (lidar.mount_x_m, lidar.mount_y_m), world.goal_tolerance, config.replan_fraction, lidar))
        if gui:
            _gui_camera(twin, world)
        try:
            rec = _loop(twin, nav, world, config, gui, runlog)
        except BaseException:
            if runlog is not None:
                runlog.close()
            raise
        sensor = {"lidar": lidar.name, "beams": lidar.beams, "fov_deg": lidar.fov_deg, "max_range_m": lidar.max_range_m,
                  "range_noise_std_m": lidar.range_noise_std_m, "planner_fov_deg": spec.fov_deg,
                  "planner_range_m": spec.range_m}
    run = run_result(rec, world, world_file, planner_kind, result_models(models, planner.actors), vehicle,
                     tracker_name(trk), seed, planner.stats, nav.replans, nav.plan_latencies_s,
                     nav.plan.source if nav.plan is not None else None, nav.recoveries, sensor)
    if runlog is not None:
        runlog.close(run.to_json())
    return run


def obstacle_outlines(world: World, start: Optional[Tuple[float, float, float]] = None) -> list:
    """Each obstacle's outline [K, 2] (a circle as a 24-gon), in the world frame, or in the frame of
    the pose `start` (the odometry frame of a car that started there)."""
    from twin.world import Circle

    ring = np.linspace(0.0, 2.0 * math.pi, 24, endpoint=False)
    outlines = []
    for ob in world.obstacles:
        if isinstance(ob, Circle):
            outline = np.asarray(ob.center) + ob.radius * np.stack([np.cos(ring), np.sin(ring)], axis=1)
        else:
            outline = ob.outline()
        outlines.append(outline if start is None else to_child(outline, start))
    return outlines


def open_run_log(path: str, world: World, command: str, planner_kind: str, vehicle: str, tracker: str, seed: int,
                 world_file: Optional[str], lidar_offset_m, clock_ns=None, odometry_start=None):
    """The run's MCAP log (deploy.runlog.RunLog), with the world's obstacles drawn in its odometry frame."""
    from deploy.runlog import RunLog

    runlog = RunLog(path, run={"command": command, "world": world.name, "world_file": world_file,
                               "planner": planner_kind, "vehicle": vehicle, "tracker": tracker, "seed": seed,
                               "start": list(world.start), "goal": list(world.goal)},
                    vehicle=VEHICLES[vehicle], lidar_offset_m=lidar_offset_m, clock_ns=clock_ns)
    runlog.obstacles(obstacle_outlines(world, odometry_start))
    return runlog


def result_models(models, actors) -> Optional[str]:
    """result.json's `models`: the folder as given, else the folder of the actors that ran."""
    if models is not None:
        return os.fspath(models)
    folder = getattr(actors, "folder", None)
    return models_label(folder) if folder is not None else None


def _gui_camera(twin: Twin, world: World) -> None:
    xmin, ymin, xmax, ymax = world.bounds(0.5)
    span = max(xmax - xmin, ymax - ymin)
    twin.client.resetDebugVisualizerCamera(cameraDistance=0.8 * span, cameraYaw=0.0, cameraPitch=-70.0,
                                           cameraTargetPosition=[(xmin + xmax) / 2, (ymin + ymax) / 2, 0.0])


def _loop(twin: Twin, nav: Navigator, world: World, config: ClosedLoopConfig, gui: bool, runlog=None) -> Record:
    dt = twin.timing.control_dt
    limit = world.time_limit if config.max_sim_time_s is None else min(world.time_limit, config.max_sim_time_s)
    n_ticks = int(math.floor(limit / dt + 1e-9))
    traj = np.empty((n_ticks + 1, 4))
    points_seen = []
    paths = []
    judge = Judge(world, config.stuck_time_s, config.stuck_progress_m, twin.distance_to_goal())
    twin.watch_contacts = True
    scan = twin.scan()
    view = twin.planner_view(scan)
    parts = {"physics": 0.0, "lidar": 0.0, "navigator": 0.0}
    stops = {reason: 0 for reason in STOP_REASONS}
    clock = time.perf_counter
    wall0 = clock()
    tick = 0
    while True:
        pose = twin.pose()
        traj[tick] = (twin.time_s, pose[0], pose[1], pose[2])
        outcome = judge(twin.time_s, pose, twin.collided_since_check())
        if outcome is None and tick >= n_ticks:
            outcome = "timeout"
        if outcome is not None:
            break
        t0 = clock()
        # the whole scan: the planner bins its own field of view, the recovery looks behind the car
        cmd = nav.update(pose, dt, scan.points_body if view is not None else None,
                         scan.pose if view is not None else None)
        parts["navigator"] += clock() - t0
        if runlog is not None:
            runlog.tick(pose, cmd, nav, scan.points_body if view is not None else None,
                        scan.pose if view is not None else None)
        if cmd.stop_reason is not None:
            stops[cmd.stop_reason] += 1
        if view is not None and len(view):
            points_seen.append(to_parent(view, scan.pose))
        if cmd.replanned and cmd.plan is not None and cmd.plan.ok:
            paths.append(nav.path_world.copy())
        twin.command(cmd.speed, cmd.steer)
        t0 = clock()
        due = twin.step_control()
        t1 = clock()
        parts["physics"] += t1 - t0
        if due:
            scan = twin.scan()
            view = twin.planner_view(scan)
            parts["lidar"] += clock() - t1
        else:
            view = None
        tick += 1
        if gui and config.realtime_gui:
            lag = twin.time_s - (time.perf_counter() - wall0)
            if lag > 0:
                time.sleep(lag)
    wall = clock() - wall0
    parts["planning"] = float(sum(nav.plan_latencies_s))  # inside "navigator"
    parts["other"] = wall - parts["physics"] - parts["lidar"] - parts["navigator"]
    return record(outcome, traj[:tick + 1].copy(), twin, points_seen, paths, wall, twin.distance_to_goal(),
                  part_times_s=parts, stop_ticks=stops)
