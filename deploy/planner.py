"""Algorithm 1 of the paper on the vehicle: scan in, planned B-spline path out.

From the points of a scan and the goal, both in the planning frame (body frame, x forward, y
left, centred on the LiDAR), build the grid. If nothing is observed (no point in the field of view
within range, the inner radius included), head straight for the goal, unless that line passes a
point beside the car.
Otherwise take the actor whose normalized target is nearest the goal direction and its argmax
path; if that path collides, switch to the fallback target: the actor path with the least
curvature-plus-collision cost among the five. Beyond the paper: when all five collide, fall back
to the exact planner, and when even that finds no free path, say so (`ok` False: the car stops).

All five actors run in one onnxruntime call per cycle. Without actors the planner is the exact
planner alone (`--planner exact`). Points inside the stop zone (the inner radius, over the
vehicle's width plus a margin, ahead of the car) raise `safety_stop`: the caller stops the car.
"""
import math
from dataclasses import dataclass, field

import numpy as np

from smartbsp import bspline
from smartbsp.cost import CostWeights
from smartbsp.grid import RINGS, SECTORS, GridSpec, bin_polar, polar
from smartbsp.paths import PathSet, choice_index, probs_to_choices
from smartbsp.vehicle import JETRACER

# direct: nothing observed; actor: the nearest actor's path; fallback_target: another actor's path;
# exact_fallback: all five collided, the exact planner found a free path; exact: the exact planner
# alone (no actors); blocked: no free path at all.
SOURCES = ("direct", "actor", "fallback_target", "exact_fallback", "exact", "blocked")


@dataclass(frozen=True)
class PlannerConfig:
    spec: GridSpec = GridSpec()
    weights: CostWeights = CostWeights()
    samples: int = 101
    inflation: float = 0.0  # collision inflation of the path, metres (e.g. half the car's width)
    stop_zone_length_m: float = -1.0  # ahead of the LiDAR; < 0 means the grid's inner radius
    stop_zone_half_width_m: float = JETRACER.width_m / 2.0 + 0.03
    exact_fallback: bool = True
    # Points ahead of the LiDAR closer than the inner radius plus this are too near for the grid's
    # cells to judge: a path that passes within this distance of one collides (<= 0: off).
    near_clearance_m: float = JETRACER.width_m / 2.0 + 0.03

    @property
    def stop_length(self) -> float:
        return self.spec.inner_radius if self.stop_zone_length_m < 0 else self.stop_zone_length_m


@dataclass(frozen=True)
class Plan:
    """One planning cycle's result. `ok` False means no free path was found: stop the car."""

    ok: bool
    source: str  # one of SOURCES
    actor: int  # the actor nearest the goal (-1 for a direct path)
    target_sector: int  # the actor whose path was taken (-1 for a direct path)
    control_points: np.ndarray  # [6, 2]
    path: np.ndarray  # [S, 2] planning frame
    cost: dict  # dist, curv, obs, total
    grid: np.ndarray  # [5, 5] float32
    safety_stop: bool = False


@dataclass
class PlannerStats:
    cycles: int = 0
    safety_stops: int = 0
    by_source: dict = field(default_factory=lambda: {s: 0 for s in SOURCES})

    @property
    def fallbacks(self) -> int:
        return self.by_source["fallback_target"] + self.by_source["exact_fallback"]


class Planner:
    """Algorithm 1. `actors` has `probs(grids [N,5,5]) -> [N, 5 actors, 5, 5]`; None: exact planner only."""

    def __init__(self, actors=None, config: PlannerConfig = PlannerConfig()):
        self.actors = actors
        self.config = config
        self.paths = PathSet(config.spec, config.weights, config.samples, config.inflation)
        self.stats = PlannerStats()
        self._u_basis = bspline.sampling_matrices(config.samples)[1]
        self._sector_angles = config.spec.sector_centers_rad
        # points ahead closer than this are "near"; leading samples of every path that can pass them
        self._near_radius = config.spec.inner_radius + config.near_clearance_m
        reach = config.spec.inner_radius + 2.0 * config.near_clearance_m
        inside = np.hypot(self.paths.points[..., 0], self.paths.points[..., 1]) <= reach
        self._near_samples = int(np.argmin(inside, axis=1).max()) if (~inside).any(axis=1).all() else config.samples

    def nearest_actor(self, goal_body) -> int:
        """The actor whose normalized target is nearest the goal's direction (clamped to the fov)."""
        half = self.config.spec.half_fov_rad
        bearing = min(max(math.atan2(goal_body[1], goal_body[0]), -half), half)
        return int(np.argmin(np.abs(self._sector_angles - bearing)))

    def _direct(self, goal_body, grid, safety_stop) -> Plan:
        gx, gy = float(goal_body[0]), float(goal_body[1])
        dist = math.hypot(gx, gy)
        reach = min(dist, float(self.config.spec.ring_centers[-1])) if dist > 1e-9 else 0.0
        direction = np.array([gx, gy]) / dist if dist > 1e-9 else np.array([1.0, 0.0])
        ctrl = np.linspace(0.0, reach, 6)[:, None] * direction[None, :]
        cost = {"dist": max(dist - reach, 0.0), "curv": 0.0, "obs": 0.0}
        cost["total"] = self.config.weights.dist * cost["dist"]
        return Plan(True, "direct", -1, -1, ctrl, bspline.evaluate(ctrl, self._u_basis), cost, grid, safety_stop)

    def _plan_from(self, source, nearest, target, index, collides, grid, safety_stop) -> Plan:
        w = self.config.weights
        dist = float(self.paths.dist_cost[target, index])
        curv = float(self.paths.curv_cost[index])
        obs = float(collides)
        cost = {"dist": dist, "curv": curv, "obs": obs, "total": w.dist * dist + w.curv * curv + w.obs * obs}
        return Plan(source != "blocked", source, nearest, target, self.paths.control_points[index],
                    self.paths.points[index], cost, grid, safety_stop)

    def plan(self, points_body, goal_body) -> Plan:
        """Plan one cycle from scan points [N, 2] and the goal (x, y), both in the planning frame."""
        points = np.asarray(points_body, dtype=np.float64).reshape(-1, 2)
        r, theta = polar(points)
        grid = bin_polar(r, theta, self.config.spec)
        x, y = points[:, 0], points[:, 1]
        with np.errstate(invalid="ignore"):  # NaN compares False: non-finite points drop out
            ahead = x >= 0.0
            # any point in the field of view within range, the inner radius included, is observed
            observed = bool(((r <= self.config.spec.range_m) & (np.abs(theta) <= self.config.spec.half_fov_rad)).any())
            safety_stop = bool((ahead & (x <= self.config.stop_length)
                                & (np.abs(y) <= self.config.stop_zone_half_width_m)).any())
            near = points[ahead & (r <= self._near_radius)] if self.config.near_clearance_m > 0 else points[:0]
        plan = None if observed else self._direct(goal_body, grid, safety_stop)
        if plan is None or self._passes_near(plan.path[None], near)[0]:
            # something in view, or beside the car where the straight line to the goal would sweep
            plan = self._plan_grid(grid, goal_body, safety_stop, near)
        self.stats.cycles += 1
        self.stats.safety_stops += int(safety_stop)
        self.stats.by_source[plan.source] += 1
        return plan

    def near_collisions(self, near: np.ndarray, index=None) -> np.ndarray:
        """[len(index)] (default all 625) whether each path passes within the clearance of a near point."""
        samples = self.paths.points[:, : self._near_samples] if index is None else \
            self.paths.points[np.asarray(index), : self._near_samples]
        return self._passes_near(samples, near)

    def _passes_near(self, samples: np.ndarray, near: np.ndarray) -> np.ndarray:
        """[K] whether any of the samples [K, S, 2] of each path lies within the clearance of a point."""
        if len(near) == 0:
            return np.zeros(len(samples), dtype=bool)
        d2 = ((samples[:, :, None, :] - near[None, None, :, :]) ** 2).sum(axis=-1)
        return (d2 <= self.config.near_clearance_m ** 2).any(axis=(1, 2))

    def _plan_grid(self, grid, goal_body, safety_stop, near) -> Plan:
        nearest = self.nearest_actor(goal_body)
        occupied = grid.reshape(SECTORS * RINGS) < 0.5
        if self.actors is not None:
            probs = self.actors.probs(grid[None])[0]  # [5 actors, 5, 5]
            index = choice_index(probs_to_choices(probs))  # [5]
            collides = (self.paths.footprint[index] & occupied).any(axis=1)
            if len(near):
                collides |= self.near_collisions(near, index)
            if not collides[nearest]:
                return self._plan_from("actor", nearest, nearest, index[nearest], False, grid, safety_stop)
            if not collides.all():
                w = self.config.weights
                score = w.curv * self.paths.curv_cost[index] + w.obs * collides
                k = int(np.argmin(score))
                return self._plan_from("fallback_target", nearest, k, index[k], False, grid, safety_stop)
            if not self.config.exact_fallback:
                return self._plan_from("blocked", nearest, nearest, index[nearest], True, grid, safety_stop)
        best = self.paths.optimal(grid[None], nearest, self.near_collisions(near)[None] if len(near) else None)
        source = "blocked" if best.collides[0] else "exact" if self.actors is None else "exact_fallback"
        return self._plan_from(source, nearest, nearest, int(best.index[0]), bool(best.collides[0]), grid, safety_stop)
