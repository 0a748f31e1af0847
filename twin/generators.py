"""Seeded world generators (no pybullet): the paper's scenarios 1-2 and the JetRacer tests 1-2, and
harder ones: `long_wall`, `corridor`, `clutter`, `scenario1_dense` (the first draft's density).

Each generator takes an np.random.Generator and returns a World; `generate(name, seed)` is the
seeded convenience. Every world is checked solvable: start and goal are connected through free
space at least a clearance from every obstacle (SOLVABLE_CLEARANCE[name]): SOLVABLE_CLEARANCE_M
for the paper's (a corridor of twice that, 0.6 m, is 3.5 JetRacer widths and wider than the
0.59 m a U-turn at the 0.21 m minimum radius sweeps), FOOTPRINT_CLEARANCE_M for the new ones (the
JetRacer's footprint fits in every orientation: half its diagonal plus 5 cm). A draw that fails is
redrawn from the same generator, so results stay deterministic per seed.
`python -m twin.generators` rewrites the shipped files in twin/worlds/. See docs/worlds.md.
"""
import logging
import math
import os
from typing import Callable, Dict, List, Tuple

import numpy as np

from smartbsp.vehicle import JETRACER
from twin.geometry import footprint_path_exists, free_path_exists
from twin.map_server import merge_cells
from twin.polygon import is_simple_polygon
from twin.world import Box, Circle, Obstacle, Polygon, SensorOverride, World, save_world

log = logging.getLogger(__name__)

WORLDS_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "worlds")
SOLVABLE_CLEARANCE_M = 0.3
# Scenario 1: surface-to-surface gap between obstacles. The planner's grid cells are 0.5 m x 20 deg
# (0.5 x 0.9 m at 2.5 m): at the first draft's 18-26 obstacles 0.6 m apart, every one of the 625
# paths crossed an occupied cell from the start pose of all three shipped worlds (the exact planner
# reported "blocked" and the car never moved), so scenario 1 is now 10-14 obstacles >= 1.0 m apart
# (docs/twin.md, "Scenario 1 density").
MIN_GAP_M = 1.0
MAX_TRIES = 200
FOOTPRINT_CLEARANCE_M = round(math.hypot(JETRACER.length_m, JETRACER.width_m) / 2.0 + 0.05, 3)  # 0.197 m


def _r(x: float) -> float:
    """Round to 0.1 mm so a world written to JSON reads back identical."""
    return float(round(float(x), 4))


def _solvable(make: Callable[[np.random.Generator], World], rng: np.random.Generator, what: str,
              clearance: float = SOLVABLE_CLEARANCE_M) -> World:
    # the paper's generators keep their exact-distance check (their shipped draws stay the same);
    # the newer ones use the inflated occupancy grid, fast with many obstacles
    check = free_path_exists if clearance == SOLVABLE_CLEARANCE_M else footprint_path_exists
    for _ in range(MAX_TRIES):
        w = make(rng)
        if w is not None and check(w, clearance):
            return w
    raise RuntimeError(f"{what}: no solvable world in {MAX_TRIES} draws")


def scenario1(rng: np.random.Generator, n_min: int = 10, n_max: int = 14, min_gap: float = MIN_GAP_M,
              clearance: float = SOLVABLE_CLEARANCE_M) -> World:
    """Paper scenario 1: many small obstacles (circles r 0.1-0.25 m and small boxes) scattered
    between start (0, 0) and goal (10, 0) in a 7 x 3 m band; none within 1 m of start or goal,
    every pair at least MIN_GAP_M apart."""
    start, goal = np.array([0.0, 0.0]), np.array([10.0, 0.0])

    def make(g: np.random.Generator) -> World:
        n = int(g.integers(n_min, n_max + 1))
        placed: List[Tuple[np.ndarray, float]] = []
        obstacles: List[Obstacle] = []
        for _ in range(n * 50):
            if len(obstacles) == n:
                break
            centre = np.array([g.uniform(1.5, 8.5), g.uniform(-1.5, 1.5)])
            if g.random() < 0.7:
                r = g.uniform(0.1, 0.25)
                ob: Obstacle = Circle(center=(_r(centre[0]), _r(centre[1])), radius=_r(r))
                bound = r
            else:
                sx, sy, yaw = g.uniform(0.15, 0.4), g.uniform(0.15, 0.4), g.uniform(-math.pi, math.pi)
                ob = Box(center=(_r(centre[0]), _r(centre[1])), size=(_r(sx), _r(sy)), yaw=_r(yaw))
                bound = math.hypot(sx, sy) / 2.0
            if min(np.linalg.norm(centre - start), np.linalg.norm(centre - goal)) < 1.0 + bound:
                continue
            if any(np.linalg.norm(centre - c) < b + bound + min_gap for c, b in placed):
                continue
            placed.append((centre, bound))
            obstacles.append(ob)
        return World(name="scenario1", start=(0.0, 0.0, 0.0), goal=(10.0, 0.0), goal_tolerance=0.3,
                     time_limit=120.0, obstacles=tuple(obstacles))

    return _solvable(make, rng, "scenario1", clearance)


def scenario2(rng: np.random.Generator) -> World:
    """Paper scenario 2: one large wall (0.2 m thick, 3-5 m long) across the straight line from
    start (0, 0) to goal (10, 0), shifted sideways so one way round is shorter."""

    def make(g: np.random.Generator) -> World:
        length = g.uniform(3.0, 5.0)
        x = g.uniform(4.0, 6.0)
        shift = g.uniform(-1.0, 1.0) * (length / 2.0 - 0.8)  # the wall always blocks the straight line
        wall = Box(center=(_r(x), _r(shift)), size=(0.2, _r(length)), yaw=0.0)
        return World(name="scenario2", start=(0.0, 0.0, 0.0), goal=(10.0, 0.0), goal_tolerance=0.3,
                     time_limit=150.0, obstacles=(wall,))

    return _solvable(make, rng, "scenario2")


def car_test1(rng: np.random.Generator) -> World:
    """JetRacer test 1: the goal is behind a wall (1.0-1.4 m long, 0.1 m thick, 1.2-1.5 m ahead);
    sensor fov 120 deg, range 0.8 m."""

    def make(g: np.random.Generator) -> World:
        x = g.uniform(1.2, 1.5)
        length = g.uniform(1.0, 1.4)
        shift = g.uniform(-0.2, 0.2)
        goal_x = x + g.uniform(0.9, 1.2)
        wall = Box(center=(_r(x), _r(shift)), size=(0.1, _r(length)), yaw=0.0)
        return World(name="car_test1", start=(0.0, 0.0, 0.0), goal=(_r(goal_x), 0.0), goal_tolerance=0.2,
                     time_limit=60.0, obstacles=(wall,), sensor=SensorOverride(fov_deg=120.0, range_m=0.8),
                     vehicle="jetracer")

    return _solvable(make, rng, "car_test1")


def car_test2(rng: np.random.Generator) -> World:
    """JetRacer test 2: a non-convex (U-shaped, 0.12 m thick) obstacle across the way, its closed
    side facing the car and turned by up to +-0.3 rad; sensor fov 180 deg, range 0.8 m."""

    def make(g: np.random.Generator) -> World:
        x0 = g.uniform(1.2, 1.5)
        width, depth, t = g.uniform(1.0, 1.4), g.uniform(0.6, 0.9), 0.12
        yaw = g.uniform(-0.3, 0.3)
        local = np.array([[0, -width / 2], [depth, -width / 2], [depth, -width / 2 + t], [t, -width / 2 + t],
                          [t, width / 2 - t], [depth, width / 2 - t], [depth, width / 2], [0, width / 2]])
        c, s = math.cos(yaw), math.sin(yaw)
        pts = local @ np.array([[c, s], [-s, c]]) + np.array([x0, 0.0])
        poly = Polygon(points=tuple((_r(p[0]), _r(p[1])) for p in pts))
        goal_x = x0 + depth + g.uniform(0.6, 0.9)
        return World(name="car_test2", start=(0.0, 0.0, 0.0), goal=(_r(goal_x), 0.0), goal_tolerance=0.2,
                     time_limit=60.0, obstacles=(poly,), sensor=SensorOverride(fov_deg=180.0, range_m=0.8),
                     vehicle="jetracer")

    return _solvable(make, rng, "car_test2")


def scenario1_dense(rng: np.random.Generator) -> World:
    """Scenario 1 at the first draft's density: 18-26 obstacles >= 0.6 m apart (docs/worlds.md)."""
    w = scenario1(rng, n_min=18, n_max=26, min_gap=0.6, clearance=FOOTPRINT_CLEARANCE_M)
    return World(**{**w.__dict__, "name": "scenario1_dense"})


def long_wall(rng: np.random.Generator) -> World:
    """One wall 0.2 m thick and 5-20 m long across the way from start (0, 0) to goal (24, 0), at
    30-150 deg to it, centred 8-16 m ahead and shifted along itself but always blocking the line."""

    def make(g: np.random.Generator) -> World:
        length = g.uniform(5.0, 20.0)
        angle = g.uniform(math.radians(30.0), math.radians(150.0))  # wall direction vs the start-goal line
        x = g.uniform(8.0, 16.0)
        along = g.uniform(-1.0, 1.0) * (length / 2.0 - 1.0)  # where the line crosses, from the wall's centre
        c = (x - along * math.cos(angle), -along * math.sin(angle))
        wall = Box(center=(_r(c[0]), _r(c[1])), size=(_r(length), 0.2), yaw=_r(angle))
        return World(name="long_wall", start=(0.0, 0.0, 0.0), goal=(24.0, 0.0), goal_tolerance=0.5,
                     time_limit=400.0, obstacles=(wall,))

    return _solvable(make, rng, "long_wall", FOOTPRINT_CLEARANCE_M)


def _mitre(points: np.ndarray, d: float) -> np.ndarray:
    """A polyline offset by d to its left, mitred at the corners."""
    seg = np.diff(points, axis=0)
    n = np.stack([-seg[:, 1], seg[:, 0]], axis=1) / np.linalg.norm(seg, axis=1)[:, None]
    out = [points[0] + d * n[0]]
    for k in range(1, len(points) - 1):
        m = n[k - 1] + n[k]
        out.append(points[k] + d * m / (1.0 + float(np.dot(n[k - 1], n[k]))))
    out.append(points[-1] + d * n[-1])
    return np.asarray(out)


def corridor(rng: np.random.Generator) -> World:
    """A closed corridor 0.6-1.5 m wide (walls 0.1 m thick) of 3-5 straight legs, 3-6 m each, turning
    30-90 deg left or right at each corner (heading kept within +-90 deg of +x, so it never folds
    back on itself); start 0.6 m inside one end facing along the first leg, goal 0.6 m before the other."""
    t = 0.1

    def make(g: np.random.Generator) -> World:
        width = g.uniform(0.6, 1.5)
        heading, pts = 0.0, [np.zeros(2)]
        for k in range(int(g.integers(3, 6))):
            if k:
                turn = g.uniform(math.radians(30.0), math.radians(90.0)) * (1 if g.random() < 0.5 else -1)
                if abs(heading + turn) > math.pi / 2 + 1e-9:
                    turn = -turn
                heading += turn
            pts.append(pts[-1] + g.uniform(3.0, 6.0) * np.array([math.cos(heading), math.sin(heading)]))
        line = np.asarray(pts)
        walls: List[Obstacle] = []
        for side in (1.0, -1.0):
            inner, outer = _mitre(line, side * width / 2.0), _mitre(line, side * (width / 2.0 + t))
            ring = np.concatenate([inner, outer[::-1]])
            if not is_simple_polygon(ring):
                return None
            walls.append(Polygon(points=tuple((_r(p[0]), _r(p[1])) for p in ring)))
        for end, direction in ((line[0], line[0] - line[1]), (line[-1], line[-1] - line[-2])):
            u = direction / np.linalg.norm(direction)  # pointing out of the corridor
            cap = end + u * t / 2.0
            walls.append(Box(center=(_r(cap[0]), _r(cap[1])), size=(t, _r(width + 2 * t)),
                             yaw=_r(math.atan2(u[1], u[0]))))
        u0 = (line[1] - line[0]) / np.linalg.norm(line[1] - line[0])
        u1 = (line[-1] - line[-2]) / np.linalg.norm(line[-1] - line[-2])
        start, goal = line[0] + 0.6 * u0, line[-1] - 0.6 * u1
        return World(name="corridor", start=(_r(start[0]), _r(start[1]), _r(math.atan2(u0[1], u0[0]))),
                     goal=(_r(goal[0]), _r(goal[1])), goal_tolerance=0.3, time_limit=300.0, obstacles=tuple(walls))

    return _solvable(make, rng, "corridor", FOOTPRINT_CLEARANCE_M)


CLUTTER_CELL_M = 0.25


def clutter(rng: np.random.Generator) -> World:
    """A BARN-like field: an 11 x 5 m area (x 1.5-12.5, between side walls at y = +-2.6) of 0.25 m
    cells, 10-35% of them occupied (the fill, drawn first) in clumps: white noise smoothed twice by
    a 3 x 3 mean and thresholded at its (1 - fill) quantile, so exactly that fraction is occupied;
    cells merged into boxes; nothing within 1 m of start (0, 0) or goal (14, 0)."""
    nx, ny = 44, 20
    x0, y0 = 1.5, -2.5

    def make(g: np.random.Generator) -> World:
        fill = g.uniform(0.10, 0.35)
        noise = g.random((ny, nx))
        for _ in range(2):
            padded = np.pad(noise, 1, mode="edge")
            noise = sum(padded[1 + dy:1 + dy + ny, 1 + dx:1 + dx + nx] for dy in (-1, 0, 1) for dx in (-1, 0, 1)) / 9.0
        occ = noise > np.quantile(noise, 1.0 - fill)
        boxes: List[Obstacle] = []
        for r0, r1, c0, c1 in merge_cells(occ):
            lo = (x0 + c0 * CLUTTER_CELL_M, y0 + r0 * CLUTTER_CELL_M)
            hi = (x0 + c1 * CLUTTER_CELL_M, y0 + r1 * CLUTTER_CELL_M)
            near = [max(lo[0] - px, 0.0, px - hi[0]) ** 2 + max(lo[1] - py, 0.0, py - hi[1]) ** 2
                    for px, py in ((0.0, 0.0), (14.0, 0.0))]
            if min(near) < 1.0:
                continue
            boxes.append(Box(center=(_r((lo[0] + hi[0]) / 2.0), _r((lo[1] + hi[1]) / 2.0)),
                             size=(_r(hi[0] - lo[0]), _r(hi[1] - lo[1]))))
        sides = tuple(Box(center=(7.0, s * 2.65), size=(16.0, 0.1)) for s in (1.0, -1.0))
        return World(name="clutter", start=(0.0, 0.0, 0.0), goal=(14.0, 0.0), goal_tolerance=0.5,
                     time_limit=200.0, obstacles=tuple(boxes) + sides)

    return _solvable(make, rng, "clutter", FOOTPRINT_CLEARANCE_M)


GENERATORS: Dict[str, Callable[[np.random.Generator], World]] = {
    "scenario1": scenario1, "scenario2": scenario2, "car_test1": car_test1, "car_test2": car_test2,
    "scenario1_dense": scenario1_dense, "long_wall": long_wall, "corridor": corridor, "clutter": clutter,
}
SOLVABLE_CLEARANCE = {name: SOLVABLE_CLEARANCE_M if name in ("scenario1", "scenario2", "car_test1", "car_test2")
                      else FOOTPRINT_CLEARANCE_M for name in GENERATORS}
SHIPPED_SEEDS = (0, 1, 2)


def generate(name: str, seed: int) -> World:
    """World `name` drawn from np.random.default_rng(seed); ValueError for an unknown generator."""
    if name not in GENERATORS:
        raise ValueError("unknown world generator {!r} (expected {})".format(name, " | ".join(GENERATORS)))
    w = GENERATORS[name](np.random.default_rng(seed))
    return World(**{**w.__dict__, "name": f"{name}_seed{seed}"})


def scenario2_paper() -> World:
    """The authors' own scenario 2 (no random draw): one 4 m x 20 m box centred at (10, 0) across
    the way from start (0, 0, 0) to goal (20, 0), arrival within 3 m. Their 2-D simulation arrives
    after 33.9 m with a 0.58 m minimum distance to the box."""
    return World(name="scenario2_paper", start=(0.0, 0.0, 0.0), goal=(20.0, 0.0), goal_tolerance=3.0,
                 time_limit=300.0, obstacles=(Box(center=(10.0, 0.0), size=(4.0, 20.0), yaw=0.0),))


PAPER_WORLDS = {"scenario2_paper": scenario2_paper}


def shipped_world_path(name: str, seed: int) -> str:
    return os.path.join(WORLDS_DIR, f"{name}_seed{seed}.json")


def write_shipped_worlds(directory: str = WORLDS_DIR) -> List[str]:
    paths = []
    for name in GENERATORS:
        for seed in SHIPPED_SEEDS:
            path = os.path.join(directory, f"{name}_seed{seed}.json")
            save_world(generate(name, seed), path)
            paths.append(path)
            log.info("wrote %s", path)
    for name, make in PAPER_WORLDS.items():
        path = os.path.join(directory, f"{name}.json")
        save_world(make(), path)
        paths.append(path)
        log.info("wrote %s", path)
    return paths


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO)
    write_shipped_worlds()
