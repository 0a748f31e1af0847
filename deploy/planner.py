"""Algorithm 1 of the paper on the vehicle: scan in, planned B-spline path out.

From the points of a scan and the goal, both in the planning frame (body frame, x forward, y
left, centred on the LiDAR), build the grid. If nothing is observed (no point in the field of view
within range, the inner radius included), head straight for the goal, unless that line passes a
point beside the car (beyond the paper, also with something in view for a goal within
`direct_near_goal_m` nearly straight ahead whose line is free). Otherwise take the actor whose
normalized target is nearest the goal direction and its argmax path; if that path collides,
switch to the fallback target: the actor path with the least curvature-plus-collision cost among
the five. Beyond the paper: when all five collide, fall back to the exact planner; when no path
is free over its whole length, take the best one free over its first two B-spline spans, else over
its first (`partial`: the car replans long before the rest); and when even that fails, say so
(`ok` False: the car stops). Also beyond the paper: the temporary target persists across replans
on its side of the normalized target until the normalized target's path is free again; collisions
are judged against the scan's points with the vehicle's body swept along each path (smartbsp.swept),
the cells being only what the actors see; and paths tighter than the car can turn count as
colliding. On grids the swept table does not cover (any but the paper's 5 x 5) the cells decide,
inflated, with the near-field check: points ahead closer than the inner radius plus the car's half
width are too near for the cells, so a path that passes within that clearance of one collides.
docs/planner.md gives the rules and their limits.

All actors (one per sector: five on the paper's grid) run in one onnxruntime call per cycle.
Without actors the planner is the exact planner alone (`--planner exact`). Any grid size works: the
paths of a grid are a PathSet where they can be enumerated (5 x 5: 625), else a SpanPaths whose
exact planner is a dynamic programme (smartbsp.spans); paths are named by their rows either way.
Points inside the stop zone (the inner radius, over the vehicle's width plus a margin, ahead of the
car) raise `safety_stop`: the caller stops the car.
"""
import logging
import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from smartbsp import bspline
from smartbsp.cost import CostWeights
from smartbsp.grid import GridSpec, cell_codes, grid_of_counts
from smartbsp.paths import PathSet, default_samples, probs_to_choices
from smartbsp.spans import paths_for
from smartbsp.swept import BodyFootprint, SweptTable, line_blocks, swept_table_for
from smartbsp.vehicle import JETRACER

# Drivable paths keep this fraction of an Ackermann car's 1 / minimum turning radius: room for the
# steering rate limit and the tracker's lag
CURVATURE_MARGIN = 0.9
# The JetRacer's body for paths planned from its LiDAR (docs/planner.md, "Point-exact collisions")
JETRACER_BODY = BodyFootprint.of_vehicle(JETRACER, JETRACER.lidar_mount_x_m)

log = logging.getLogger(__name__)

# direct: nothing observed; actor: the nearest actor's path; fallback_target: another actor's path;
# exact_fallback: all five collided, the exact planner found a free path; exact: the exact planner
# alone (no actors); partial: no path free over its whole length, the best one free over its first
# two spans, else its first (point-exact collisions only); blocked: no free path at all.
SOURCES = ("direct", "actor", "fallback_target", "exact_fallback", "exact", "partial", "blocked")


@dataclass(frozen=True)
class PlannerConfig:
    spec: GridSpec = GridSpec()
    weights: CostWeights = CostWeights()
    samples: Optional[int] = None  # samples per path; None: smartbsp.paths.default_samples (101 on 5 rings)
    # Point-exact collisions: a path collides when a scan point lies within the body's margin of the
    # body swept along it (smartbsp.swept; the paper's 5 x 5 grid). None, or another grid: the cells decide
    body: Optional[BodyFootprint] = JETRACER_BODY
    # Cell collisions: a path collides when a sample lies within this many metres of an occupied
    # cell, a car's width of margin the cells alone do not give
    inflation: float = 0.05
    stop_zone_length_m: float = -1.0  # ahead of the LiDAR; < 0 means the grid's inner radius
    stop_zone_half_width_m: float = JETRACER.width_m / 2.0 + 0.03
    exact_fallback: bool = True
    # With no path free over its whole length, take the best one whose first two B-spline spans (of
    # three) are free, else whose first is ("partial"): the car drives a tenth of it before it
    # replans, and a wide body (the Jackal) otherwise stood blocked by posts 2.5 m away with 2 m free
    # ahead. Swept mode only.
    partial_paths: bool = True
    # With something in view, head straight for a goal at most this far and within half a sector of
    # straight ahead when the body driven along the line to it is free (point-exact collisions only;
    # 0: off). Every grid path runs on to the last ring, so a goal before a wall (a corridor's dead
    # end) left every path colliding and the car stopped a metre short. Less than the route's 1.5 m
    # look-ahead (deploy.route), at which the navigator gives a route point's bearing, so its
    # waypoints do not count as such a goal.
    direct_near_goal_m: float = 1.25
    # Drivable paths: a path whose curvature exceeds this anywhere (1/m; 0: no limit) counts as colliding.
    # Default: the JetRacer's 1 / minimum turning radius with a 10% margin (docs/planner.md)
    max_curvature: float = CURVATURE_MARGIN / JETRACER.min_turning_radius_m
    # Cell collisions only: points ahead of the LiDAR closer than the inner radius plus this are too
    # near for the grid's cells to judge: a path that passes within this distance of one collides (<= 0: off).
    near_clearance_m: float = JETRACER.width_m / 2.0 + 0.03

    @property
    def path_samples(self) -> int:
        return default_samples(self.spec) if self.samples is None else self.samples

    @property
    def stop_length(self) -> float:
        return self.spec.inner_radius if self.stop_zone_length_m < 0 else self.stop_zone_length_m


@dataclass(frozen=True)
class Plan:
    """One planning cycle's result. `ok` False means no free path was found: stop the car."""

    ok: bool
    source: str  # one of SOURCES
    # the actor nearest the goal (Planner.nearest_actor_to; -1 for a direct path); logged as "actor"
    nearest_actor: int
    # the actor (the target) whose path was taken (-1 for a direct path); logged as "target_sector"
    chosen_actor: int
    control_points: np.ndarray  # [R+1, 2] (6 on the paper's grid)
    path: np.ndarray  # [samples, 2] planning frame
    cost: dict  # dist, curv, obs, total
    grid: np.ndarray  # [S, R] float32
    safety_stop: bool = False
    # [S, samples, 2] planning frame: the path each actor chose this cycle (for RViz and logs); None
    # when no actor ran (exact planner, direct path, or no path could be free)
    candidates: Optional[np.ndarray] = None


@dataclass
class PlannerStats:
    cycles: int = 0
    safety_stops: int = 0
    by_source: dict = field(default_factory=lambda: {s: 0 for s in SOURCES})

    @property
    def fallbacks(self) -> int:
        return self.by_source["fallback_target"] + self.by_source["exact_fallback"]


NEAR_RASTER_M = 0.02
_ONES2 = np.ones(2)


def _raster_shape(radius: float):
    n = int(math.ceil(radius / NEAR_RASTER_M))
    return n, 2 * n  # x in [0, radius], y in [-radius, radius]


def _raster_index(points: np.ndarray, radius: float) -> np.ndarray:
    """Flat raster cells of the points ahead (x >= 0) within `radius` (repeats kept: they are
    harmless to a lookup and cheaper than `np.unique`); the other points are not near."""
    nx, ny = _raster_shape(radius)
    x, y = points[:, 0], points[:, 1]
    points = points[(x >= 0.0) & (x * x + y * y <= radius * radius)]  # NaN compares False: dropped
    # the filter keeps 0 <= x <= radius and |y| <= radius: both indices are >= 0
    ix = np.minimum((points[:, 0] * (1.0 / NEAR_RASTER_M)).astype(np.int64), nx - 1)
    iy = np.minimum(((points[:, 1] + radius) * (1.0 / NEAR_RASTER_M)).astype(np.int64), ny - 1)
    return ix * ny + iy


def _near_table(paths: np.ndarray, radius: float, clearance: float) -> np.ndarray:
    """[cells, P] whether a point anywhere in a raster cell could lie within `clearance` of a
    sample of each path [P, S, 2] (or each unit of a SpanPaths: `unit_points`): the cell centre
    within clearance plus its half-diagonal.
    Cells are rows, so a cycle's lookup gathers a few contiguous rows."""
    nx, ny = _raster_shape(radius)
    if clearance <= 0.0:
        return np.zeros((nx * ny, len(paths)), dtype=bool)
    cx = (np.arange(nx) + 0.5) * NEAR_RASTER_M
    cy = (np.arange(ny) + 0.5) * NEAR_RASTER_M - radius
    centres = np.stack(np.meshgrid(cx, cy, indexing="ij"), axis=-1).reshape(-1, 2)
    reach = clearance + NEAR_RASTER_M * math.sqrt(0.5)
    close = np.hypot(paths[..., 0], paths[..., 1]) <= radius + reach  # [P, S]
    owner, which = np.nonzero(close)
    # the B-spline's local support makes many paths share their first samples: score each once
    unique, inverse = np.unique(np.round(paths[owner, which], 12), axis=0, return_inverse=True)
    hit = (((unique[:, None, :] - centres[None, :, :]) ** 2).sum(axis=-1) <= reach * reach)[inverse.reshape(-1)]
    table = np.zeros((nx * ny, len(paths)), dtype=bool)
    bounds = np.searchsorted(owner, np.arange(len(paths) + 1))
    for i in range(len(paths)):
        table[:, i] = hit[bounds[i]:bounds[i + 1]].any(axis=0)
    table.setflags(write=False)
    return table


_NEAR_TABLES = {}


def near_table_for(paths, radius: float, clearance: float) -> np.ndarray:
    """`_near_table` of a PathSet's paths (a SpanPaths' units), computed once per geometry in a process."""
    key = (type(paths).__name__, paths.spec, paths.samples, radius, clearance)
    if key not in _NEAR_TABLES:
        _NEAR_TABLES[key] = _near_table(paths.unit_points(), radius, clearance)
    return _NEAR_TABLES[key]




class Planner:
    """Algorithm 1. `actors` has `probs(grids [N,S,R]) -> [N, S actors, S, R]`; None: exact planner only."""

    def __init__(self, actors=None, config: PlannerConfig = PlannerConfig()):
        self.actors = actors
        self.config = config
        spec = config.spec
        actors_spec = getattr(actors, "spec", spec)
        if actors_spec.shape != spec.shape:
            raise ValueError(f"actors for a {actors_spec.sectors}x{actors_spec.rings} grid cannot plan on the "
                             f"configured {spec.sectors}x{spec.rings} grid")
        # point-exact collisions where the swept table covers the grid, else the (inflated) cells
        swept = config.body is not None and spec.shape == (5, 5)
        if config.body is not None and not swept:
            log.info("the %d x %d grid: collisions judged on the cells (point-exact needs the paper's 5 x 5)",
                     *spec.shape)
        self.paths = paths_for(spec, config.weights, config.path_samples, 0.0 if swept else config.inflation)
        self._swept: Optional[SweptTable] = swept_table_for(self.paths, config.body) if swept else None
        self.stats = PlannerStats()
        # Algorithm 1's temporary target while the normalized one is blocked
        self.temporary_target: Optional[int] = None
        self._side = 0  # its side of the normalized target: -1 lower rows (left), +1 higher rows (right), 0 none
        self.undrivable = self._undrivable_paths(config)  # [P] paths that count as colliding, or None
        # the direct path: evenly spaced control points on the segment to the goal
        n_control = spec.rings + 1
        self._line_ctrl = np.linspace(0.0, 1.0, n_control)
        self._line_path = bspline.sampling_matrices(config.path_samples, n_control)[1] @ self._line_ctrl
        self._max_reach = float(config.spec.ring_centers[-1])
        # the geometry a cycle reads, kept as plain numbers (GridSpec computes them on each access)
        self._half_fov, self._sector_width = spec.half_fov_rad, spec.sector_width_rad
        self._inner_code, self._outside_code = spec.inner_code, spec.outside_code
        # cell collisions: points ahead closer than this are "near", checked against the paths themselves
        near_on = self._swept is None and config.near_clearance_m > 0
        self._near_radius = spec.inner_radius + config.near_clearance_m if near_on else -1.0
        self._near_table = near_table_for(self.paths, self._near_radius, config.near_clearance_m) if near_on else None
        # every point the stop zone or the near-field check can concern lies ahead within this
        self._close_radius = max(self._near_radius, math.hypot(config.stop_length, config.stop_zone_half_width_m))
        # no path is free when a cell that every path crosses (ring 0 straight ahead) is occupied;
        # the exact planner would then return each target's least-cost colliding path
        self._on_every_path = self.paths.on_every_path()
        self._free_grid = np.ones((1,) + spec.shape, dtype=np.float32)
        self._blocked_path = [best.choices[0] for best in self.paths.optimal_all(self._free_grid, range(spec.sectors))]
        # every point the cycle looks at lies within this (squared, with room for rounding)
        reach = max(spec.range_m, self._close_radius, 0.0 if self._swept is None else self._swept.radius)
        self._reach2 = (reach * (1.0 + 1e-6)) ** 2

    def _undrivable_paths(self, config: PlannerConfig) -> Optional[np.ndarray]:
        """[P] the enumerated paths whose curvature exceeds `max_curvature` somewhere; None for no
        limit, for a geometry too tight for it (some target left without a drivable path: the limit
        is then off, with a warning) and for grids planned by spans (docs/planner.md)."""
        if config.max_curvature <= 0.0:
            return None
        if not isinstance(self.paths, PathSet):
            log.info("max_curvature is not applied on the %d x %d grid (its paths are not enumerated)",
                     *config.spec.shape)
            return None
        over = np.abs(self.paths.curvature).max(axis=1) > config.max_curvature
        reachable = (self.paths.dist_cost[:, ~over] <= 1e-9).any(axis=1)
        if not reachable.all():
            log.warning("max_curvature %.2f 1/m: the grid (fov %g deg, range %g m) leaves targets %s without a "
                        "drivable path; the limit is off for this grid", config.max_curvature, config.spec.fov_deg,
                        config.spec.range_m, np.flatnonzero(~reachable).tolist())
            return None
        return over

    def nearest_actor_to(self, goal_body) -> int:
        """The actor whose normalized target is nearest the goal's direction (clamped to the fov)."""
        half = self._half_fov
        bearing = min(max(math.atan2(goal_body[1], goal_body[0]), -half), half)
        # sector k's centre is at half - (k + 0.5) * width: round to the nearest, the lower k on a tie
        k = math.ceil((half - bearing) / self._sector_width - 1.0)
        return min(max(k, 0), self.config.spec.sectors - 1)

    def _direct(self, goal_body, grid, safety_stop) -> Plan:
        gx, gy = float(goal_body[0]), float(goal_body[1])
        dist = math.hypot(gx, gy)
        reach = min(dist, self._max_reach) if dist > 1e-9 else 0.0
        end = (reach * gx / dist, reach * gy / dist) if dist > 1e-9 else (0.0, 0.0)
        ctrl = np.outer(self._line_ctrl, end)
        path = np.outer(self._line_path, end)  # evenly spaced on a line: a line
        cost = {"dist": max(dist - reach, 0.0), "curv": 0.0, "obs": 0.0}
        cost["total"] = self.config.weights.dist * cost["dist"]
        return Plan(True, "direct", -1, -1, ctrl, path, cost, grid, safety_stop)

    def _plan_from(self, source, nearest, target, choices, collides, grid, safety_stop, candidates=None) -> Plan:
        w = self.config.weights
        dist = float(self.paths.dist_cost_of(choices, target))
        curv = float(self.paths.curv_cost_of(choices))
        obs = float(collides)
        cost = {"dist": dist, "curv": curv, "obs": obs, "total": w.dist * dist + w.curv * curv + w.obs * obs}
        ctrl, path = self.paths.path(choices)
        return Plan(source != "blocked", source, nearest, target, ctrl, path, cost, grid, safety_stop, candidates)

    def _within_reach(self, points):
        """(points, radii) of the points [N, 2] within the cycle's reach (NaN compares False, so
        non-finite points drop out here)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        r2 = (points * points) @ _ONES2
        within = r2 <= self._reach2
        return points[within], np.sqrt(r2[within])

    def plan(self, points_body, goal_body, remembered=None) -> Plan:
        """Plan one cycle from scan points [N, 2] and the goal (x, y), both in the planning frame.

        `remembered` [M, 2], optional: points of earlier scans in the planning frame (the navigator's
        memory). They count for the stop zone and the collisions, not for the grid: the actors see
        the current scan."""
        cfg = self.config
        # only points within reach concern the grid, the stop zone and the collisions: the cycle's
        # work is on those
        points, r = self._within_reach(points_body)
        outside = self._outside_code
        counts = np.bincount(cell_codes(r, np.arctan2(points[:, 1], points[:, 0]), cfg.spec), minlength=outside + 1)
        grid = grid_of_counts(counts[:self._inner_code], cfg.spec)
        # any point in the field of view within range, the inner radius included, is observed: a
        # point with a code other than `outside`
        observed = bool(counts[outside] < len(points))
        if remembered is not None and len(remembered):
            old, old_r = self._within_reach(remembered)
            points, r = np.concatenate([points, old]), np.concatenate([r, old_r])
        close = points[r <= self._close_radius]  # few points, usually none
        safety_stop, near = False, close[:0]
        if len(close):
            close = close[close[:, 0] >= 0.0]  # ahead
            safety_stop = bool(((close[:, 0] <= cfg.stop_length)
                                & (np.abs(close[:, 1]) <= cfg.stop_zone_half_width_m)).any())
            near = close[np.hypot(close[:, 0], close[:, 1]) <= self._near_radius]
        plan = None if observed and not self._goal_near(goal_body) else self._direct(goal_body, grid, safety_stop)
        if plan is None or self._direct_collides(plan, points, near):
            # something in view, or beside the car where the straight line to the goal would sweep
            plan = self._plan_grid(grid, goal_body, safety_stop, self._unit_hits(points, near))
            if not plan.ok and self._swept is not None and cfg.partial_paths:
                plan = self._partial(plan, points)
        self.stats.cycles += 1
        self.stats.safety_stops += int(safety_stop)
        self.stats.by_source[plan.source] += 1
        return plan

    def _goal_near(self, goal_body) -> bool:
        """The goal is near enough and straight enough ahead for the direct path, its line then checked."""
        gx, gy = float(goal_body[0]), float(goal_body[1])
        return (self._swept is not None and math.hypot(gx, gy) <= self.config.direct_near_goal_m
                and abs(math.atan2(gy, gx)) <= 0.5 * self.config.spec.sector_width_rad)

    def _partial(self, blocked: Plan, points: np.ndarray) -> Plan:
        """The least-cost path toward the blocked plan's target that the vehicle can drive and whose
        first two spans are free, else whose first span is, else the blocked plan itself."""
        for lookup in (self._swept.blocked_near, self._swept.blocked_first):
            hits = lookup(points)
            if self.undrivable is not None:
                hits |= self.undrivable
            if not hits.all():
                best = self.paths.best(hits[None], blocked.nearest_actor)
                return self._plan_from("partial", blocked.nearest_actor, blocked.nearest_actor, best.choices[0],
                                       True, blocked.grid, blocked.safety_stop, blocked.candidates)
        return blocked

    def _direct_collides(self, plan: Plan, points: np.ndarray, near: np.ndarray) -> bool:
        if self._swept is not None:
            return bool(line_blocks(plan.path[-1], points, self.config.body).any())
        return bool(self._passes_near(plan.path[None], near)[0])

    def _unit_hits(self, points: np.ndarray, near: np.ndarray) -> Optional[np.ndarray]:
        """[units] the paths (units of a SpanPaths) that collide beyond the cells' say, or None:
        with a swept body, every path the points block (the cells then decide nothing); with cells,
        the near-field check; either way, the undrivable paths."""
        if self._swept is not None:
            hits = self._swept.blocked(points)
        else:
            hits = self.near_collisions(near) if len(near) else None
        if self.undrivable is not None:
            hits = self.undrivable if hits is None else hits | self.undrivable
        return hits

    def near_collisions(self, near: np.ndarray) -> np.ndarray:
        """[P] whether each path (each unit of a SpanPaths) passes within the clearance of a near point [K, 2].

        Conservative by at most two raster half-diagonals (2.8 cm): near points are looked up in a
        2 cm raster whose cells each path's table marks when any point of the cell could be within
        the clearance of one of its samples, so a cycle costs a table lookup, not a distance matrix.
        """
        cells = _raster_index(near, self._near_radius)
        if len(cells) == 0:
            return np.zeros(self._near_table.shape[1], dtype=bool)
        return np.logical_or.reduce(self._near_table[cells], axis=0)

    def _passes_near(self, samples: np.ndarray, near: np.ndarray) -> np.ndarray:
        """[K] whether any of the samples [K, S, 2] of each path lies within the clearance of a point."""
        if len(near) == 0:
            return np.zeros(len(samples), dtype=bool)
        d2 = ((samples[:, :, None, :] - near[None, None, :, :]) ** 2).sum(axis=-1)
        return (d2 <= self.config.near_clearance_m ** 2).any(axis=(1, 2))

    @property
    def committed_side(self) -> int:
        """The temporary target's side as a turn: +1 left (+y), -1 right, 0 none."""
        return -self._side  # rows count from the left: a lower row is to the left

    def reset(self) -> None:
        """Forget the temporary target (a new goal or a new run)."""
        self.temporary_target = None
        self._side = 0

    def _plan_grid(self, grid, goal_body, safety_stop, hits) -> Plan:
        """Algorithm 1 with the paper's persistent temporary target (docs/planner.md): the normalized
        target's path if free; else the temporary target, kept across replans on its side of the
        normalized target until the normalized target's path is free again. `hits`: `_unit_hits`."""
        nearest = self.nearest_actor_to(goal_body)
        cells_decide = self._swept is None
        occupied = grid.reshape(-1) < 0.5 if cells_decide else None  # None: the cells decide nothing
        if ((cells_decide and (occupied & self._on_every_path).any()) or (hits is not None and hits.all())) and (
                self.actors is None or self.config.exact_fallback):
            # no path can be free: what the exact planner would find, without running it or the actors
            # (the temporary target stays: the obstacle that blocked the normalized target is still there)
            blocked = self._blocked_path[nearest]
            return self._plan_from("blocked", nearest, nearest, blocked, True, grid, safety_stop)
        candidates = None
        if self.actors is not None:
            probs = self.actors.probs(grid[None])[0]  # [S actors, S, R]
            choices = probs_to_choices(probs)  # [S actors, R-1]
            if cells_decide:
                collides = (self.paths.footprint_of(choices) & occupied).any(axis=1)
                if hits is not None:
                    collides |= self.paths.unit_hits_of(hits, choices)
            else:
                collides = self.paths.unit_hits_of(hits, choices)  # swept: hits is never None
            free = ~collides
            candidates = self.paths.points_of(choices)
            if free[nearest]:
                self.reset()
                return self._plan_from("actor", nearest, nearest, choices[nearest], False, grid, safety_stop,
                                       candidates)
            if not self._side and free.any():
                # the paper's choice of a new temporary target: the least curvature (+ collision) cost
                w = self.config.weights
                k = int(np.argmin(w.curv * self.paths.curv_cost_of(choices) + w.obs * collides))
            else:
                k = self._committed(nearest, free)
            if k is not None:
                return self._temporary(k, nearest, "fallback_target", choices[k], grid, safety_stop, candidates)
            if not self.config.exact_fallback:
                return self._plan_from("blocked", nearest, nearest, choices[nearest], True, grid, safety_stop,
                                       candidates)
        # the exact planner toward every target: a target's path is free when a free path ends on it
        source = "exact" if self.actors is None else "exact_fallback"
        extra = None if hits is None else self.paths.extra_from_hits(hits)
        sectors = self.config.spec.sectors
        best = self.paths.optimal_all(grid[None] if cells_decide else self._free_grid, range(sectors), extra)
        ends_free = np.array([not b.collides[0] and float(self.paths.dist_cost_of(b.choices[0], t)) <= 1e-9
                              for t, b in enumerate(best)])
        if not ends_free[nearest]:
            if not self._side and ends_free.any():
                # a new temporary target: the free one nearest the normalized target, the cheaper on a tie
                k = min(np.flatnonzero(ends_free), key=lambda t: (abs(t - nearest), float(best[t].cost[0])))
            else:
                k = self._committed(nearest, ends_free)
            if k is not None:
                return self._temporary(k, nearest, source, best[k].choices[0], grid, safety_stop, candidates)
        # the normalized target's path, or (no free path ends on any target) the free path nearest it;
        # no free path at all keeps the temporary target (the obstacle that blocked it is still there)
        b = best[nearest]
        collided = bool(b.collides[0])
        if not collided:
            self.reset()
        return self._plan_from("blocked" if collided else source, nearest, nearest, b.choices[0], collided, grid,
                               safety_stop, candidates)

    def _committed(self, nearest: int, free: np.ndarray) -> Optional[int]:
        """The temporary target: the free target nearest the normalized one on the committed side,
        else on the other side (the side flips only when its own is blocked); None if none is free."""
        sectors = self.config.spec.sectors
        for side in ([self._side, -self._side] if self._side else [-1, 1]):
            for k in range(nearest + side, -1 if side < 0 else sectors, side):
                if free[k]:
                    return k
        return None

    def _temporary(self, target, nearest, source, choices, grid, safety_stop, candidates) -> Plan:
        self.temporary_target = int(target)
        self._side = 1 if target > nearest else -1
        return self._plan_from(source, nearest, int(target), choices, False, grid, safety_stop, candidates)
