"""The twin: one PyBullet world with obstacles, a vehicle and its LiDAR, stepped on one time base.

A closed loop drives it like this (see twin/closed_loop.py)::

    with Twin(world, TwinConfig(vehicle="jetracer"), rng=np.random.default_rng(0)) as twin:
        while twin.time_s < world.time_limit:
            if twin.step_control():            # physics up to the next control tick
                scan = twin.scan()             # a LiDAR tick: ranges + body-frame points
                view = twin.planner_view(scan)  # filtered to the planner's fov and range
            twin.command(speed, steer)         # (speed, yaw rate) for the diffdrive robot
            if twin.collided(): ...
"""
import contextlib
import ctypes
import functools
import logging
import math
import os
import sys
from dataclasses import dataclass, field
from typing import List, Optional, Sequence, Tuple, Union

import numpy as np

from smartbsp.lidar import LidarParams, lidar_for_vehicle
from smartbsp.vehicle import VEHICLES, DiffDriveParams, VehicleParams
from twin.bullet_world import OBSTACLE_HEIGHT_M, build_ground, build_obstacles
from twin.geometry import WorldGeometry
from twin.lidar import RayCastLidar, filter_to_fov, ranges_to_body_points
from twin.timing import Timing
from twin.vehicle import Vehicle, make_vehicle
from twin.world import World

log = logging.getLogger(__name__)

# Collision filter groups: a pair collides when each one's group is in the other's mask (Bullet's
# rule; PyBullet's default is "either one's", so configure_client sets collisionFilterMode=0).
# Only the wheels touch the ground and only the chassis touches obstacles: no chassis-ground or
# wheel-obstacle pairs to test, and a contact with an obstacle is always the body's.
# PyBullet's own ray tests (rayTest; the twin's LiDAR casts on twin.geometry instead) run with filter
# group 1, so every obstacle keeps 1 in its mask; the ground is group 1 too, and only the filter mode
# keeps each obstacle from pairing with it.
GROUP_GROUND, GROUP_OBSTACLE, GROUP_CHASSIS, GROUP_WHEEL = 1, 2, 4, 8
RAY_GROUP = 1

PAPER_FOV_DEG = 100.0  # the paper's grid (docs/planner.md), used when a world has no sensor override
PAPER_RANGE_M = 3.0


@dataclass(frozen=True)
class TwinConfig:
    """Everything about a twin run that is not the world. `lidar=None`: an RPLIDAR A1 at the
    vehicle's own mount pose; `vehicle=None`: the world's "vehicle" field, else the JetRacer."""

    vehicle: Optional[Union[str, VehicleParams, DiffDriveParams]] = None
    lidar: Optional[LidarParams] = None
    timing: Timing = field(default_factory=Timing)
    gravity_mps2: float = 9.81
    obstacle_height_m: float = OBSTACLE_HEIGHT_M
    gui: bool = False
    # Bullet's default 50 solver iterations cost ~3x the step time for no measurable gain here:
    # with 10 the turning radius at full lock moves by 0.5% (bench/twin_rtf.py, docs/benchmarks.md).
    solver_iterations: int = 10
    solver_residual_threshold: float = 1e-4


def configure_client(client, config: TwinConfig) -> None:
    """Gravity, time step and solver settings of `config` on a (fresh or reset) client."""
    client.setGravity(0.0, 0.0, -config.gravity_mps2)
    client.setTimeStep(config.timing.dt)
    # Cone friction off (Bullet's cheaper pyramid approximation): ~10% off the step time, turning
    # radius unchanged within 0.2% (bench/twin_rtf.py). Filter mode 0: with PyBullet's default
    # ("either one's group in the other's mask") every obstacle paired with the ground through the
    # ray group's bit and Bullet computed their contacts each step: 60% of a BARN world's step.
    client.setPhysicsEngineParameter(numSolverIterations=config.solver_iterations,
                                     solverResidualThreshold=config.solver_residual_threshold,
                                     enableConeFriction=0, deterministicOverlappingPairs=1, collisionFilterMode=0)


@dataclass(frozen=True)
class Scan:
    time_s: float
    pose: Tuple[float, float, float]  # body pose in the world when the scan was taken
    ranges: np.ndarray  # [beams], NaN = no return
    points_body: np.ndarray  # [N, 2] body frame, returns only


@contextlib.contextmanager
def _c_output_silenced():
    """PyBullet's C code prints its build time (stderr) and "argv[0]=" (stdout) on import and
    connect, interleaving with progress bars and logs: send both descriptors to devnull meanwhile.
    An exception raised inside still reaches the caller, after the descriptors are restored."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        ctypes.CDLL(None).fflush(None)  # C stdio buffers when stdout is a pipe: empty it into devnull
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved + [devnull]:
            os.close(fd)


def _open_client(gui: bool):
    with _c_output_silenced():
        import pybullet
        from pybullet_utils.bullet_client import BulletClient

        return BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)


class Twin:
    """A PyBullet twin. Pass `client` (a pybullet_utils BulletClient or anything with the same
    methods) to share one; otherwise the twin opens its own, DIRECT (headless) unless config.gui,
    and closes it in close()."""

    def __init__(self, world: World, config: Optional[TwinConfig] = None, client=None,
                 rng: Optional[np.random.Generator] = None):
        self.config = config if config is not None else TwinConfig()
        self._owns_client = client is None
        if client is None:
            client = _open_client(self.config.gui)
        self.client = client
        self.rng = rng
        self.timing = self.config.timing
        self.reset(world)

    # -- lifecycle -------------------------------------------------------------------------------
    def reset(self, world: Optional[World] = None) -> None:
        """Rebuild the simulation for `world` (or the current one) with the vehicle at its start."""
        if world is not None:
            self.world = world
        c, cfg = self.client, self.config
        c.resetSimulation()
        configure_client(c, cfg)
        self.ground_id = build_ground(c)
        self.obstacle_ids: List[int] = build_obstacles(c, self.world, cfg.obstacle_height_m)
        self._obstacle_set = frozenset(self.obstacle_ids)
        vehicle = cfg.vehicle if cfg.vehicle is not None else (self.world.vehicle or "jetracer")
        self.vehicle: Vehicle = make_vehicle(c, vehicle, self.world.start)
        lidar_params = cfg.lidar if cfg.lidar is not None else lidar_for_vehicle(self.vehicle.params)
        self.geometry = WorldGeometry(self.world)
        self.lidar = RayCastLidar(self.geometry, lidar_params, self.rng)
        self._set_collision_filters()
        self.step_count = 0
        self.watch_contacts = False  # check for obstacle contacts after every physics step
        self._contact_seen = False

    def add_obstacles(self, obstacles: Sequence) -> None:
        """Obstacles that appear mid-run (a door closing, a box put down): their bodies, collision
        filters and geometry (clearance) join the world's. `self.world` becomes the world with them."""
        import dataclasses

        added = dataclasses.replace(self.world, obstacles=tuple(obstacles))
        self.world = dataclasses.replace(self.world, obstacles=tuple(self.world.obstacles) + tuple(obstacles))
        self.obstacle_ids += build_obstacles(self.client, added, self.config.obstacle_height_m)
        self._obstacle_set = frozenset(self.obstacle_ids)
        self.geometry = self.lidar.geometry = WorldGeometry(self.world)
        self._set_collision_filters()

    def _set_collision_filters(self) -> None:
        c, body = self.client, self.vehicle.body_id
        # The diffdrive robot's ball casters are part of its chassis and may touch the ground, and
        # its wheels are its outermost parts, so they keep colliding with obstacles. The JetRacer's
        # (sphere) wheels lie inside its body outline: only its chassis meets obstacles.
        diffdrive = isinstance(self.vehicle.params, DiffDriveParams)
        # bound once: a BulletClient makes a new partial on every attribute access (~1.7 us a call)
        only_chassis = {} if diffdrive else {"linkIndexA": -1}
        self._contact_points = functools.partial(c.getContactPoints, bodyA=body, **only_chassis)
        self._step_simulation = c.stepSimulation
        c.setCollisionFilterGroupMask(self.ground_id, -1, GROUP_GROUND,
                                      GROUP_WHEEL | (GROUP_CHASSIS if diffdrive else 0))
        for oid in self.obstacle_ids:
            c.setCollisionFilterGroupMask(oid, -1, GROUP_OBSTACLE,
                                          RAY_GROUP | GROUP_CHASSIS | (GROUP_WHEEL if diffdrive else 0))
        c.setCollisionFilterGroupMask(body, -1, GROUP_CHASSIS, GROUP_OBSTACLE | (GROUP_GROUND if diffdrive else 0))
        for j in range(c.getNumJoints(body)):
            c.setCollisionFilterGroupMask(body, j, GROUP_WHEEL, GROUP_GROUND | (GROUP_OBSTACLE if diffdrive else 0))

    def close(self) -> None:
        if self._owns_client and self.client is not None:
            self.client.disconnect()
        self.client = None

    def __enter__(self) -> "Twin":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- time ------------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self.step_count * self.timing.dt

    def step_physics(self) -> None:
        self.vehicle.apply(self.timing.dt)
        self._step_simulation()
        self.step_count += 1
        if self.watch_contacts and not self._contact_seen and self.collided():
            self._contact_seen = True

    def step_control(self) -> bool:
        """Step physics up to the next control tick; True when that tick is also a LiDAR tick."""
        for _ in range(self.timing.steps_per_control):
            self.step_physics()
        return self.lidar_due

    @property
    def lidar_due(self) -> bool:
        return self.step_count % self.timing.steps_per_lidar == 0

    # -- vehicle ---------------------------------------------------------------------------------
    def pose(self) -> Tuple[float, float, float]:
        return self.vehicle.pose()

    def command(self, a: float, b: float) -> None:
        """(speed m/s, steer rad) for the JetRacer; (speed m/s, yaw rate rad/s) for the diffdrive robot."""
        self.vehicle.command(a, b)

    def stop(self) -> None:
        self.vehicle.command(0.0, 0.0)

    # -- sensing ---------------------------------------------------------------------------------
    def scan(self) -> Scan:
        pose = self.pose()
        ranges = self.lidar.scan(pose)
        return Scan(self.time_s, pose, ranges, ranges_to_body_points(ranges, self.lidar.params))

    @property
    def planner_fov_rad(self) -> float:
        s = self.world.sensor
        return math.radians(s.fov_deg if s is not None and s.fov_deg is not None else PAPER_FOV_DEG)

    @property
    def planner_range_m(self) -> float:
        s = self.world.sensor
        return s.range_m if s is not None and s.range_m is not None else PAPER_RANGE_M

    def planner_view(self, scan: Scan) -> np.ndarray:
        """The scan's body-frame points within the planner's field of view and range, both measured
        from the LiDAR (the planning frame's origin, deploy.navigator), as the paper's car did."""
        p = self.lidar.params
        return filter_to_fov(scan.points_body, self.planner_fov_rad, self.planner_range_m,
                             origin=(p.mount_x_m, p.mount_y_m))

    # -- outcome ---------------------------------------------------------------------------------
    def contacts(self) -> List[int]:
        """Ids of obstacle bodies in contact with the vehicle (PyBullet contact points, ground excluded)."""
        return sorted({p[2] for p in self._contact_points() if p[2] in self._obstacle_set})

    def collided(self) -> bool:
        return bool(self.contacts())

    def collided_since_check(self) -> bool:
        """With `watch_contacts`: whether any physics step since the last call touched an obstacle
        (so a graze between two control ticks is not missed); otherwise `collided()` now."""
        if not self.watch_contacts:
            return self.collided()
        seen, self._contact_seen = self._contact_seen, False
        return seen  # step_physics checked every step, the latest included

    def clearance(self, pose: Optional[Sequence[float]] = None) -> float:
        """Distance from the vehicle's body rectangle to the nearest obstacle (inf in an empty world)."""
        return self.geometry.polygon_clearance(self.vehicle.body_rectangle(pose))

    def distance_to_goal(self) -> float:
        x, y, _ = self.pose()
        return math.hypot(self.world.goal[0] - x, self.world.goal[1] - y)

    def goal_reached(self) -> bool:
        return self.distance_to_goal() <= self.world.goal_tolerance


def vehicle_names() -> Tuple[str, ...]:
    return tuple(VEHICLES)
