"""The car's planning stack, built one way: Algorithm 1 with its actors, the path tracker and the
navigator's settings, all from the vehicle's own figures.

`smartbsp drive`, the twin's closed loop, HIL and the ROS node build their stack here, so what the
twin validates is what drives the car. Bad settings raise ValueError (or InputError for a models
folder); commands turn them into the CLI's one-line error.
"""
import logging
import math
import os
from typing import Dict, Optional, Sequence, Tuple

from smartbsp.grid import GridSpec
from smartbsp.lidar import LidarParams, lidar_for_vehicle
from smartbsp.swept import BodyFootprint
from smartbsp.vehicle import DiffDriveParams, VehicleParams

from .navigator import NavigatorConfig, RecoveryConfig
from .planner import CURVATURE_MARGIN, Planner, PlannerConfig
from .route import RouteConfig
from .tracker import (
    DiffDrivePIDTracker,
    DiffDriveTrackerConfig,
    PIDHeadingTracker,
    PIDTrackerConfig,
    PurePursuitConfig,
    PurePursuitTracker,
)

log = logging.getLogger(__name__)

PLANNERS = ("smartbsp", "exact")
TRACKERS = ("pure_pursuit", "pid")
DEFAULT_TRACKER = "pure_pursuit"  # the car's; the differential-drive robots steer by the heading PID
SIDE_MARGIN_M = 0.03  # clearance beside the vehicle for the stop zone, the near-field check and backing up
ROUTE_MARGIN_M = 0.05  # the route's clearance beyond the half width (the map's cells are 0.1 m)
# the route's soft band and covered ground for a robot that turns on the spot: a narrow gap with a
# bend past it, or a pocket, is no trap for it, and the car's costs (RouteConfig's defaults) made
# the Jackal's BARN runs slower (docs/planner.md, "Route")
DIFFDRIVE_SOFT_COST = 3.0
DIFFDRIVE_COVERED_COST = 1.0

_ACTORS: Dict[Tuple[str, GridSpec, Tuple[str, ...]], object] = {}


def load_actors_once(models: Optional[str], spec: GridSpec, providers: Optional[Sequence[str]] = None):
    """The actors of `models` (default: the shipped folder trained for `spec`), loaded once per
    process (a sweep runs many worlds). `.folder` is the folder used."""
    from .actors import load_actors, shipped_models_for

    folder = os.path.abspath(os.fspath(models if models is not None else shipped_models_for(spec)))
    key = (folder, spec, tuple(providers or ()))
    if key not in _ACTORS:
        _ACTORS[key] = load_actors(folder, spec, list(providers) if providers else None)
        log.info("planner smartbsp: models %s (grid fov %g deg / range %g m, %dx%d%s)", models_label(folder),
                 spec.fov_deg, spec.range_m, spec.sectors, spec.rings,
                 "" if models is not None else ", the shipped models for this sensor")
    return _ACTORS[key]


def models_label(folder) -> str:
    """How results name a models folder: a shipped one as deploy/<name>, any other as given."""
    from .actors import SHIPPED_MODELS

    path = os.path.abspath(os.fspath(folder))
    for shipped in SHIPPED_MODELS:
        if path == os.fspath(shipped):
            return "deploy/" + shipped.name
    return os.fspath(folder)


def build_planner(kind: str, spec: GridSpec, vehicle, models: Optional[str] = None, actors=None,
                  providers: Optional[Sequence[str]] = None,
                  inflation_m: float = PlannerConfig.inflation) -> Planner:
    """Algorithm 1 for `vehicle`: "smartbsp" with `actors` (or those of `models`, or the shipped
    ones trained for `spec`), or "exact", the exact planner alone."""
    if kind not in PLANNERS:
        raise ValueError("planner: expected {}, got {!r}".format(" | ".join(PLANNERS), kind))
    if kind == "smartbsp" and actors is None:
        actors = load_actors_once(models, spec, providers)
    side = vehicle.width_m / 2.0 + SIDE_MARGIN_M
    return Planner(actors if kind == "smartbsp" else None,
                   PlannerConfig(spec=spec, inflation=inflation_m, stop_zone_half_width_m=side, near_clearance_m=side,
                                 body=BodyFootprint.of_vehicle(vehicle, vehicle.lidar_mount_x_m),
                                 max_curvature=drivable_curvature(vehicle)))


def drivable_curvature(vehicle) -> float:
    """The planner's curvature limit for a vehicle: an Ackermann car's 1 / minimum turning radius
    with the margin (deploy.planner.CURVATURE_MARGIN); 0 (none) for a robot that turns on the spot."""
    return CURVATURE_MARGIN / vehicle.min_turning_radius_m if isinstance(vehicle, VehicleParams) else 0.0


def build_tracker(kind: Optional[str], vehicle, speed_mps: Optional[float] = None,
                  lookahead_m: Optional[float] = None):
    """The path tracker for `vehicle`: pure pursuit (the default) or the paper's heading PID for the
    car, the heading PID on the yaw rate for a differential-drive robot. None keeps the tracker's
    default speed (0.3 m/s) and look-ahead."""
    kind = kind or (DEFAULT_TRACKER if vehicle.steering == "ackermann" else "pid")
    if kind not in TRACKERS:
        raise ValueError("tracker: expected {}, got {!r}".format(" | ".join(TRACKERS), kind))
    over = {k: v for k, v in (("speed_mps", speed_mps), ("lookahead_m", lookahead_m)) if v is not None}
    if isinstance(vehicle, DiffDriveParams):
        if kind != "pid":
            raise ValueError(f"tracker {kind} is for the Ackermann car; the {vehicle.name} robot uses pid")
        return DiffDrivePIDTracker(DiffDriveTrackerConfig(vehicle=vehicle, **over))
    if not isinstance(vehicle, VehicleParams):
        raise TypeError(f"vehicle must be VehicleParams or DiffDriveParams, got {vehicle!r}")
    if kind == "pure_pursuit":
        return PurePursuitTracker(PurePursuitConfig(vehicle=vehicle, **over))
    return PIDHeadingTracker(PIDTrackerConfig(vehicle=vehicle, **over))


def tracker_name(tracker) -> str:
    """The TRACKERS name of a built tracker (results record which one ran)."""
    return "pure_pursuit" if isinstance(tracker, PurePursuitTracker) else "pid"


def navigator_config(vehicle, lidar_xy: Sequence[float], goal_tolerance_m: float,
                     replan_fraction: float = NavigatorConfig.replan_fraction,
                     lidar: Optional[LidarParams] = None, real_time: bool = False) -> NavigatorConfig:
    """The navigator for `vehicle` with its LiDAR at `lidar_xy` in the body frame: planning from the
    LiDAR's position, backing up behind the vehicle's own rear, onto ground inside the field of view
    of `lidar` (default: the vehicle's own LiDAR model and mount). `real_time`: a drive loop on a
    clock (the car, HIL, ROS) searches its route in the background (deploy.route)."""
    lidar = lidar if lidar is not None else lidar_for_vehicle(vehicle)
    car = isinstance(vehicle, VehicleParams)
    recovery = RecoveryConfig(rear_x_m=vehicle.body_center_x_m - vehicle.length_m / 2.0,
                              front_x_m=vehicle.body_center_x_m + vehicle.length_m / 2.0,
                              half_width_m=vehicle.width_m / 2.0 + SIDE_MARGIN_M,
                              wheelbase_m=vehicle.wheelbase_m if car else RecoveryConfig.wheelbase_m,
                              forward_steer_rad=vehicle.max_steer_rad if car else RecoveryConfig.forward_steer_rad,
                              steer_rate_radps=vehicle.max_steer_rate_radps if car else RecoveryConfig.steer_rate_radps,
                              spin_rate_radps=RecoveryConfig.spin_rate_radps if car else
                              min(RecoveryConfig.spin_rate_radps, vehicle.max_yaw_rate_radps))
    return NavigatorConfig(replan_fraction=replan_fraction, goal_tolerance_m=goal_tolerance_m,
                           planning_origin_m=(float(lidar_xy[0]), float(lidar_xy[1])),
                           steering=vehicle.steering, view_yaw_rad=lidar.mount_yaw_rad,
                           view_fov_rad=min(lidar.fov_rad, 2.0 * math.pi), recovery=recovery,
                           route=RouteConfig(clearance_m=vehicle.width_m / 2.0 + ROUTE_MARGIN_M, background=real_time,
                                             soft_cost=RouteConfig.soft_cost if car else DIFFDRIVE_SOFT_COST,
                                             covered_cost=RouteConfig.covered_cost if car else DIFFDRIVE_COVERED_COST))
