"""Seeded world generators: the paper's scenarios 1-2 and the JetRacer tests 1-2 (no pybullet).

Each generator takes an np.random.Generator and returns a World; `generate(name, seed)` is the
seeded convenience. Every world is checked solvable: start and goal are connected through free
space at least SOLVABLE_CLEARANCE_M from every obstacle (a corridor of twice that, 0.6 m, is 3.5
JetRacer widths and wider than the 0.59 m a U-turn at the 0.21 m minimum radius sweeps); a draw
that fails is redrawn from the same generator, so results stay deterministic per seed.
`python -m twin.generators` rewrites the shipped files in twin/worlds/. See docs/worlds.md.
"""
import logging
import math
import os
from typing import Callable, Dict, List, Tuple

import numpy as np

from twin.world import Box, Circle, Obstacle, Polygon, SensorOverride, World, free_path_exists, save_world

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


def _r(x: float) -> float:
    """Round to 0.1 mm so a world written to JSON reads back identical."""
    return float(round(float(x), 4))


def _solvable(make: Callable[[np.random.Generator], World], rng: np.random.Generator, what: str) -> World:
    for _ in range(MAX_TRIES):
        w = make(rng)
        if free_path_exists(w, SOLVABLE_CLEARANCE_M):
            return w
    raise RuntimeError(f"{what}: no solvable world in {MAX_TRIES} draws")


def scenario1(rng: np.random.Generator, n_min: int = 10, n_max: int = 14, min_gap: float = MIN_GAP_M) -> World:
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

    return _solvable(make, rng, "scenario1")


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


GENERATORS: Dict[str, Callable[[np.random.Generator], World]] = {
    "scenario1": scenario1, "scenario2": scenario2, "car_test1": car_test1, "car_test2": car_test2,
}
SHIPPED_SEEDS = (0, 1, 2)


def generate(name: str, seed: int) -> World:
    """World `name` drawn from np.random.default_rng(seed); ValueError for an unknown generator."""
    if name not in GENERATORS:
        raise ValueError("unknown world generator {!r} (expected {})".format(name, " | ".join(GENERATORS)))
    w = GENERATORS[name](np.random.default_rng(seed))
    return World(**{**w.__dict__, "name": f"{name}_seed{seed}"})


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
    return paths


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO)
    write_shipped_worlds()
