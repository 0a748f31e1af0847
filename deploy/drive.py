"""The drive loop on the car: LiDAR scans and odometry in, motor commands out, through the Navigator.

Every control tick (50 Hz) it takes the bridge's odometry and the newest whole scan, lets the
Navigator (Algorithm 1, replanning every 10% of the path) decide, and sends the command. The
navigator is given the time since the last tick, so its clock (the scan timeout, the memory's
ages) keeps real time when a tick overruns; the loop then goes on from the late tick. A scan
reaches the loop after it was completed, at a later tick, so the loop keeps the last 2 s of
odometry samples and hands the navigator each new scan with the pose at the scan's own timestamp,
interpolated between the two samples around it (`pose_at`), not the pose of the tick it arrived in.
A revolution takes 100 ms, so a turning car sees the world smeared (1 rad/s moves a point 1 m
away by 10 cm over a revolution): with `deskew` (off by default), each sample is moved from the pose at its own
time to the pose at the scan's timestamp (`deskew`), when the driver gives the samples' times. It
fails safe: while the motor link is down or silent it keeps the car stopped (the bridge retries
the link), a silent LiDAR stops the car after the navigator's scan timeout, and any exception
or exit sends zero speed and centred steering before it propagates.
"""
import collections
import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Callable, Optional, Sequence, Tuple

import numpy as np

from smartbsp.frames import to_parent, wrap_angle

from .bridge import BridgeDisconnectedError, BridgeTimeoutError
from .lidar import LidarError
from .navigator import NavCommand, Navigator, NavigatorConfig

log = logging.getLogger(__name__)

LINK_DOWN = NavCommand(0.0, 0.0, "link_down")  # what a tick with the motor link down commands (for the log)


@dataclass(frozen=True)
class DriveConfig:
    control_hz: float = 50.0
    time_limit_s: float = 300.0
    ready_timeout_s: float = 5.0  # for the motor board's first status frame
    lidar_offset_m: Sequence[float] = (0.06, 0.0)  # the LiDAR's (x, y) in the body frame (rear axle)
    odometry_history_s: float = 2.0  # odometry kept to place a scan at its own timestamp (at least this long)
    # move each sample to the scan's pose by the odometry (docs/vehicle.md, "De-skewed scans"): off by
    # default, as it did not measurably help in HIL (docs/benchmarks.md)
    deskew: bool = False

    def __post_init__(self):
        if not self.control_hz > 0 or not self.time_limit_s > 0 or not self.odometry_history_s > 0:
            raise ValueError("control_hz, time_limit_s and odometry_history_s must be > 0")


@dataclass(frozen=True)
class DriveResult:
    outcome: str  # "reached", "time_limit" or "stopped" (by the caller's `stop` event)
    time_s: float
    distance_m: float
    replans: int
    fallbacks: int
    safety_stops: int
    blocked: int
    link_outage_ticks: int
    final_pose: Sequence[float]
    recoveries: int = 0  # times the navigator backed up after a stop with no free path
    # median over the scans used of how much older a scan was than the newest odometry sample (ms):
    # how far back its pose was taken (negative: newer than the odometry); NaN when no scan was used
    scan_age_ms_p50: float = math.nan


OdometrySample = Tuple[float, float, float, float]  # timestamp, x, y, yaw


def pose_at(history: Sequence[OdometrySample], t: float) -> Tuple[float, float, float]:
    """The pose (x, y, yaw) at time `t` from odometry samples in time order, interpolated linearly
    between the two samples around `t` (yaw along the shorter arc, wrapped to [-pi, pi)). Outside
    the samples it is the newest (no extrapolation) or the oldest."""
    if not history:
        raise ValueError("pose_at needs at least one odometry sample")
    later = history[-1]
    if t >= later[0]:
        return later[1], later[2], later[3]
    for sample in reversed(history):  # a scan's time lies near the newest end
        if sample[0] <= t:  # sample[0] <= t < later[0]
            f = (t - sample[0]) / (later[0] - sample[0])
            return (sample[1] + f * (later[1] - sample[1]), sample[2] + f * (later[2] - sample[2]),
                    wrap_angle(sample[3] + f * wrap_angle(later[3] - sample[3])))
        later = sample
    return later[1], later[2], later[3]


def poses_at(history: Sequence[OdometrySample], times) -> np.ndarray:
    """`pose_at` for many times at once: [N, 3] x, y, yaw, the same interpolation and clamping."""
    if not history:
        raise ValueError("poses_at needs at least one odometry sample")
    h = np.asarray(history, dtype=np.float64).reshape(-1, 4)
    t = np.asarray(times, dtype=np.float64)
    yaw = np.unwrap(h[:, 3])  # consecutive samples along the shorter arc, as pose_at
    out = np.stack([np.interp(t, h[:, 0], h[:, 1]), np.interp(t, h[:, 0], h[:, 2]), np.interp(t, h[:, 0], yaw)], 1)
    out[:, 2] = (out[:, 2] + math.pi) % (2.0 * math.pi) - math.pi  # [-pi, pi), as wrap_angle
    return out


def deskew(points_body: np.ndarray, times, history: Sequence[OdometrySample], t_ref: float) -> np.ndarray:
    """Points each measured in the body frame of its own time -> the body frame at `t_ref`: every
    point goes to the odometry frame with the pose at its time and comes back with the pose at
    `t_ref` (both from the odometry history, `poses_at`)."""
    pts = np.asarray(points_body, dtype=np.float64).reshape(-1, 2)
    if not len(pts):
        return pts
    own = poses_at(history, times)
    ref = poses_at(history, [t_ref])[0]
    c, s = np.cos(own[:, 2]), np.sin(own[:, 2])
    dx = own[:, 0] + c * pts[:, 0] - s * pts[:, 1] - ref[0]
    dy = own[:, 1] + s * pts[:, 0] + c * pts[:, 1] - ref[1]
    cr, sr = math.cos(ref[2]), math.sin(ref[2])
    return np.stack([cr * dx + sr * dy, -sr * dx + cr * dy], axis=1)


def goal_in_odometry_frame(start_pose: Sequence[float], goal_rel: Sequence[float]) -> np.ndarray:
    """A goal given relative to the car's pose at start -> the odometry frame."""
    return to_parent(np.asarray(goal_rel[:2], dtype=np.float64)[None], start_pose)[0]


def drive(bridge, scans, planner, tracker, goal_rel: Sequence[float], config: DriveConfig = DriveConfig(),
          nav_config: Optional[NavigatorConfig] = None, clock: Callable[[], float] = time.monotonic,
          sleep: Callable[[float], None] = time.sleep, runlog=None,
          stop: Optional[threading.Event] = None) -> DriveResult:
    """Drive to `goal_rel` (x, y metres, relative to the car at start) until reached or time runs out.

    `bridge` is an open MotorBridge, `scans` an open ScanSource (LaserScans in the body frame's
    orientation, centred on the LiDAR). `runlog`: a deploy.runlog.RunLog that every tick goes
    into (the caller closes it). `stop`: an event that ends the loop, as its time limit would (HIL's
    supervisor ends a run so). Raises whatever failed, after commanding a stop.
    """
    dt = 1.0 / config.control_hz
    nav_config = nav_config or NavigatorConfig(planning_origin_m=tuple(config.lidar_offset_m))
    offset = np.asarray(config.lidar_offset_m, dtype=np.float64)
    try:
        bridge.wait_ready(config.ready_timeout_s)
        odo = bridge.odometry
        start = (odo.x, odo.y, odo.yaw)
        goal = goal_in_odometry_frame(start, goal_rel)
        if runlog is not None:
            planner = runlog.watch(planner)
        nav = Navigator(planner, tracker, goal, nav_config)
        log.info("driving to %.2f, %.2f m (odometry frame %.2f, %.2f)", goal_rel[0], goal_rel[1], *goal)
        t0 = clock()
        next_tick = last_tick = t0
        last_scan_time = None
        history = collections.deque(maxlen=max(2, int(math.ceil(config.odometry_history_s * config.control_hz))))
        scan_ages_s = []
        last_xy, distance, outages, blocked = np.array(start[:2]), 0.0, 0, 0
        outcome = "time_limit"
        pose = start
        while clock() - t0 < config.time_limit_s:
            if stop is not None and stop.is_set():
                outcome = "stopped"
                break
            now = clock()
            next_tick = max(next_tick + dt, now)  # after an overrun, one tick now, not a burst to catch up
            try:
                bridge.check()
            except (BridgeDisconnectedError, BridgeTimeoutError) as exc:
                if outages % int(config.control_hz) == 0:
                    log.warning("%s; the car is held stopped while the bridge retries", exc)
                outages += 1
                last_tick = now  # the navigator, not updated while the link is down, does not count that time
                bridge.stop()
                if runlog is not None:  # the stop, logged (and the log flushed) while the link is down
                    runlog.tick(pose, LINK_DOWN, nav,
                                status={"link_outage_ticks": outages, "bridge": dict(bridge.counters)})
                sleep(max(0.0, next_tick - clock()))
                continue
            if scans.error is not None:
                raise LidarError(f"{scans.name}: reader failed: {scans.error!r}") from scans.error
            odo = bridge.odometry
            pose = (odo.x, odo.y, odo.yaw)
            if not history or odo.timestamp != history[-1][0]:  # a new status frame
                history.append((odo.timestamp, odo.x, odo.y, odo.yaw))
            distance += float(np.hypot(*(np.array(pose[:2]) - last_xy)))
            last_xy = np.array(pose[:2])
            scan = scans.latest_scan
            points = scan_pose = None
            if scan is not None and scan.timestamp != last_scan_time:
                last_scan_time = scan.timestamp
                points = scan.points() + offset
                times = scan.point_times()
                if config.deskew and times is not None and len(history) >= 2:
                    points = deskew(points, times, history, scan.timestamp)
                scan_pose = pose_at(history, scan.timestamp)
                scan_ages_s.append(history[-1][0] - scan.timestamp)
                if not history[0][0] <= scan.timestamp <= history[-1][0]:
                    log.debug("scan at %.3f s outside the odometry kept (%.3f to %.3f s): placed at the %s sample",
                              scan.timestamp, history[0][0], history[-1][0],
                              "oldest" if scan.timestamp < history[0][0] else "newest")
            # the time since the last tick, not the nominal period: a tick that overruns (a long
            # search, a loaded CPU, a slow disk) must not slow the navigator's clock, its scan timeout
            cmd = nav.update(pose, now - last_tick, points, scan_pose)
            last_tick = now
            if runlog is not None:
                runlog.tick(pose, cmd, nav, points, scan_pose, status={
                    "link_outage_ticks": outages, "bridge": dict(bridge.counters),
                    "lidar": dict(scan.counters) if scan is not None else {}})
            if cmd.stop_reason == "goal":
                outcome = "reached"
                break
            if cmd.stop_reason is not None:
                blocked += int(cmd.stop_reason == "blocked" and cmd.replanned)
                bridge.stop()
            else:
                bridge.send_command(cmd.speed, cmd.steer)
            sleep(max(0.0, next_tick - clock()))
        stats = planner.stats
        age_ms = 1000.0 * float(np.median(scan_ages_s)) if scan_ages_s else math.nan
        return DriveResult(outcome, clock() - t0, distance, nav.replans, stats.fallbacks, stats.safety_stops,
                           blocked, outages, tuple(float(v) for v in pose), nav.recoveries, age_ms)
    finally:
        bridge.stop()


def lidar_offset_for(vehicle) -> tuple:
    """(x, y) of a vehicle's LiDAR mount in its body frame."""
    return (float(vehicle.lidar_mount_x_m), float(vehicle.lidar_mount_y_m))


def describe(result: DriveResult) -> str:
    return (f"{result.outcome} after {result.time_s:.1f} s, {result.distance_m:.2f} m driven, "
            f"{result.replans} replans, {result.fallbacks} fallbacks, {result.safety_stops} safety stops, "
            f"{result.blocked} blocked, {result.recoveries} recoveries, "
            f"{result.link_outage_ticks} ticks with the motor link down, "
            f"scans placed {result.scan_age_ms_p50:.0f} ms back (median); "
            f"final pose {result.final_pose[0]:.2f}, {result.final_pose[1]:.2f}, "
            f"{math.degrees(result.final_pose[2]):.0f} deg")
