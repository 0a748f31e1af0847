"""Replanning and tracking, the part of the drive loop that the twin validates as it is.

Every time a fraction (default 10%) of the current path's length has been driven, or when there
is no usable path, the navigator plans again from the latest scan: it moves the scan into the
planning frame (the body frame shifted to the LiDAR's position, x still forward), asks the
Algorithm-1 planner for a path, puts the path in the world at the pose the scan was taken from,
and the tracker follows it. It commands a stop, and says why, whenever the planner finds no free
path, a point lies in the stop zone, or the goal is reached. The car's drive loop and the twin's
closed loop both call `Navigator.update`, so what the twin validates is what drives the car.

Memory (beyond the paper, on by default): the points of the last `MemoryConfig.max_age_s` seconds
of scans, kept in the odometry frame, de-duplicated and bounded in count, go to the planner with
each scan, so an obstacle that left the view (inside the LiDAR's minimum range, behind the car's
body, occluded) still counts for the stop zone and the collisions; the grid stays the current scan's.

Route (beyond the paper, on by default, deploy.route): the planner aims at the point 1.5 m along
the cheapest route to the goal over the map of everything seen so far, not at the goal itself.

Recovery (beyond the paper, on by default): A2 is fixed straight ahead, so an obstacle close in
front can leave none of the 625 paths free, and standing still the car would see the same scan
for ever. After such a stop the navigator makes a three-point turn toward the freer side (the
route's side, else the planner's committed temporary-target side, else the side with fewer points
within 1 m, else the goal's): it reverses with the nose swinging that way, then
(forward_distance_m > 0) forward at full lock (the diffdrive robot turns on the spot), each leg
only while the next stretch of its sweep is clear of the scan's and the memory's points and lay in
the LiDAR's field of view in a recent scan, at most `max_attempts` times in a row before it stays
stopped; then it plans again. Blocked with the route's point off to one side (`face_route_rad`),
it first turns to face it: the diffdrive robot on the spot, the car by a K-turn. Before any of
that, the diffdrive robot tracks the route's own way where its body keeps clear along it
(`route_path_m`), and the car searches the arcs it can steer for a way along the route
(deploy.lattice, `search_progress_m`). With the route's point behind it (`search_behind_rad`), the
car searches so even with paths free, and K-turns to face it where its arcs find no way; the
diffdrive robot turns on the spot to face it.
Pass the whole scan, not only the planner's field of view.
"""
import copy
import functools
import math
import time
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np

from smartbsp.frames import compose, finite_rows, to_child, to_parent, within, wrap_angle
from smartbsp.vehicle import JETRACER, clamp

from . import lattice
from .lattice import LatticeConfig, LatticePath
from .planner import Plan, Planner
from .route import RouteConfig, RouteMap


@dataclass(frozen=True)
class RecoveryConfig:
    """What to do after a stop with no free path. Body-frame figures default to the JetRacer."""

    enabled: bool = True  # False: stop and stay stopped (no route path, no search, no recovery)
    speed_mps: float = 0.15
    distance_m: float = 0.4  # the reverse leg
    turn: float = 0.25  # reversing: steering angle (rad) for the car, yaw rate (rad/s) for the diffdrive robot
    # the forward leg of the three-point turn: the car at `forward_steer_rad` for this distance, the
    # diffdrive robot turning on the spot at `spin_rate_radps` through `forward_distance_m / 0.2` rad.
    # Off (0) by default: in the drive test around one post it turned the car away from the goal
    # for good (docs/planner.md, "Recovery")
    forward_distance_m: float = 0.0
    forward_steer_rad: float = JETRACER.max_steer_rad
    wheelbase_m: float = JETRACER.wheelbase_m
    # how fast the steering moves: the search's arcs, and the legs' wait for it
    steer_rate_radps: float = JETRACER.max_steer_rate_radps
    rear_x_m: float = JETRACER.body_center_x_m - JETRACER.length_m / 2.0  # the car's back, body frame
    front_x_m: float = JETRACER.body_center_x_m + JETRACER.length_m / 2.0  # and its front
    half_width_m: float = JETRACER.width_m / 2.0 + 0.03  # with the clearance kept from every point
    look_m: float = 0.15  # each tick, the next this much of the manoeuvre's sweep must be clear
    # and seen: inside the LiDAR's field of view from some scan taken within the last `seen_m` of
    # travel (a sensor with a blind sector behind, the Jackal's 270 deg Hokuyo, backed into posts it
    # never saw). Travel, not time: standing blocked, the ground behind stays seen; on the move,
    # odometry drift grows with the distance driven
    seen_m: float = 3.0
    max_attempts: int = 3  # consecutive recoveries without a free path before giving up the way
    # giving up the way: the route's stretch from `refuse_from_m` to `refuse_to_m` ahead is marked
    # on the route map as given up (costly, RouteMap.give_up), so that the route goes another way
    # where there is one, and the attempts start again; after `max_refusals` of those the vehicle
    # stays stopped
    max_refusals: int = 4
    refuse_from_m: float = 0.5
    refuse_to_m: float = 1.5
    refuse_radius_m: float = 0.3  # marked round each point of the stretch: wider than the way's cheap lane
    refuse_travel_m: float = 0.1  # a way is given up again only after moving (or turning) this much
    # the car that stays within `stall_radius_m` of one place for `stall_s` gives up the way too: it
    # goes to and fro, ways searched and paths of the grid each gaining a little and losing it again,
    # never blocked (every clutter failure of session 12 ended so). Not the diffdrive robot, whose
    # turns on the spot are part of its way (BARN, Jackal: 49 -> 45 of 50 with the rule); 0: off
    stall_s: float = 6.0
    stall_radius_m: float = 0.4
    # blocked with the route's point farther than this off its heading (about one 20 deg sector of
    # the grid each side: the paths reach there), the vehicle first turns to face it: the diffdrive
    # robot on the spot, the car by a K-turn (legs at full lock, forward toward the point and back
    # with the nose swinging toward it, each leg up to `face_leg_m` and while clear and seen, at
    # most `face_legs` legs; one of the bounded attempts)
    face_route_rad: float = 0.35
    face_look_m: float = 1.0  # the route's point this far ahead is the one faced (the way into the gap)
    face_leg_m: float = 0.4
    face_legs: int = 6
    # the diffdrive robot with no path of the grid free tracks the route's own way, where its body
    # keeps its clearance along this much of it (checked again at every scan); 0: off. Not the
    # car: it cuts the route's sharp bends, finds its way blocked a scan later, and backs out
    route_path_m: float = 0.8
    # the car with no path of the grid free (or a point in its stop zone) searches the arcs it can
    # steer, forward and back, for a way this far along the route (deploy.lattice); it takes the way
    # only if it gains `search_gain_m`, and follows it to its end, searching again at the end of
    # each arc and when a scan finds the rest no longer clear; 0: off
    search_progress_m: float = 1.2
    search_gain_m: float = 0.3
    # the way searched is driven at this speed, slowing at `search_brake_mps2` to stop where it ends
    # or changes direction (at 0.25 m/s the JetRacer coasts 3 cm past a stop commanded at the end:
    # clutter 5007, 1.4 cm from a wall)
    search_speed_mps: float = 0.25
    search_brake_mps2: float = 0.5
    # and searches so too with the grid's paths free when the route's point `face_look_m` ahead is
    # farther off its heading than this, and K-turns to face it where the search finds no way (the
    # diffdrive robot turns on the spot to face it): the paths fan out forward, and the one taken
    # toward a point behind drives away from it (clutter 9000: back into a dead end the route had
    # just left)
    search_behind_rad: float = math.pi / 2.0
    # the diffdrive robot with nothing clear behind turns on the spot this far (rad) instead
    spin_rad: float = 0.8
    # the diffdrive robot's turns on the spot (rad/s): facing the route and the spin above. At the
    # reverse leg's 0.25 rad/s a turn to face a route 2.4 rad off took 9.6 s standing, and the
    # Jackal was judged stuck in open worlds (scenario 1, seeds 5011 and 5077); docs/planner.md
    spin_rate_radps: float = 1.0

    def __post_init__(self):
        if not (self.speed_mps > 0.0 and self.search_speed_mps > 0.0 and self.search_brake_mps2 > 0.0):
            raise ValueError("recovery speed_mps, search_speed_mps and search_brake_mps2 must be > 0, got "
                             f"{self.speed_mps!r}, {self.search_speed_mps!r}, {self.search_brake_mps2!r}")
        if not self.spin_rate_radps > 0.0:
            raise ValueError(f"recovery spin_rate_radps must be > 0, got {self.spin_rate_radps!r}")
        if not (self.stall_s >= 0.0 and self.stall_radius_m > 0.0):
            raise ValueError(f"recovery stall_s must be >= 0 and stall_radius_m > 0, got {self.stall_s!r}, "
                             f"{self.stall_radius_m!r}")


@dataclass(frozen=True)
class MemoryConfig:
    """Points seen in the last seconds, kept in the odometry frame (docs/planner.md, "Memory")."""

    max_age_s: float = 2.0  # 0: no memory
    max_points: int = 6000
    cell_m: float = 0.02  # one point per cell this wide, the newest
    radius_m: float = 3.5  # only points within this of the LiDAR are kept


class PointMemory:
    """Scan points in the odometry (world) frame, bounded in count and age.

    An obstacle that left the LiDAR's view (behind the car's own body, inside the LiDAR's minimum
    range, or occluded) while the car turned keeps counting for the stop zone and the collisions
    for `max_age_s` (`recent`), and for the recovery's clearance while the car has travelled less
    than `keep_m` since (`near`: the travel stamps are the navigator's `travel_m`); de-duplicated
    on a `cell_m` raster (the newest point of a cell wins), at most `max_points` (the newest).
    `complete_since_m` is the travel after which no point was dropped for the count."""

    def __init__(self, config: MemoryConfig = MemoryConfig(), keep_m: float = 0.0):
        self.config = config
        self.keep_m = keep_m
        self._rows = np.zeros((0, 4))  # x, y (world), time, travel: one array, one copy per scan
        self._cells = np.zeros(0, dtype=np.int64)  # each point's raster cell, one point per cell
        self.complete_since_m = -math.inf

    @property
    def points(self) -> np.ndarray:
        return self._rows[:, :2]

    @property
    def times(self) -> np.ndarray:
        return self._rows[:, 2]

    @property
    def travels(self) -> np.ndarray:
        return self._rows[:, 3]

    def add(self, points_world: np.ndarray, time_s: float, travel_m: float = 0.0) -> None:
        c = self.config
        if c.max_age_s <= 0.0:
            return
        new = finite_rows(points_world)
        ij = np.floor(new / c.cell_m).astype(np.int64)
        cells, first = np.unique(ij[:, 0] * (1 << 32) + ij[:, 1], return_index=True)  # one per cell
        order = np.argsort(first)  # the scan's own order
        new_cells = cells[order]
        # the old points still young enough or near enough in travel, but not in a cell a new one took
        # (the new cells are sorted: a binary search each, no sort of the whole memory)
        old = self._rows
        keep = (old[:, 2] >= time_s - c.max_age_s) | (old[:, 3] > travel_m - self.keep_m)
        at = np.minimum(np.searchsorted(cells, self._cells), max(len(cells) - 1, 0))
        if len(cells):
            keep &= cells[at] != self._cells
        kept = np.flatnonzero(keep)
        rows = np.empty((len(new_cells) + len(kept), 4))  # newest first
        rows[:len(new_cells), :2] = new.take(first[order], axis=0)
        rows[:len(new_cells), 2] = time_s
        rows[:len(new_cells), 3] = travel_m
        rows[len(new_cells):] = old.take(kept, axis=0)
        all_cells = np.concatenate([new_cells, self._cells.take(kept)])
        if len(rows) > c.max_points:
            self.complete_since_m = max(self.complete_since_m, float(rows[c.max_points:, 3].max()))
            rows, all_cells = rows[:c.max_points], all_cells[:c.max_points]
        self._rows, self._cells = rows, all_cells

    def recent(self, time_s: float, centre, radius: float) -> np.ndarray:
        """The remembered points younger than `max_age_s` within `radius` of `centre` (world frame)."""
        return within(self.points.compress(self.times >= time_s - self.config.max_age_s, axis=0), centre, radius)

    def near(self, centre, radius: float) -> np.ndarray:
        """Every remembered point within `radius` of `centre`: the recovery's view."""
        return within(self.points, centre, radius)


@dataclass(frozen=True)
class NavigatorConfig:
    replan_fraction: float = 0.1  # replan once this fraction of the current path has been driven
    goal_tolerance_m: float = 0.5
    # Inside the tolerance the car keeps closing in, and stops at this fraction of it or where the
    # distance starts to grow again (its closest approach): the pose is the car's belief, and a car
    # that stopped on the tolerance's edge by dead reckoning ends outside it as often as inside
    arrive_fraction: float = 0.5
    planning_origin_m: Tuple[float, float] = (0.0, 0.0)  # the LiDAR's (x, y) in the body frame
    scan_timeout_s: float = 0.5  # no scan for this long: stop (a silent LiDAR must not drive blind)
    steering: str = "ackermann"  # the command's second value: "ackermann" angle or "yaw_rate"
    # the LiDAR's field of view in the body frame (centre, width in rad): what the recovery counts as seen
    view_yaw_rad: float = 0.0
    view_fov_rad: float = 2.0 * math.pi
    recovery: RecoveryConfig = RecoveryConfig()
    memory: MemoryConfig = MemoryConfig()
    route: RouteConfig = RouteConfig()

    def __post_init__(self):
        if not 0.0 < self.arrive_fraction <= 1.0:
            raise ValueError(f"arrive_fraction must be in (0, 1], got {self.arrive_fraction}")
        if not 0.0 < self.replan_fraction <= 1.0:
            raise ValueError(f"replan_fraction must be in (0, 1], got {self.replan_fraction}")
        if not 0.0 < self.view_fov_rad <= 2.0 * math.pi:
            raise ValueError(f"view_fov_rad must be in (0, 2 pi], got {self.view_fov_rad}")
        if self.steering not in ("ackermann", "yaw_rate"):
            raise ValueError(f"steering must be 'ackermann' or 'yaw_rate', got {self.steering!r}")


@dataclass(frozen=True)
class NavCommand:
    """What to send to the motors: (speed, steer) for the car, (speed, yaw rate) for diffdrive."""

    speed: float
    steer: float
    stop_reason: Optional[str] = None  # one of STOP_REASONS, or None
    replanned: bool = False
    plan: Optional[Plan] = None
    recovering: bool = False  # backing up after a stop with no free path
    searching: bool = False  # the car drives a way its arcs found along the route (deploy.lattice)


# goal: reached; blocked: no free path; safety_stop: a point in the stop zone; scan_timeout: no scan
# for scan_timeout_s (a silent LiDAR); no_scan_yet: nothing planned yet (before the first scan);
# recovery_done: backed up, or at the end of the way searched (deploy.lattice), waiting for the next
# scan to plan from
ROUTE_PATH_DT = 0.05  # s, the time step of the route path's prediction
TURN_TRAVEL_M = 0.25  # travel counted per radian turned (about a body's half length)
VIEW_STEP_M = 0.02  # the views kept are about this far apart in travel (the newest replaces a nearer one)
DEPTH_TOL_M = 1e-6  # a point inside the clearance "comes no deeper" within this (rounding)
FOOTPRINT_STEP_M, FOOTPRINT_STEP_RAD = 0.05, 0.1  # the body's poses kept are about this far apart
MIN_SEARCH_SPEED_MPS = 0.05  # slowing for the end of a way searched: no slower than this (it must get there)
ROUTE_SIDE_M = 0.1  # the route's point this far to one side (of 1.5 m ahead) picks the recovery's side
# a recovery leg, or a way searched after a change of direction, rolls once the car's steering is this near its angle
STEER_TOL_RAD = 0.05
ARRIVE_HYSTERESIS_M = 0.01  # growth of the distance to the goal that marks the closest approach
STOP_REASONS = ("goal", "blocked", "safety_stop", "scan_timeout", "no_scan_yet", "recovery_done")


class Navigator:
    """Algorithm 1 in a loop: `update(pose, dt, scan)` -> NavCommand."""

    def __init__(self, planner: Planner, tracker, goal_world: Sequence[float],
                 config: NavigatorConfig = NavigatorConfig()):
        self.planner = planner
        self.tracker = tracker
        self.config = config
        self.goal = np.asarray(goal_world[:2], dtype=np.float64)
        self._planning_in_body = (*config.planning_origin_m, 0.0)  # the planning frame's pose in `body`
        self.path_world: Optional[np.ndarray] = None
        self.plan: Optional[Plan] = None
        self.plan_latencies_s = []
        self.replans = 0
        self.memory = PointMemory(config.memory, config.recovery.seen_m)
        self.travel_m = 0.0  # distance driven plus TURN_TRAVEL_M per radian turned: what drift grows with
        self._last_yaw: Optional[float] = None
        self._views = np.zeros((0, 4))  # recent scans: travel, LiDAR x, y and heading (odometry frame)
        self._footprints = np.zeros((0, 4))  # recent body poses: travel, x, y, heading (odometry frame)
        self._clock = 0.0
        self._path_length = 0.0
        self._driven = 0.0
        self._last_xy: Optional[Tuple[float, float]] = None
        self._since_scan = 0.0
        self._scan_world: Optional[np.ndarray] = None  # the latest scan's points, odometry frame
        self._leg = None  # recovery: "reverse" or "forward" while recovering, else None
        self._leg_left = 0.0  # metres (radians for a turn on the spot) still to go on this leg
        self._side = 0.0  # recovery: +1 turn the nose left, -1 right
        self._recovery_turn = 0.0  # the reverse leg's steering angle or yaw rate
        self._recovery_attempts = 0
        self._steering = 0.0  # the car's steering angle: the commanded angles, reached at `steer_rate_radps`
        self._direction = 1.0  # +1 forward, -1 back: the way the car last drove
        self._route_path_world: Optional[np.ndarray] = None  # the route's way, tracked while the grid is blocked
        self.distance_m = 0.0  # distance driven
        self.last_command = NavCommand(0.0, 0.0, "no_scan_yet")  # what `update` returned last
        self._search: Optional[LatticePath] = None  # the car's way by its arcs (_search_way), poses in the world
        self._search_next_m = 0.0  # the distance at which its first arc ends: search again
        self._search_until_m = 0.0  # the distance at which the way first searched ends: its end
        self._search_arc_m = 0.0  # the length of one arc of the way followed
        self._k_turn = False  # the car's recovery is a K-turn toward the route (_start_facing_route)
        self._facing_legs = 0  # and may start this many more legs
        self.recoveries = 0
        self.searches = 0  # ways found by the car's search (_search_way) and followed
        self.refusals = 0  # ways given up (_refuse_way)
        self._refused_at_m = -math.inf  # travel_m at the latest
        self._last_recovery_pose: Optional[Tuple[float, float, float]] = None
        self._stall_xy: Optional[Tuple[float, float]] = None  # where the car has stayed near since `_stall_t`
        self._stall_t = 0.0
        self._closest_inside = math.inf  # the least distance to the goal since entering the tolerance
        self.route: Optional[RouteMap] = None  # made at the first pose (deploy.route)
        self.target: Optional[np.ndarray] = None  # where the latest plan aimed (odometry frame)

    def planning_pose(self, pose: Sequence[float]) -> Tuple[float, float, float]:
        """World pose of the planning frame (the LiDAR's position, the body's heading)."""
        return compose(pose, self._planning_in_body)

    def distance_to_goal(self, pose: Sequence[float]) -> float:
        return float(math.hypot(self.goal[0] - pose[0], self.goal[1] - pose[1]))

    def _arrived(self, distance: float) -> bool:
        tolerance = self.config.goal_tolerance_m
        if distance > tolerance:
            self._closest_inside = math.inf
            return False
        if distance > self._closest_inside + ARRIVE_HYSTERESIS_M or distance <= self.config.arrive_fraction * tolerance:
            self._closest_inside = -math.inf  # arrived: it stays so while the car is inside the tolerance
            return True
        self._closest_inside = min(self._closest_inside, distance)
        return False

    def _replan_due(self) -> bool:
        if self.plan is None or not self.plan.ok or self.plan.safety_stop:
            return True
        return self._driven >= self.config.replan_fraction * self._path_length

    def _remembered(self, frame) -> np.ndarray:
        """The memory's points near the frame (x, y, yaw), in that frame."""
        near = self.memory.recent(self._clock, frame, self.config.memory.radius_m)
        return to_child(near, frame)

    def _replan(self, scan_points_body: np.ndarray, scan_pose: Sequence[float]) -> Plan:
        frame = self.planning_pose(scan_pose)
        points = to_child(scan_points_body, self._planning_in_body)
        target = self.route.waypoint(frame, self._clock) if self.route is not None else None
        self.target = self.goal if target is None else target
        goal = to_child(self.target[None], frame)[0]
        if target is not None and math.dist(target, self.goal) > self.route.cell_m:
            # a point on the way, not a place to stop at: at a bend the route brings it nearer than
            # the look-ahead, and the planner drives straight at a goal within its direct_near_goal_m
            reach, d = self.config.route.lookahead_m, math.hypot(goal[0], goal[1])
            if 1e-9 < d < reach:
                goal = goal * (reach / d)
        remembered = self._remembered(frame)
        t0 = time.perf_counter()
        plan = self.planner.plan(points, goal, remembered) if len(remembered) else self.planner.plan(points, goal)
        self.plan_latencies_s.append(time.perf_counter() - t0)
        self.replans += 1
        self.plan = plan
        self.path_world = to_parent(plan.path, frame)
        self._path_length = _polyline_length(self.path_world)
        self._driven = 0.0
        self.tracker.reset()
        return plan

    def update(self, pose: Sequence[float], dt: float, scan_points_body: Optional[np.ndarray] = None,
               scan_pose: Optional[Sequence[float]] = None) -> NavCommand:
        """One control tick. `scan_points_body`: the latest scan's points in the body frame, taken
        at `scan_pose` (default: `pose`), or None when no new scan arrived since the last tick."""
        self.last_command = self._update(pose, dt, scan_points_body, scan_pose)
        return self.last_command

    def _update(self, pose, dt, scan_points_body, scan_pose) -> NavCommand:
        self._clock += dt
        xy = (float(pose[0]), float(pose[1]))
        if self._last_xy is not None:
            step = float(np.hypot(xy[0] - self._last_xy[0], xy[1] - self._last_xy[1]))
            self._driven += step
            self.distance_m += step
            self.travel_m += step + TURN_TRAVEL_M * abs(wrap_angle(float(pose[2]) - self._last_yaw))
        self._last_xy, self._last_yaw = xy, float(pose[2])
        if self.config.steering == "ackermann":  # the diffdrive robot's second command is a yaw rate
            swing = self.config.recovery.steer_rate_radps * dt
            self._steering += clamp(self.last_command.steer - self._steering, -swing, swing)
            if self.last_command.speed != 0.0:
                self._direction = math.copysign(1.0, self.last_command.speed)
        self._add_footprint(pose)
        if self.route is None and self.config.route.enabled:
            self.route = RouteMap(self.config.route, xy, self.goal)
        if self.route is not None:
            self.route.cover(xy)
        if self._arrived(self.distance_to_goal(pose)):
            return NavCommand(0.0, 0.0, "goal")
        replanned = False
        self._since_scan = 0.0 if scan_points_body is not None else self._since_scan + dt
        if self._since_scan > self.config.scan_timeout_s:
            self._stall_xy = None  # standing for want of a scan is no stall of the way
            return NavCommand(0.0, 0.0, "scan_timeout", False, self.plan)
        if self._stalled(xy) and self._refuse_way(pose) and self._search is not None:
            self._end_search(False)  # the way searched leads into what was given up
        at = pose if scan_pose is None else scan_pose
        scan_world = None
        if scan_points_body is not None:
            scan_world = to_parent(finite_rows(scan_points_body), at)
            lidar = self.planning_pose(at)
            if self.route is not None:  # the route is searched on a map that has this scan
                self.route.add(scan_world, lidar)
        if scan_points_body is not None and self._leg is None and self._replan_due():
            self._replan(scan_points_body, at)
            replanned = True
        if scan_world is not None:
            # remembered after planning: the planner gets this scan as the scan, older ones as memory
            self._scan_world = scan_world
            self.memory.add(within(scan_world, lidar, self.config.memory.radius_m), self._clock, self.travel_m)
            view = np.array([self.travel_m, lidar[0], lidar[1], lidar[2] + self.config.view_yaw_rad])
            views = self._views[self._views[:, 0] >= self.travel_m - self.config.recovery.seen_m]
            if len(views) >= 2 and self.travel_m - views[-2, 0] < VIEW_STEP_M:
                views = views[:-1]  # standing still: one view for the pose, not one per scan
            self._views = np.concatenate([views, view[None]])
        if self._leg is not None:
            return self._recover(pose, replanned)
        if self.plan is None:
            return NavCommand(0.0, 0.0, "no_scan_yet")
        if self._search_way(pose, scan_world is not None, replanned):
            direction, steer = float(self._search.directions[0]), float(self._search.steers[0])
            speed = self._search_speed() * direction
            if direction != self._direction and not self._steered(steer):
                speed = 0.0  # a change of direction: the steering swings standing, as the search drives it
            return NavCommand(speed, steer, None, replanned, self.plan, searching=True)
        if self.plan is None:  # the way searched ended: wait for the next scan's plan
            return NavCommand(0.0, 0.0, "recovery_done", replanned)
        if (replanned and self._closest_inside == math.inf and self._route_behind(pose)
                and self._start_facing_route(pose)):
            # the diffdrive robot turns on the spot to face it; the car, whose arcs found no way to
            # it, K-turns: the grid's paths fan out forward, away from it (clutter 3011: to and fro
            # 0.1 m in a pocket, forward by the grid and back by the arcs, until the run was stuck).
            # Not inside the goal's tolerance: there the vehicle closes in and stops (`_arrived`)
            return self._recover(pose, replanned)
        if not self.plan.ok or self.plan.safety_stop:
            if self._closest_inside < math.inf:  # inside the tolerance, and as close as it can get
                return NavCommand(0.0, 0.0, "goal", replanned, self.plan)
            if replanned:
                self._route_path_world = None if self.plan.safety_stop else self._route_path(pose)
            if self._route_path_world is not None:  # no path of the grid free: the route's own way
                speed, steer = self.tracker.update(self._route_path_world, pose, dt)
                return NavCommand(float(speed), float(steer), None, replanned, self.plan)
            reason = "blocked" if not self.plan.ok else "safety_stop"
            if replanned and self._start_recovery(pose):
                return self._recover(pose, replanned)
            return NavCommand(0.0, 0.0, reason, replanned, self.plan)
        self._recovery_attempts = 0
        speed, steer = self.tracker.update(self.path_world, pose, dt)
        return NavCommand(float(speed), float(steer), None, replanned, self.plan)

    def _route_path(self, pose) -> Optional[np.ndarray]:
        """The diffdrive robot with no path of the grid free: the route's own way for the next
        `route_path_m`, as the tracker would drive it (a copy of it, on the robot's kinematics), if
        the body keeps its clearance all along and covers only seen ground; the positions [K, 2]
        (world frame) to track, else None. The grid's paths reach out 3 m at the curvatures the
        actors chose; the route, on 0.1 m cells, knows a way through a gap the body fits with a
        sharp bend just past it, which none of them has and the robot can turn on the spot."""
        r = self.config.recovery
        if (not r.enabled or self.config.steering != "yaw_rate" or r.route_path_m <= 0.0 or self.route is None
                or self.target is None or self.target is self.goal):
            return None
        steps = np.arange(0.0, r.route_path_m + r.look_m + 1e-9, 0.1)
        way = to_child(np.array([self.route.along(pose, d) for d in steps]), pose)
        tracker = copy.deepcopy(self.tracker)
        tracker.reset()
        x = y = th = driven = 0.0
        poses = [(0.0, 0.0, 0.0)]
        while driven < r.route_path_m and len(poses) < 200:
            speed, turn = tracker.update(way, (x, y, th), ROUTE_PATH_DT)
            if speed <= 0.0:
                return None
            x, y = x + speed * math.cos(th) * ROUTE_PATH_DT, y + speed * math.sin(th) * ROUTE_PATH_DT
            th += turn * ROUTE_PATH_DT  # the command's second value is a yaw rate
            driven += speed * ROUTE_PATH_DT
            poses.append((x, y, th))
        poses = np.array(poses)
        if not self._poses_clear(pose, poses, driven):
            return None
        return to_parent(poses[:, :2], pose)

    def _search_way(self, pose, new_scan: bool, replanned: bool) -> bool:
        """The car with no path of the grid free, a point in its stop zone, or the route's point
        behind it (`_route_behind`): whether it drives a way along the route by the arcs it can
        steer (deploy.lattice). The way is searched at such a scan; if it gains `search_gain_m`
        along the route and the body keeps its clearance all along it and covers only seen ground,
        the car follows it to its end (the grid's plans wait), steering its first arc, and
        searching again where that arc ends or when a scan finds the rest of the way no longer
        clear; it stops following when a search finds no such way. Then the grid's paths again, or
        the recovery, from a plan of the next scan: the grid's latest plan was made where the way
        began (clutter 9007: tracked from where the way ended, its path cut a box's corner)."""
        if self._search is not None and self.distance_m >= self._search_until_m:
            self._end_search(replanned)  # followed to its end
            if self.plan is None:
                return False
        if not new_scan or (self._search is None and self.plan.ok and not self.plan.safety_stop
                            and not self._route_behind(pose)):
            return self._search is not None
        if self._search is None or self.distance_m >= self._search_next_m or not self._rest_clear(pose):
            found = self._lattice_way(pose)
            if found is None:
                if self._search is not None:
                    self._end_search(replanned)
                return False
            length = _polyline_length(found.poses[:, :2])
            if self._search is None:
                self._search_until_m = self.distance_m + length
                self.searches += 1
            self._search = found._replace(poses=np.column_stack([to_parent(found.poses[:, :2], pose),
                                                                  found.poses[:, 2] + pose[2]]))
            self._search_arc_m = length / len(found.steers)
            self._search_next_m = self.distance_m + self._search_arc_m
        return True

    def _search_speed(self) -> float:
        """The speed (m/s, >= 0) on the way followed: `search_speed_mps`, less where that would not
        stop at `search_brake_mps2` by the way's end or its next change of direction."""
        way, r = self._search, self.config.recovery
        arcs = 1
        while arcs < len(way.directions) and way.directions[arcs] == way.directions[0]:
            arcs += 1
        left = min(self._search_next_m - self.distance_m + (arcs - 1) * self._search_arc_m,
                   self._search_until_m - self.distance_m)
        return float(np.clip(math.sqrt(2.0 * r.search_brake_mps2 * max(left, 0.0)), MIN_SEARCH_SPEED_MPS,
                             r.search_speed_mps))

    def _end_search(self, replanned: bool) -> None:
        """Stop following the way searched; unless this tick's scan was just planned, drop the plan
        (made at another pose) so that the next scan's plan decides."""
        self._search = None
        if not replanned:
            self.plan = None

    def _route_behind(self, pose) -> bool:
        """The route's point `face_look_m` ahead lies more than `search_behind_rad` off the heading."""
        bearing = self._route_bearing(pose)
        return bearing is not None and abs(bearing) > self.config.recovery.search_behind_rad

    def _rest_clear(self, pose) -> bool:
        """The way followed, from its pose nearest the car on, still keeps the body's clearance."""
        poses = self._search.poses
        k = int(np.argmin(np.hypot(poses[:, 0] - pose[0], poses[:, 1] - pose[1])))
        rest = np.column_stack([to_child(poses[k:, :2], pose), poses[k:, 2] - pose[2]])
        travel = _polyline_length(poses[k:, :2]) + math.dist(poses[k, :2], pose[:2])
        return self._poses_clear(pose, rest, travel)

    def _lattice_way(self, pose) -> Optional[LatticePath]:
        """deploy.lattice's way along the route from `pose` (body frame), or None: not a car, no
        route, no way that gains `search_gain_m`, or one whose body rectangle does not keep clear."""
        r = self.config.recovery
        if (not r.enabled or self.config.steering != "ackermann" or r.search_progress_m <= 0.0 or self.route is None
                or self.target is None or self.target is self.goal):
            return None
        config = LatticeConfig(r.wheelbase_m, r.forward_steer_rad, r.rear_x_m, r.front_x_m, r.half_width_m,
                               progress_m=r.search_progress_m, steer_rate_radps=r.steer_rate_radps,
                               speed_mps=r.search_speed_mps)
        ahead = np.arange(0.0, r.search_progress_m + 0.6 + 1e-9, 0.1)
        way = to_child(np.array([self.route.along(pose, d) for d in ahead]), pose)
        reach = ahead[-1] + config.step_m + 0.5
        found = lattice.search(within(self._obstacles_body(pose, reach), (0.0, 0.0), reach), way, config,
                               self._steering, self._direction)
        if found is None or found.progress_m < r.search_gain_m:
            return None
        length = _polyline_length(found.poses[:, :2])
        return found if self._poses_clear(pose, found.poses, length) else None

    # -- recovery ------------------------------------------------------------------------------

    def _obstacles_body(self, pose, radius: float) -> np.ndarray:
        """The latest scan and the memory's points within `radius` of the car, in the body frame at
        `pose` (the scan in full: the caller takes what it needs)."""
        near = self.memory.near(pose, radius)
        pts = near if self._scan_world is None else np.concatenate([self._scan_world, near])
        return to_child(pts, pose)

    def _sweep_clear(self, pose, leg: str, length: float) -> bool:
        """The next `length` of a recovery leg from `pose` (the reverse arc, the car's forward arc at
        `forward_steer_rad`, or the diffdrive robot's turn on the spot, `length` in radians) keeps
        the body's clearance from every obstacle point (scan and memory) and covers only seen ground."""
        steps = np.linspace(0.0, length, max(int(math.ceil(abs(length) / 0.02)), 1) + 1)
        spin = leg == "forward" and self.config.steering == "yaw_rate"
        if spin:
            poses = np.stack([np.zeros_like(steps), np.zeros_like(steps), self._side * steps], axis=1)
        else:
            k = self._leg_curvature(leg)
            s = steps if leg == "forward" else -steps
            theta = k * s
            with np.errstate(divide="ignore", invalid="ignore"):
                x = np.where(abs(k) > 1e-9, np.sin(theta) / k, s)
                y = np.where(abs(k) > 1e-9, (1.0 - np.cos(theta)) / k, 0.0)
            poses = np.stack([x, y, theta], axis=1)
        return self._poses_clear(pose, poses, 0.0 if spin else abs(length))

    def _poses_clear(self, pose, poses: np.ndarray, travel: float) -> bool:
        """The body at every one of `poses` [K, 3] (in the body frame at `pose`, each within
        `travel` of it) keeps its clearance from every obstacle point (scan and memory), brings
        none that is inside it already deeper, and with a blind sector covers only seen ground."""
        r = self.config.recovery
        rear, front, half = r.rear_x_m - 0.03, r.front_x_m + 0.03, r.half_width_m
        # only points the body can reach: each pose lies within `travel` of this one (none for a
        # turn on the spot), and the body within its farthest corner of its pose
        reach = travel + math.hypot(max(abs(rear), abs(front)), half) + 0.01
        pts = within(self._obstacles_body(pose, reach), (0.0, 0.0), reach)
        # every point in the body frame of every pose along the leg, [poses, points], and how deep
        # inside the body with its clearance (>= 0: inside)
        c, sn = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
        dx, dy = pts[None, :, 0] - poses[:, :1], pts[None, :, 1] - poses[:, 1:2]
        u = dx * c + dy * sn
        v = -dx * sn + dy * c
        depth = _depth_inside(u, v, rear, front, half)
        # a point already inside the clearance where the body stands must come no deeper; every
        # other point must stay out. A noisy point just inside the side clearance otherwise forbade
        # every move, the way out too (BARN, Jackal, 1 cm range noise: it stood so for 60 s)
        now = _depth_inside(pts[:, 0], pts[:, 1], rear, front, half)
        if ((depth >= 0.0) & (depth > now[None] + DEPTH_TOL_M)).any():
            return False
        if self.config.view_fov_rad >= 2.0 * math.pi:
            return True
        # ground the body moves onto: its outline at every step, outside where it stands now
        outline = _rectangle_outline(rear, front, half, 0.04)
        c, sn = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
        ground = np.stack([poses[:, :1] + c * outline[:, 0] - sn * outline[:, 1],
                           poses[:, 1:2] + sn * outline[:, 0] + c * outline[:, 1]], axis=-1).reshape(-1, 2)
        ground = ground[~((ground[:, 0] >= rear) & (ground[:, 0] <= front) & (np.abs(ground[:, 1]) <= half))]
        return bool(self._seen(to_parent(ground, pose)).all())

    def _add_footprint(self, pose) -> None:
        """Keep the body's pose when it has moved or turned a little since the last one kept, over
        the last `seen_m` of travel (as the views); only with a blind sector, where `_seen` asks."""
        if self.config.view_fov_rad >= 2.0 * math.pi:
            return
        since = self.travel_m - self.config.recovery.seen_m
        prints = self._footprints
        if (len(prints) and prints[-1, 0] >= since
                and math.hypot(pose[0] - prints[-1, 1], pose[1] - prints[-1, 2]) < FOOTPRINT_STEP_M
                and abs(wrap_angle(float(pose[2]) - prints[-1, 3])) < FOOTPRINT_STEP_RAD):
            return
        row = np.array([self.travel_m, float(pose[0]), float(pose[1]), float(pose[2])])
        self._footprints = np.concatenate([prints[prints[:, 0] >= since], row[None]])

    def _seen(self, points_world: np.ndarray) -> np.ndarray:
        """Which points lay inside the LiDAR's field of view in a scan of the last `seen_m` of travel
        (one the memory still holds every point of), or under the body (with its side clearance) at
        one of its poses over that travel. The body's own ground is known free: turning and backing
        to and fro in a gap adds travel, and the scans that saw the ground behind it drop out of
        the window while it stands there (BARN, Jackal, 1 cm range noise: it stood so for 60-80 s,
        the way back clear of every point)."""
        since = max(self.travel_m - self.config.recovery.seen_m, self.memory.complete_since_m)
        seen = self._under_footprints(points_world, since)
        views = self._views[self._views[:, 0] >= since]
        if len(views) == 0:
            return seen
        cos_half = math.cos(0.5 * self.config.view_fov_rad)
        views = views[::-1]  # newest first: the newest covers most of the ground, and older ones the rest
        cos_v, sin_v = np.cos(views[:, 3]), np.sin(views[:, 3])
        x, y = points_world[:, 0], points_world[:, 1]
        rest = np.flatnonzero(~seen)  # the points nothing has covered yet
        first, size = 0, 1
        while first < len(views) and len(rest):  # views in ever larger batches, [points, views] each
            v = slice(first, first + size)
            dx, dy = x.take(rest)[:, None] - views[None, v, 1], y.take(rest)[:, None] - views[None, v, 2]
            inside = (dx * cos_v[None, v] + dy * sin_v[None, v] >= cos_half * np.hypot(dx, dy)).any(axis=1)
            seen[rest.compress(inside)] = True
            rest = rest.compress(~inside)
            first, size = first + size, 4 * size
        return seen

    def _under_footprints(self, points_world: np.ndarray, since: float) -> np.ndarray:
        """[N] whether each point lies in the body rectangle at a footprint kept since `since`."""
        r = self.config.recovery
        prints = self._footprints[self._footprints[:, 0] >= since]
        c, sn = np.cos(prints[:, 3])[None], np.sin(prints[:, 3])[None]
        dx, dy = points_world[:, :1] - prints[None, :, 1], points_world[:, 1:2] - prints[None, :, 2]
        u, v = dx * c + dy * sn, -dx * sn + dy * c
        return (_depth_inside(u, v, r.rear_x_m, r.front_x_m, r.half_width_m) >= 0.0).any(axis=1)

    def _leg_curvature(self, leg: str) -> float:
        """Signed path curvature (1/m, + turns left going forward) of a leg's arc for the car."""
        r = self.config.recovery
        if self.config.steering == "yaw_rate":
            # the heading turns at the commanded yaw rate whichever way the robot drives: backing up
            # (arc length s < 0) at yaw rate w, the heading is w t = -(w / v) s
            return -self._recovery_turn / r.speed_mps if leg == "reverse" else 0.0
        steer = self._recovery_turn if leg == "reverse" else self._side * r.forward_steer_rad
        return math.tan(steer) / r.wheelbase_m

    def rear_clear(self, pose=(0.0, 0.0, 0.0)) -> bool:
        """The reverse leg's next `look_m` is clear of the latest scan's and the memory's points."""
        if self._scan_world is None:
            return False
        return self._sweep_clear(pose, "reverse", self.config.recovery.look_m)

    def _freer_side(self, pose) -> float:
        """+1 (left) or -1 (right): the side the route's point lies on (deploy.route: it knows which
        way round is open), else the side the planner's temporary target committed to, else the
        side with fewer obstacle points within 1 m, else the goal's side."""
        if self.route is not None and self.target is not None and self.target is not self.goal:
            lateral = to_child(self.target[None], pose)[0][1]
            if abs(lateral) > ROUTE_SIDE_M:
                return 1.0 if lateral > 0 else -1.0
        committed = self.planner.committed_side
        if committed:
            return float(committed)
        pts = within(self._obstacles_body(pose, 1.0), (0.0, 0.0), 1.0)
        left, right = int((pts[:, 1] > 0).sum()), int((pts[:, 1] < 0).sum())
        if left != right:
            return 1.0 if left < right else -1.0
        goal = to_child(self.goal[None], pose)[0]
        return 1.0 if goal[1] >= 0 else -1.0

    def _start_recovery(self, pose) -> bool:
        r = self.config.recovery
        if not r.enabled:
            return False
        if self._start_facing_route(pose):
            return True
        if self._recovery_attempts >= r.max_attempts and not self._refuse_way(pose):
            return False
        self._side = self._freer_side(pose)
        # reversing, a left steering angle turns the nose right: steer against the wanted side
        wanted = -self._side * r.turn if self.config.steering == "ackermann" else self._side * r.turn
        # the nose toward that side where the space behind allows it, else straight back, else the
        # other way (BARN world 276: the turning arc met a post behind the car, which then stood
        # blocked for 90 s with straight back free)
        for turn in (wanted, 0.0, -wanted):
            self._recovery_turn = turn
            if self.rear_clear(pose):
                self._leg, self._leg_left = "reverse", r.distance_m
                self._last_recovery_pose = None
                break
        else:
            # no way back: the diffdrive robot turns on the spot (which also brings the ground behind
            # it into its LiDAR's view: BARN, three of the Jackal's failures stood so for 60-80 s, the
            # ground behind unseen in the Hokuyo's blind sector); else give up the way ahead (the
            # route turns elsewhere, and the diffdrive robot faces it at the next stop)
            if not self._start_spin(pose):
                self._refuse_way(pose)
                return False
        self._count_attempt()
        return True

    def _count_attempt(self) -> None:
        self._recovery_attempts += 1
        self.recoveries += 1

    def _refuse_way(self, pose) -> bool:
        """Give up the route's way ahead when `max_attempts` recoveries found no free path into it,
        or no recovery can start (a gap the route passes at its costly edge that no path of the
        grid fits through), or the car stalls (`_stalled`): its stretch `refuse_from_m`..
        `refuse_to_m` ahead is marked on the route map as given up (`RouteMap.give_up`: costly, not
        forbidden), the next search goes round it where another way is left, and the attempts start
        again. At most `max_refusals` times, and not again before `refuse_travel_m` of travel."""
        r = self.config.recovery
        if (self.route is None or self.route.route is None or self.refusals >= r.max_refusals
                or self.travel_m - self._refused_at_m < r.refuse_travel_m):
            return False
        end = self.route.route[-1]
        steps = np.arange(r.refuse_from_m, r.refuse_to_m + 1e-9, 0.1)
        stretch = [p for p in (self.route.along(pose, d) for d in steps) if not np.array_equal(p, end)]
        if not stretch:
            return False  # the goal is that near: never mark its own cell
        grid = np.arange(-r.refuse_radius_m, r.refuse_radius_m + 1e-9, 0.05)
        disc = np.array([(x, y) for x in grid for y in grid if x * x + y * y <= r.refuse_radius_m ** 2])
        self.route.give_up((np.array(stretch)[:, None, :] + disc[None]).reshape(-1, 2))
        self.refusals += 1
        self._refused_at_m = self.travel_m
        self._recovery_attempts = 0
        return True

    def _stalled(self, xy) -> bool:
        """The car has stayed within `stall_radius_m` of one place for `stall_s` (that place is
        where it was when it last got farther from it); the clock then starts again."""
        r = self.config.recovery
        if r.stall_s <= 0.0 or self.config.steering != "ackermann":
            return False
        if self._stall_xy is None or math.dist(xy, self._stall_xy) > r.stall_radius_m:
            self._stall_xy, self._stall_t = xy, self._clock
            return False
        if self._clock - self._stall_t < r.stall_s:
            return False
        self._stall_t = self._clock
        return True

    def _start_spin(self, pose) -> bool:
        """The diffdrive robot with no reverse leg clear: turn on the spot through `spin_rad`, to
        the chosen side or else the other, where the turn's sweep is clear and seen."""
        r = self.config.recovery
        if self.config.steering != "yaw_rate" or r.spin_rad <= 0.0:
            return False
        for side in (self._side, -self._side):
            self._side = side
            if self._sweep_clear(pose, "forward", r.look_m / 0.2):  # as the leg checks it (_recover)
                self._leg, self._leg_left = "forward", r.spin_rad
                self._last_recovery_pose = None
                return True
        return False

    def _route_bearing(self, pose) -> Optional[float]:
        """Bearing (rad, body frame) of the route's point `face_look_m` ahead; None without a route
        (or while the plan aims at the goal itself)."""
        if self.route is None or self.target is None or self.target is self.goal:
            return None
        point = self.route.along(pose, self.config.recovery.face_look_m)
        if point is None:
            return None
        ahead = to_child(point[None], pose)[0]
        return math.atan2(ahead[1], ahead[0])

    def _start_facing_route(self, pose) -> bool:
        """Blocked, or with the route behind (`_route_behind`) and no way by the car's arcs, and
        the route's point `face_look_m` ahead more than `face_route_rad` off the heading: turn to
        face it, then plan again. The paths fan out from the heading, so a gap off to the side that
        no path reaches is straight ahead once the vehicle faces the way the route goes into it (a
        corridor's sharp bend, a gap beside the car). The diffdrive robot turns on the spot; the car
        starts a K-turn (`_next_facing_leg`)."""
        r = self.config.recovery
        bearing = self._route_bearing(pose)
        if bearing is None or abs(bearing) <= r.face_route_rad:
            return False
        self._side = 1.0 if bearing > 0 else -1.0
        if self.config.steering == "ackermann":
            if r.face_legs <= 0 or self._recovery_attempts >= r.max_attempts:
                return False
            self._facing_legs = r.face_legs
            if not (self._next_facing_leg(pose, "forward") or self._next_facing_leg(pose, "reverse")):
                return False
            self._k_turn = True
            self._count_attempt()  # a K-turn moves the car: one of the bounded attempts
            return True
        if not self._sweep_clear(pose, "forward", r.look_m / 0.2):  # as the leg checks it (_recover)
            return False
        self._leg, self._leg_left = "forward", abs(bearing)
        self._last_recovery_pose = None
        # not one of the bounded attempts: it stays on its spot and turns no farther than the bearing
        # (BARN world 138: after its 3 attempts the Jackal stood blocked, 0.5 rad off a 0.7 m gap)
        self.recoveries += 1
        return True

    def _next_facing_leg(self, pose, leg: str) -> bool:
        """The car's K-turn: start `leg` at full lock, "forward" toward `_side` or "reverse" with the
        nose swinging toward it, if its first stretch is clear and seen and legs are left."""
        r = self.config.recovery
        if self._facing_legs <= 0:
            return False
        if leg == "reverse":
            self._recovery_turn = -self._side * r.forward_steer_rad
            if not self.rear_clear(pose):
                return False
        elif not self._sweep_clear(pose, "forward", r.look_m):
            return False
        self._leg, self._leg_left = leg, r.face_leg_m
        self._facing_legs -= 1
        self._last_recovery_pose = None
        return True

    def _recover(self, pose, replanned: bool = False) -> NavCommand:
        """One tick of the three-point turn: reverse with the nose swinging toward the freer side,
        then forward at full lock toward it (the diffdrive robot: turn on the spot), each leg while
        its next stretch is clear; then plan again from the next scan."""
        r = self.config.recovery
        spin = self.config.steering == "yaw_rate"
        if self._last_recovery_pose is not None:
            last = self._last_recovery_pose
            if self._leg == "forward" and spin:
                self._leg_left -= abs(wrap_angle(pose[2] - last[2]))
            else:
                self._leg_left -= math.hypot(pose[0] - last[0], pose[1] - last[1])
        self._last_recovery_pose = tuple(pose[:3])
        if self._k_turn:
            return self._k_turn_tick(pose, replanned)
        if self._leg == "reverse" and (self._leg_left <= 0.0 or not self.rear_clear(pose)):
            self._leg = "forward"
            self._leg_left = r.forward_distance_m / 0.2 if spin else r.forward_distance_m
        if self._leg == "forward":
            look = r.look_m / 0.2 if spin else r.look_m
            if self._leg_left <= 0.0 or not self._sweep_clear(pose, "forward", look):
                return self._end_recovery(replanned)
        return self._leg_command(replanned)

    def _leg_command(self, replanned: bool) -> NavCommand:
        """The current recovery leg's command: back along the reverse arc, forward at full lock
        toward `_side`, or (the diffdrive robot's forward leg) a turn on the spot."""
        r = self.config.recovery
        if self.config.steering == "yaw_rate":
            if self._leg == "reverse":
                return NavCommand(-r.speed_mps, self._recovery_turn, None, replanned, self.plan, True)
            return NavCommand(0.0, self._side * r.spin_rate_radps, None, replanned, self.plan, True)
        speed, steer = (-r.speed_mps, self._recovery_turn) if self._leg == "reverse" else \
            (r.speed_mps, self._side * r.forward_steer_rad)
        # the car stands while its steering swings to the leg's angle: the leg's sweep was checked
        # at that angle (full lock to full lock takes 0.4 s, 6 cm of another arc at 0.15 m/s)
        if not self._steered(steer):
            speed = 0.0
        return NavCommand(speed, steer, None, replanned, self.plan, True)

    def _steered(self, steer: float) -> bool:
        """The car's steering is within `STEER_TOL_RAD` of `steer`: its wheels may roll."""
        return abs(self._steering - steer) <= STEER_TOL_RAD

    def _k_turn_tick(self, pose, replanned: bool) -> NavCommand:
        """One tick of the car's K-turn toward the route: done when the route's point lies within
        `face_route_rad` of the heading; a leg that ends (its length driven, or its next stretch not
        clear) starts the other one, and when that cannot start the turn ends where it is."""
        r = self.config.recovery
        bearing = self._route_bearing(pose)
        if bearing is None or abs(bearing) <= r.face_route_rad:
            return self._end_recovery(replanned)
        if self._leg == "reverse":
            over = self._leg_left <= 0.0 or not self.rear_clear(pose)
        else:
            over = self._leg_left <= 0.0 or not self._sweep_clear(pose, "forward", r.look_m)
        if over and not self._next_facing_leg(pose, "forward" if self._leg == "reverse" else "reverse"):
            return self._end_recovery(replanned)
        return self._leg_command(replanned)

    def _end_recovery(self, replanned: bool) -> NavCommand:
        self._leg, self._k_turn = None, False
        self._last_recovery_pose = None
        self.plan = None  # replan at the next scan
        self.tracker.reset()
        return NavCommand(0.0, 0.0, "recovery_done", replanned)


def _depth_inside(u, v, rear: float, front: float, half: float):
    """How far points (u, v) (body frame) lie inside the rectangle [rear, front] x [-half, half]:
    the least distance to its sides, >= 0 inside (its edge included), < 0 outside."""
    return np.minimum(np.minimum(u - rear, front - u), half - np.abs(v))


def _polyline_length(xy: np.ndarray) -> float:
    """The length of a polyline [K, 2] (0 for one point)."""
    return float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))


@functools.lru_cache(maxsize=8)
def _rectangle_outline(rear: float, front: float, half: float, step: float) -> np.ndarray:
    """Points at most `step` apart around the rectangle [rear, front] x [-half, half] (read-only:
    cached, the recovery asks for the same one every tick)."""
    nu = max(int(math.ceil((front - rear) / step)), 1) + 1
    nv = max(int(math.ceil(2.0 * half / step)), 1) + 1
    u, v = np.linspace(rear, front, nu), np.linspace(-half, half, nv)
    outline = np.concatenate([np.stack([u, np.full(nu, -half)], 1), np.stack([u, np.full(nu, half)], 1),
                              np.stack([np.full(nv, rear), v], 1), np.stack([np.full(nv, front), v], 1)])
    outline.flags.writeable = False
    return outline
