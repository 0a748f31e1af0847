"""A route to the goal over the map of what the LiDAR has seen: where the local planner aims.

Beyond the paper. The paper's planner aims every cycle at the goal's direction; in clutter that
leads into pockets (BARN: the goal is straight ahead behind a field of posts), and after backing up
the car may face away with nothing to tell it which way round is open. The navigator therefore
keeps a coarse occupancy grid in the odometry frame (`RouteConfig.cell_m`, every scan point within
`max_range_m` marks its cell, nothing is ever cleared: the worlds are static), and every
`period_s` it searches the cheapest 8-connected route from the car to the goal (A*, unknown cells
free). Cells within the vehicle's half width (plus margin) of a marked cell cost `blocked_cost`
per step rather than being forbidden, so that a route exists even when the car stands close to an
obstacle; marked cells are forbidden; a band `soft_m` beyond costs `soft_cost`, which keeps the
route in the middle of gaps and off narrow ones where there is a wider way; the cells up to
`behind_m` behind a point along its beam cost `behind_cost` (an obstacle has depth); the cells the
vehicle has driven over (`cover`) cost `covered_cost`, so that the route takes new ground before
going back the way it came; the cells of a way the navigator gave up (`give_up`) cost
`given_up_cost`; none of these is ever forbidden. The planner is then given the point `lookahead_m`
along the route instead of the goal. The goal itself still decides arrival. On the car the search
runs in a thread of its own (`background`), so that the drive loop never waits for it.
docs/planner.md, "Route", has the rule and its limits (odometry drift smears the map; a moved
obstacle stays marked).
"""
import heapq
import math
import threading
from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

import numpy as np

from smartbsp.frames import within


@dataclass(frozen=True)
class RouteConfig:
    enabled: bool = True
    cell_m: float = 0.1
    # the map covers the start and the goal with this much around them, or with this fraction of
    # their distance if that is more: a wall across the way, as long as the trip, can be rounded
    margin_m: float = 4.0
    margin_fraction: float = 0.6
    max_cells: int = 60_000  # bound on the map and the search (a far goal gets coarser cells)
    max_range_m: float = 6.0  # scan points farther from the LiDAR are not mapped
    clearance_m: float = 0.14  # the vehicle's half width plus a margin (deploy.stack sets it per vehicle)
    soft_m: float = 0.3
    # a gap narrower than about 0.9 m is all soft band: at 3 the route went through gaps where the
    # JetRacer could not turn, and the car backed out of the pockets behind them for longer than the
    # run's stuck rule allows (clutter 19011, 27017); docs/planner.md, "Route"
    soft_cost: float = 20.0
    # a lane this near an obstacle is narrower than the vehicle with its margins: at 25 the route
    # went through 0.25 m gaps between boxes that the JetRacer (0.17 m wide, 3 cm kept each side)
    # could not pass, rather than round the arena's side wall (clutter 9016: stuck before such a
    # gap; now round the wall, reached); docs/planner.md, "Route"
    blocked_cost: float = 300.0
    given_up_cost: float = 100.0  # a cell of a way the navigator gave up (`give_up`): costly, never forbidden
    # the cells up to this far behind each point, seen from the LiDAR, cost `behind_cost` (never
    # forbidden): an obstacle has depth, and the unseen inside of two boxes that touch is no way
    behind_m: float = 0.2
    behind_cost: float = 25.0
    # the cells within `covered_radius_m` of where the vehicle has been cost this much: out of a dead
    # end the route takes a way on new ground before the way it came in by
    covered_cost: float = 3.0
    covered_radius_m: float = 0.2
    lookahead_m: float = 1.5
    period_s: float = 0.5
    # bound on one search's work (cells taken from the queue); past it, the route to the cell
    # nearest the goal so far. More than a map has cells (`max_cells` and its edge rows; its sides
    # are at most 1.9:1), so the search always finishes: a route that must cross costly lane cells
    # is proved cheapest only once every cell of a cheaper way round is expanded, most of the map.
    # At 6,000 (session 13) the search stopped short in clutter 7015, and the car aimed at a cell
    # 0.3 m off and went to and fro until the run was stuck
    max_expansions: int = 62_000
    # search in a thread of its own, the route applied when it is done (the car: its drive loop must
    # not wait for a search); off in the twin, whose runs must be the same for a seed
    background: bool = False

    def __post_init__(self):
        for name in ("cell_m", "max_range_m", "lookahead_m", "period_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"route {name} must be > 0, got {getattr(self, name)!r}")
        if self.clearance_m < 0.0 or self.soft_m < 0.0 or self.max_cells < 100 or self.max_expansions < 1:
            raise ValueError("route clearance_m and soft_m must be >= 0, max_cells >= 100, max_expansions >= 1")
        if (min(self.blocked_cost, self.soft_cost, self.given_up_cost, self.behind_cost, self.covered_cost) < 1.0
                or self.behind_m < 0.0 or self.covered_radius_m < 0.0):
            raise ValueError("route blocked_cost, soft_cost, given_up_cost, behind_cost and covered_cost must be "
                             ">= 1, behind_m and covered_radius_m >= 0")


_STEPS = [(di, dj, math.hypot(di, dj)) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]
_SQRT2 = math.sqrt(2.0)


class RouteMap:
    """The occupancy grid of everything seen since the start, and the route to the goal over it."""

    def __init__(self, config: RouteConfig, start_xy: Sequence[float], goal_xy: Sequence[float]):
        self.config = config
        margin = max(config.margin_m, config.margin_fraction * math.dist(start_xy[:2], goal_xy[:2]))
        lo = np.minimum(start_xy[:2], goal_xy[:2]) - margin
        hi = np.maximum(start_xy[:2], goal_xy[:2]) + margin
        span = hi - lo
        self.cell_m = max(config.cell_m, math.sqrt(span[0] * span[1] / config.max_cells))
        self.origin = lo - 0.5 * self.cell_m  # the start at a cell centre when the margin is whole cells
        self.shape = (int(math.ceil(span[0] / self.cell_m)) + 1, int(math.ceil(span[1] / self.cell_m)) + 1)
        self.occupied = np.zeros(self.shape, dtype=bool)
        self.given_up = np.zeros(self.shape, dtype=bool)  # the cells of ways given up (`give_up`)
        self.behind = np.zeros(self.shape, dtype=bool)  # the cells just behind a point (`add`)
        self.covered = np.zeros(self.shape, dtype=bool)  # the cells the vehicle has driven over (`cover`)
        r = config.covered_radius_m
        n = math.floor(r / self.cell_m + 1e-9)  # whole cells within r along an axis
        steps = np.arange(-n, n + 1) * self.cell_m
        disc = np.stack(np.meshgrid(steps, steps), axis=-1).reshape(-1, 2)
        self._cover_disc = disc[np.hypot(disc[:, 0], disc[:, 1]) <= r + 1e-9]  # `cover`'s offsets, a cell apart
        self.goal = np.asarray(goal_xy[:2], dtype=np.float64)
        self._costs: Optional[List[float]] = None  # per cell, flat; None: the map changed since
        self.route: Optional[np.ndarray] = None  # [K, 2] the latest route, car to goal (cell centres)
        self._route_time = -math.inf
        self._worker: Optional[threading.Thread] = None
        self._found: List[Optional[np.ndarray]] = []  # a background search's route, until taken

    def _index(self, points: np.ndarray) -> np.ndarray:
        """[K, 2] cell indices of points [K, 2], not clamped."""
        return np.floor((points - self.origin) / self.cell_m).astype(np.int64)

    def cell(self, xy) -> Tuple[int, int]:
        """The cell of a point, clamped to the map."""
        ij = self._index(np.asarray(xy[:2], dtype=np.float64))
        return int(np.clip(ij[0], 0, self.shape[0] - 1)), int(np.clip(ij[1], 0, self.shape[1] - 1))

    def add(self, points_world: np.ndarray, lidar_xy: Sequence[float]) -> None:
        """Mark the cells of the points within `max_range_m` of the LiDAR at `lidar_xy`, and the
        cells up to `behind_m` behind them along the beam."""
        points = within(points_world, lidar_xy, self.config.max_range_m)
        self._mark(self.occupied, points)
        if self.config.behind_m > 0.0 and len(points):
            dx, dy = points[:, 0] - float(lidar_xy[0]), points[:, 1] - float(lidar_xy[1])
            norm = np.maximum(np.hypot(dx, dy), 1e-9)
            depths = np.arange(0.5 * self.cell_m, self.config.behind_m + 1e-9, 0.5 * self.cell_m)[:, None]
            self._mark(self.behind, np.stack([(points[:, 0] + depths * (dx / norm)).ravel(),
                                              (points[:, 1] + depths * (dy / norm)).ravel()], axis=1))

    def cover(self, xy: Sequence[float]) -> None:
        """Mark the cells within `covered_radius_m` of `xy` as driven over."""
        self._mark(self.covered, np.asarray(xy[:2], dtype=np.float64) + self._cover_disc)

    def give_up(self, points_world: np.ndarray) -> None:
        """Mark the cells of `points_world` as a way given up, and search again at the next
        `waypoint`: each such cell costs `given_up_cost`, so that the route goes another way where
        there is one, and still goes this way where it is the only one (a corridor's bend), or where
        the car itself stands among the marks."""
        self._mark(self.given_up, points_world)
        self.expire()

    def _mark(self, layer: np.ndarray, points: np.ndarray) -> None:
        ij = self._index(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        i, j = ij[:, 0], ij[:, 1]
        inside = (i >= 0) & (j >= 0) & (i < self.shape[0]) & (j < self.shape[1])
        flat = i.compress(inside) * self.shape[1] + j.compress(inside)
        cells = layer.reshape(-1)  # a view: marking it marks the layer
        if len(flat) and not cells.take(flat).all():
            cells[flat] = True
            self._costs = None

    def _cell_costs(self) -> List[float]:
        """Cost of stepping onto each cell, flat over the map padded with one marked cell all round
        (the search needs no bounds checks); inf for a marked cell."""
        c = self.config
        near = dilate(self.occupied, c.clearance_m / self.cell_m)
        soft = dilate(self.occupied, (c.clearance_m + c.soft_m) / self.cell_m)
        cost = np.where(soft, c.soft_cost, 1.0)
        cost = np.where(near, c.blocked_cost, cost)
        cost = np.where(self.behind, np.maximum(cost, c.behind_cost), cost)
        cost = np.where(self.covered, np.maximum(cost, c.covered_cost), cost)
        cost = np.where(self.given_up, np.maximum(cost, c.given_up_cost), cost)
        cost = np.where(self.occupied, math.inf, cost)
        return np.pad(cost, 1, constant_values=math.inf).ravel().tolist()

    def waypoint(self, xy: Sequence[float], time_s: float) -> Optional[np.ndarray]:
        """The point `lookahead_m` along the route from `xy`, or None when no route exists. The route
        is searched again every `period_s` (on the map as it is then): between searches the local
        planner's own collisions deal with what the map gained."""
        c = self.config
        if self._found:
            self.route = self._found.pop()
        if time_s - self._route_time >= c.period_s and (self._worker is None or not self._worker.is_alive()):
            if self._costs is None:
                self._costs = self._cell_costs()
            if c.background:
                costs, start, goal = self._costs, self.cell(xy), self.cell(self.goal)  # the thread's own copies
                self._worker = threading.Thread(target=lambda: self._found.append(self._search(start, goal, costs)),
                                                name="route-search", daemon=True)
                self._worker.start()
            else:
                self.route = self._search(self.cell(xy), self.cell(self.goal))
            self._route_time = time_s
        return self.along(xy, c.lookahead_m)

    def expire(self) -> None:
        """Search again at the next `waypoint` call, whatever the period."""
        self._route_time = -math.inf

    def along(self, xy: Sequence[float], distance_m: float) -> Optional[np.ndarray]:
        """The point `distance_m` along the latest route from `xy` (from the route's point nearest
        `xy`: the car has moved since the search), its end if that is nearer; None without a route."""
        if self.route is None:
            return None
        route = self.route
        dx, dy = route[:, 0] - xy[0], route[:, 1] - xy[1]
        k = int(np.argmin(dx * dx + dy * dy))
        ahead = np.concatenate([np.asarray(xy[:2], dtype=np.float64)[None], route[k + 1:]])
        run = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(ahead, axis=0).T))])
        if run[-1] <= distance_m:
            return ahead[-1]  # the route's end (the goal's cell) is that near
        j = int(np.searchsorted(run, distance_m))
        f = (distance_m - run[j - 1]) / (run[j] - run[j - 1])
        return ahead[j - 1] + f * (ahead[j] - ahead[j - 1])

    def _search(self, start: Tuple[int, int], goal: Tuple[int, int],
                costs: Optional[List[float]] = None) -> Optional[np.ndarray]:
        """A* over the cells, 8-connected (no corner cutting past a marked cell), step cost = length x
        the cost of the cell stepped onto, octile heuristic. When the goal is not reached (walled in,
        or `max_expansions` cells expanded first), the route to the cell nearest it among those
        expanded, and None when that is the start's own.
        `costs`: the cell costs to search (default the map's; a new map replaces, never edits, them)."""
        costs = self._costs if costs is None else costs
        width = self.shape[1] + 2  # the padded map's row length; cells are numbered flat
        steps = [(di * width + dj, math.hypot(di, dj), di * width if di and dj else 0, dj if di and dj else 0)
                 for di, dj, _ in _STEPS]
        gi, gj = goal[0] + 1, goal[1] + 1
        target = gi * width + gj
        diagonal = _SQRT2 - 1.0

        def h(p: int) -> float:  # octile distance to the goal (written out again in the loop below)
            di, dj = divmod(p, width)
            di, dj = abs(di - gi), abs(dj - gj)
            return di + diagonal * dj if di > dj else dj + diagonal * di

        origin = (start[0] + 1) * width + start[1] + 1
        best = [math.inf] * len(costs)
        parent = [-1] * len(costs)
        best[origin] = 0.0
        frontier = [(h(origin), 0.0, origin)]
        nearest, nearest_h = origin, frontier[0][0]
        push, pop = heapq.heappush, heapq.heappop
        expansions = 0
        inf = math.inf
        reached = False
        while frontier:
            f, g, cur = pop(frontier)
            if cur == target:
                reached = True
                break
            if g > best[cur]:
                continue
            if f - g < nearest_h:
                nearest, nearest_h = cur, f - g
            expansions += 1
            if expansions > self.config.max_expansions:
                break  # out of work
            for offset, length, side_a, side_b in steps:
                nxt = cur + offset
                step = costs[nxt]
                # no diagonal step between two marked cells: a wall of cells touching at corners is closed
                if step == inf or (side_a and (costs[cur + side_a] == inf or costs[cur + side_b] == inf)):
                    continue
                ng = g + length * step
                if ng < best[nxt]:
                    best[nxt] = ng
                    parent[nxt] = cur
                    di, dj = divmod(nxt, width)  # h(nxt), inline: the search's hottest line
                    di, dj = abs(di - gi), abs(dj - gj)
                    push(frontier, (ng + (di + diagonal * dj if di > dj else dj + diagonal * di), ng, nxt))
        if not reached:
            if nearest == origin:
                return None  # no cell nearer the goal found
            target = nearest  # the way to the cell nearest the goal found
        cells = []
        node = target
        while node != -1:
            cells.append(divmod(node, width))
            node = parent[node]
        ij = np.asarray(cells[::-1], dtype=np.float64) - 1.0  # unpadded cell indices
        return self.origin + (ij + 0.5) * self.cell_m


def dilate(mask: np.ndarray, radius_cells: float) -> np.ndarray:
    """Cells within `radius_cells` (centre to centre) of a True cell. Row by row: the mask dilated
    along its rows by the disc's half-width w at each row offset di, shifted by di (about 4 r
    array passes instead of one per cell of the disc)."""
    r = int(math.floor(radius_cells))
    nx = mask.shape[0]
    along = [mask]  # along[w]: dilated along the rows by w cells
    for _ in range(r):
        prev = along[-1]
        grown = prev.copy()
        grown[:, 1:] |= prev[:, :-1]
        grown[:, :-1] |= prev[:, 1:]
        along.append(grown)
    out = np.zeros_like(mask)
    for di in range(-r, r + 1):
        w = 0
        while (w + 1) * (w + 1) + di * di <= radius_cells * radius_cells:
            w += 1  # the largest dj with di^2 + dj^2 <= radius^2
        out[max(di, 0):nx + min(di, 0)] |= along[w][max(-di, 0):nx + min(-di, 0)]
    return out
