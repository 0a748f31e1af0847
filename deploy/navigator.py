"""Replanning and tracking, the part of the drive loop that the twin validates as it is.

Every time a fraction (default 10%) of the current path's length has been driven, or when there
is no usable path, the navigator plans again from the latest scan: it moves the scan into the
planning frame (the body frame shifted to the LiDAR's position, x still forward), asks the
Algorithm-1 planner for a path, puts the path in the world at the pose the scan was taken from,
and the tracker follows it. It commands a stop, and says why, whenever the planner finds no free
path, a point lies in the stop zone, or the goal is reached. The car's drive loop and the twin's
closed loop both call `Navigator.update`, so what the twin validates is what drives the car.

Recovery (beyond the paper, on by default): A2 is fixed straight ahead, so an obstacle close in
front can leave none of the 625 paths free, and standing still the car would see the same scan
for ever. After such a stop the navigator backs up slowly, turning the nose toward the goal's side
(or the freer side of the grid), for a set distance, then plans again; only while the space
behind the car is clear in the full 360-degree scan, and at most `max_attempts` times in a row
before it stays stopped. Pass the whole scan, not only the planner's field of view: the planner
bins only what lies in its grid, the recovery needs what lies behind.
"""
import math
import time
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np

from smartbsp.frames import compose, to_child, to_parent
from smartbsp.vehicle import JETRACER

from .planner import Plan, Planner


@dataclass(frozen=True)
class RecoveryConfig:
    """Backing up after a stop with no free path. Body-frame figures default to the JetRacer."""

    enabled: bool = True
    speed_mps: float = 0.15
    distance_m: float = 0.4
    turn: float = 0.3  # steering angle (rad) for the car, yaw rate (rad/s) for the diffdrive robot
    rear_x_m: float = JETRACER.body_center_x_m - JETRACER.length_m / 2.0  # the car's back, body frame
    half_width_m: float = JETRACER.width_m / 2.0 + 0.03
    rear_clearance_m: float = 0.25  # free space needed behind the back to keep reversing
    max_attempts: int = 3  # consecutive recoveries without a free path before staying stopped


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
    recovery: RecoveryConfig = RecoveryConfig()

    def __post_init__(self):
        if not 0.0 < self.arrive_fraction <= 1.0:
            raise ValueError(f"arrive_fraction must be in (0, 1], got {self.arrive_fraction}")
        if not 0.0 < self.replan_fraction <= 1.0:
            raise ValueError(f"replan_fraction must be in (0, 1], got {self.replan_fraction}")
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


# goal: reached; blocked: no free path; safety_stop: a point in the stop zone; scan_timeout: no scan
# for scan_timeout_s (a silent LiDAR); no_scan_yet: nothing planned yet (before the first scan);
# recovery_done: backed up, waiting for the next scan to plan from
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
        self._path_length = 0.0
        self._driven = 0.0
        self._last_xy: Optional[np.ndarray] = None
        self._since_scan = 0.0
        self._scan_body: Optional[np.ndarray] = None
        self._recovery_left = 0.0  # metres still to back up; 0 when not recovering
        self._recovery_turn = 0.0
        self._recovery_attempts = 0
        self.recoveries = 0
        self._last_recovery_xy: Optional[np.ndarray] = None
        self._closest_inside = math.inf  # the least distance to the goal since entering the tolerance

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

    def _replan(self, scan_points_body: np.ndarray, scan_pose: Sequence[float]) -> Plan:
        frame = self.planning_pose(scan_pose)
        points = to_child(scan_points_body, self._planning_in_body)
        goal = to_child(self.goal[None], frame)[0]
        t0 = time.perf_counter()
        plan = self.planner.plan(points, goal)
        self.plan_latencies_s.append(time.perf_counter() - t0)
        self.replans += 1
        self.plan = plan
        self.path_world = to_parent(plan.path, frame)
        self._path_length = float(np.sum(np.hypot(*np.diff(self.path_world, axis=0).T)))
        self._driven = 0.0
        self.tracker.reset()
        return plan

    def update(self, pose: Sequence[float], dt: float, scan_points_body: Optional[np.ndarray] = None,
               scan_pose: Optional[Sequence[float]] = None) -> NavCommand:
        """One control tick. `scan_points_body`: the latest scan's points in the body frame, taken
        at `scan_pose` (default: `pose`), or None when no new scan arrived since the last tick."""
        xy = np.asarray(pose[:2], dtype=np.float64)
        if self._last_xy is not None:
            self._driven += float(np.hypot(*(xy - self._last_xy)))
        self._last_xy = xy
        if self._arrived(self.distance_to_goal(pose)):
            return NavCommand(0.0, 0.0, "goal")
        replanned = False
        self._since_scan = 0.0 if scan_points_body is not None else self._since_scan + dt
        if scan_points_body is not None:
            self._scan_body = np.asarray(scan_points_body, dtype=np.float64).reshape(-1, 2)
        if self._since_scan > self.config.scan_timeout_s:
            return NavCommand(0.0, 0.0, "scan_timeout", False, self.plan)
        if scan_points_body is not None and self._recovery_left <= 0.0 and self._replan_due():
            self._replan(scan_points_body, pose if scan_pose is None else scan_pose)
            replanned = True
        if self._recovery_left > 0.0:
            return self._recover(pose)
        if self.plan is None:
            return NavCommand(0.0, 0.0, "no_scan_yet")
        if not self.plan.ok or self.plan.safety_stop:
            if self._closest_inside < math.inf:  # inside the tolerance, and as close as it can get
                return NavCommand(0.0, 0.0, "goal", replanned, self.plan)
            reason = "blocked" if not self.plan.ok else "safety_stop"
            if replanned and self._start_recovery(pose):
                return self._recover(pose, replanned)
            return NavCommand(0.0, 0.0, reason, replanned, self.plan)
        self._recovery_attempts = 0
        speed, steer = self.tracker.update(self.path_world, pose, dt)
        return NavCommand(float(speed), float(steer), None, replanned, self.plan)

    def rear_clear(self) -> bool:
        """No point of the latest scan in the box behind the car that backing up would sweep."""
        r = self.config.recovery
        if self._scan_body is None:
            return False
        x, y = self._scan_body[:, 0], self._scan_body[:, 1]
        with np.errstate(invalid="ignore"):
            behind = (x <= r.rear_x_m) & (x >= r.rear_x_m - r.rear_clearance_m) & (np.abs(y) <= r.half_width_m)
        return not bool(behind.any())

    def _start_recovery(self, pose) -> bool:
        r = self.config.recovery
        if not r.enabled or self._recovery_attempts >= r.max_attempts or not self.rear_clear():
            return False
        goal = to_child(self.goal[None], pose)[0]
        bearing = math.atan2(goal[1], goal[0])
        if abs(bearing) > math.radians(5.0):
            side = math.copysign(1.0, bearing)
        else:  # goal straight ahead: turn toward the side of the grid with more free cells
            free = self.plan.grid.sum(axis=1)
            half = len(free) // 2  # the centre row of an odd grid counts for neither side
            side = 1.0 if free[:half].sum() >= free[len(free) - half:].sum() else -1.0
        # reversing, a left steering angle turns the nose right: steer against the wanted side
        self._recovery_turn = -side * r.turn if self.config.steering == "ackermann" else side * r.turn
        self._recovery_left = r.distance_m
        self._recovery_attempts += 1
        self.recoveries += 1
        return True

    def _recover(self, pose, replanned: bool = False) -> NavCommand:
        """Back up one tick; when done, or when the space behind fills, plan again from the next scan."""
        if self._last_recovery_xy is not None:
            self._recovery_left -= float(np.hypot(*(np.asarray(pose[:2]) - self._last_recovery_xy)))
        self._last_recovery_xy = np.asarray(pose[:2], dtype=np.float64)
        if self._recovery_left <= 0.0 or not self.rear_clear():
            self._recovery_left = 0.0
            self._last_recovery_xy = None
            self.plan = None  # replan at the next scan
            self.tracker.reset()
            return NavCommand(0.0, 0.0, "recovery_done", replanned)
        return NavCommand(-self.config.recovery.speed_mps, self._recovery_turn, None, replanned, self.plan, True)
