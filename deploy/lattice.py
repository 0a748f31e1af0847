"""A short search over the arcs a car can steer, along the route: where the grid's paths cannot go.

Beyond the paper. The planner's paths fan out from the heading and bend gently: a way through a
gap with a sharp bend just past it, or a gap off to the side, is in none of them, although the
JetRacer turns at a 0.21 m radius. `search` finds such a way the way a Hybrid A* does, over
motion primitives: arcs `step_m` long at a few steering angles, forward and back, from the car's
pose (the origin, heading +x), among obstacle points, toward a route (a polyline ahead of the car,
from the route map). A node's cost is the length driven (backing up costs more, a change of
direction or of steering a little more); its estimate of the rest is the distance to go along the
route: the least, over the route's points, of the straight distance to the point plus the route's
length beyond it. A way turns through at most `max_turn_rad` in all. The search ends at the first
node `progress_m` along (or the route's end), else, after `max_expansions`, at the node that got
farthest. Collisions are judged on a raster of the points dilated by a chain of discs that covers
the body rectangle and its margin (conservative: the caller checks the chosen trajectory against
the rectangle itself). numpy only, Python 3.8.
"""
import functools
import heapq
import math
from dataclasses import dataclass
from typing import NamedTuple, Optional

import numpy as np

from .route import dilate

# 1 cm: the raster blocks a place up to two cell diagonals farther than the discs' radius from a
# point (2.8 cm here). At 2 cm (5.7 cm) a way could need a gap 0.36 m wide for the JetRacer's 0.23 m
# (its 0.17 m with the 3 cm kept each side); in clutter 17001 the car went to and fro in a pocket
# before a 0.35 m gap until the run was stuck, and now leaves it (docs/planner.md)
RASTER_M = 0.01


@dataclass(frozen=True)
class LatticeConfig:
    wheelbase_m: float
    max_steer_rad: float
    rear_x_m: float  # the body rectangle in the body frame (x forward from the rear axle)
    front_x_m: float
    half_width_m: float  # with the clearance kept from every point
    steers: int = 5  # steering levels from full lock left to right
    step_m: float = 0.15  # one primitive's arc length
    progress_m: float = 1.2  # how far along the route the search aims
    max_expansions: int = 400
    cell_m: float = 0.05  # a node per cell and heading bin
    heading_bins: int = 24
    steer_change_cost_m: float = 0.02  # per radian of steering changed between primitives
    # backing up: the same arcs driven backwards, each metre costing `reverse_cost` metres, and a
    # change of direction `switch_cost_m` (out of a dead end the route turned back from, a K-turn)
    reverse: bool = True
    reverse_cost: float = 2.0
    switch_cost_m: float = 0.3
    # a way turns through at most this in all (rad): one that loops round gains along the route at
    # its end, but not by driving (the K-turn faces the route where that is what is needed)
    max_turn_rad: float = math.pi
    # the steering moves at this rate (rad/s; 0: at once) while the car drives at `speed_mps`: each
    # primitive starts from the steering the one before it ended with (a change of direction waits
    # for the steering, standing)
    steer_rate_radps: float = 0.0
    speed_mps: float = 0.15

    def __post_init__(self):
        if self.steers < 2 or self.step_m <= 0.0 or self.progress_m <= 0.0 or self.max_expansions < 1:
            raise ValueError("lattice: steers >= 2, step_m > 0, progress_m > 0, max_expansions >= 1")


class LatticePath(NamedTuple):
    steers: np.ndarray  # [n] the steering angle of each primitive, in order
    directions: np.ndarray  # [n] +1 forward, -1 backing up
    poses: np.ndarray  # [m, 3] the trajectory's poses, 0.03 m or less apart, the start first
    progress_m: float  # how far along the route its end got


@functools.lru_cache(maxsize=8)
def _primitives(config: LatticeConfig):
    """(steers [A], directions [A] (+1 forward, -1 back), poses [A, A, k, 3]): primitive a from the
    origin after primitive p, k poses to its end, as the bicycle model drives it with the steering
    moving from p's angle to a's at `steer_rate_radps` (read-only: cached)."""
    angles = np.linspace(config.max_steer_rad, -config.max_steer_rad, config.steers)
    directions = np.repeat([1.0, -1.0] if config.reverse else [1.0], len(angles))
    steers = np.tile(angles, len(directions) // len(angles))
    k = max(int(math.ceil(config.step_m / 0.03)), 1)
    sub = 8  # integration steps per pose, the steering constant within each
    ds = config.step_m / (sub * k)
    poses = np.zeros((len(steers), len(steers), k, 3))
    for p in range(len(steers)):
        for a in range(len(steers)):
            ramp = config.steer_rate_radps > 0.0 and directions[p] == directions[a]
            steer, x, y, theta = (steers[p] if ramp else steers[a]), 0.0, 0.0, 0.0
            for i in range(sub * k):
                if ramp:  # the angle in the middle of this step
                    reach = config.steer_rate_radps * (i + 0.5) * ds / config.speed_mps
                    steer = steers[p] + max(min(steers[a] - steers[p], reach), -reach)
                step = directions[a] * ds
                curvature = math.tan(steer) / config.wheelbase_m
                turn = curvature * step
                if abs(curvature) < 1e-9:
                    x, y = x + step * math.cos(theta), y + step * math.sin(theta)
                else:  # the arc exactly
                    x += (math.sin(theta + turn) - math.sin(theta)) / curvature
                    y -= (math.cos(theta + turn) - math.cos(theta)) / curvature
                theta += turn
                if (i + 1) % sub == 0:
                    poses[p, a, (i + 1) // sub - 1] = (x, y, theta)
    steers.flags.writeable = directions.flags.writeable = poses.flags.writeable = False
    return steers, directions, poses


def _discs(config: LatticeConfig):
    """(centres x [n] along the body axis, radius): n discs whose union covers the rectangle."""
    length = config.front_x_m - config.rear_x_m
    n = max(int(math.ceil(length / (2.0 * config.half_width_m))) + 1, 2)
    a = length / (2.0 * n)  # each disc covers a stretch 2a long of the rectangle
    centres = config.rear_x_m + a * (2.0 * np.arange(n) + 1.0)
    return centres, math.hypot(a, config.half_width_m)


class _Raster:
    """Cells within `radius` of a point, on a square of half side `extent` round the origin."""

    def __init__(self, points: np.ndarray, radius: float, extent: float):
        self.n = int(math.ceil(2.0 * extent / RASTER_M))
        self.extent = extent
        ij = np.floor((points + extent) / RASTER_M).astype(np.int64)
        i, j = ij[:, 0], ij[:, 1]
        inside = (i >= 0) & (j >= 0) & (i < self.n) & (j < self.n)
        cells = np.zeros((self.n, self.n), dtype=bool)
        cells[i[inside], j[inside]] = True
        # a cell is blocked when some place in it may lie within `radius` of a point somewhere in
        # the point's cell: their centres within radius plus two half diagonals
        self.blocked = dilate(cells, radius / RASTER_M + math.sqrt(2.0))

    def hits(self, xy: np.ndarray) -> np.ndarray:
        """Whether each point [..., 2] lies on a blocked cell (off the raster counts as blocked)."""
        ij = np.floor((xy + self.extent) / RASTER_M).astype(np.int64)
        i, j = ij[..., 0], ij[..., 1]
        inside = (i >= 0) & (j >= 0) & (i < self.n) & (j < self.n)
        out = np.ones(i.shape, dtype=bool)
        out[inside] = self.blocked[i[inside], j[inside]]
        return out


def search(points: np.ndarray, way: np.ndarray, config: LatticeConfig, steer: float = 0.0,
           direction: float = 1.0) -> Optional[LatticePath]:
    """The best trajectory of primitives from the origin (heading +x, the steering at `steer`, last
    driven in `direction`) along `way` [K, 2] (the route ahead, points about 0.1 m apart, the
    car's own position first) that keeps every disc of the body clear of `points` [N, 2]; None when
    no primitive from the start is clear or none gets along the route at all. All in the car's body
    frame."""
    way = np.asarray(way, dtype=np.float64).reshape(-1, 2)
    if len(way) < 2:
        return None
    run = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(way, axis=0).T))])
    beyond = run[-1] - run  # the route's length past each of its points
    wx, wy = way[:, 0], way[:, 1]

    def to_go(x: np.ndarray, y: np.ndarray) -> np.ndarray:  # [P] distance to go along the route
        return (np.hypot(x[:, None] - wx[None], y[:, None] - wy[None]) + beyond[None]).min(axis=1)

    steers, directions, table = _primitives(config)
    turn_of = np.abs(table[:, :, -1, 2])  # [A, A] each primitive's turn, after each one
    # the start as if after the primitive of that direction whose steering is nearest
    same = np.flatnonzero(directions == (1.0 if direction >= 0 else -1.0))
    same = same if len(same) else np.arange(len(steers))
    start_action = int(same[np.argmin(np.abs(steers[same] - steer))])
    centres, radius = _discs(config)
    extent = run[-1] + config.step_m + float(np.max(np.abs([config.rear_x_m, config.front_x_m]))) + radius
    raster = _Raster(np.asarray(points, dtype=np.float64).reshape(-1, 2), radius, extent)
    start_to_go = float(to_go(np.zeros(1), np.zeros(1))[0])
    aim = max(start_to_go - config.progress_m, 0.0)
    # nodes: pose, parent, primitive, turn so far; the frontier holds (cost + to go, cost, node)
    poses, parents, actions, turns = [(0.0, 0.0, 0.0)], [-1], [start_action], [0.0]
    frontier = [(start_to_go, 0.0, 0)]
    seen = set()
    best, best_to_go = -1, start_to_go
    bins = config.heading_bins / (2.0 * math.pi)
    expansions = 0
    while frontier and expansions < config.max_expansions:
        _, cost, node = heapq.heappop(frontier)
        x, y, th = poses[node]
        key = (round(x / config.cell_m), round(y / config.cell_m), int(round(th * bins)) % config.heading_bins)
        if key in seen:
            continue
        seen.add(key)
        expansions += 1
        c, s = math.cos(th), math.sin(th)
        prims = table[actions[node]]
        px = x + c * prims[..., 0] - s * prims[..., 1]  # [A, k] every primitive's poses from here
        py = y + s * prims[..., 0] + c * prims[..., 1]
        pt = th + prims[..., 2]
        cx = px[..., None] + np.cos(pt)[..., None] * centres  # [A, k, discs]
        cy = py[..., None] + np.sin(pt)[..., None] * centres
        allowed = turns[node] + turn_of[actions[node]] <= config.max_turn_rad + 1e-9
        clear = allowed & ~raster.hits(np.stack([cx, cy], axis=-1)).any(axis=(1, 2))
        ends = np.flatnonzero(clear)
        if len(ends) == 0:
            continue
        remaining = to_go(px[ends, -1], py[ends, -1])
        for a, left in zip(ends.tolist(), remaining.tolist()):
            step = config.step_m * (1.0 if directions[a] > 0 else config.reverse_cost)
            step += config.steer_change_cost_m * abs(steers[a] - steers[actions[node]])
            if directions[a] != directions[actions[node]]:
                step += config.switch_cost_m
            poses.append((float(px[a, -1]), float(py[a, -1]), float(pt[a, -1])))
            parents.append(node)
            actions.append(a)
            turns.append(turns[node] + float(turn_of[actions[node], a]))
            child = len(poses) - 1
            if left < best_to_go:
                best, best_to_go = child, left
            heapq.heappush(frontier, (cost + step + left, cost + step, child))
        if best_to_go <= aim:
            break
    if best < 0:
        return None
    chain = []
    node = best
    while node > 0:
        chain.append(node)
        node = parents[node]
    chain.reverse()
    trajectory = [np.zeros((1, 3))]
    for n in chain:
        x, y, th = poses[parents[n]]
        p = table[actions[parents[n]], actions[n]]
        c, s = math.cos(th), math.sin(th)
        trajectory.append(np.stack([x + c * p[:, 0] - s * p[:, 1], y + s * p[:, 0] + c * p[:, 1], th + p[:, 2]],
                                   axis=1))
    taken = [actions[n] for n in chain]
    return LatticePath(steers[taken], directions[taken], np.concatenate(trajectory), start_to_go - best_to_go)
