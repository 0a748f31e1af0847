"""Cost of worlds at the size limits of docs/worlds.md: load time and closed-loop real-time factor.

A small world (one post) and worlds at the limits (MAX_OBSTACLES circles, MAX_OBSTACLES boxes, one
polygon of MAX_POLYGON_POINTS points), each loaded from JSON with `twin.world.load_world` and run
for --sim seconds in the closed loop with the exact planner, side by side in one run. The car
drives toward a goal 8 m ahead; the obstacles stand 5 m aside, so every world drives the same path
and only the geometry's cost differs. Prints load time, wall time of setup + loop, and RTF, and
each world's ratio to the small one:

    nice /work/venv/bin/python bench/world_limits.py [--sim 3]
"""
import argparse
import json
import logging
import math
import os
import platform
import tempfile
import time

from twin.closed_loop import ClosedLoopConfig, run_closed_loop
from twin.world import MAX_OBSTACLES, MAX_POLYGON_POINTS, load_world

BASE = {"start": [0.0, 0.0, 0.0], "goal": [8.0, 0.0], "goal_tolerance": 0.3, "time_limit": 60.0}


def worlds():
    grid = [(5.0 + i % 50, 5.0 + i // 50) for i in range(MAX_OBSTACLES)]
    n = MAX_POLYGON_POINTS
    ring = [[-5.0 + math.cos(2 * math.pi * k / n), -5.0 + math.sin(2 * math.pi * k / n)] for k in range(n)]
    return {
        "small": [{"type": "circle", "center": [5.0, 3.0], "radius": 0.2}],
        f"{MAX_OBSTACLES}_circles": [{"type": "circle", "center": list(c), "radius": 0.1} for c in grid],
        f"{MAX_OBSTACLES}_boxes": [{"type": "box", "center": list(c), "size": [0.2, 0.2]} for c in grid],
        f"polygon_{n}_points": [{"type": "polygon", "points": ring}],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim", type=float, default=3.0, help="simulated seconds per world (default 3)")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    print(f"machine: {platform.machine()} {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, obstacles in worlds().items():
            path = os.path.join(tmp, name + ".json")
            with open(path, "w", encoding="utf-8") as fh:
                json.dump({**BASE, "name": name, "obstacles": obstacles}, fh)
            t0 = time.perf_counter()
            world = load_world(path)
            load_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            result = run_closed_loop(world, "exact", config=ClosedLoopConfig(max_sim_time_s=args.sim))
            rows.append((name, load_s, time.perf_counter() - t0, result.to_json()["real_time_factor"]))
    base = rows[0]
    print(f"{'world':<20} {'load s':>8} {'run s':>8} {'RTF':>7}   ratios to small: load, run, RTF")
    for name, load_s, run_s, rtf in rows:
        print(f"{name:<20} {load_s:8.3f} {run_s:8.2f} {rtf:7.2f}   {load_s / base[1]:7.1f} {run_s / base[2]:6.1f} "
              f"{rtf / base[3]:6.3f}")


if __name__ == "__main__":
    main()
