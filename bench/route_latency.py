"""The navigator's route search (deploy.route) on maps of the BARN worlds: how long one search takes.

For each BARN world the map holds every obstacle's outline (what a 360-degree LiDAR sees of the
world over a run, at most), and the route is searched from points along the challenge's start-goal
line, with the shipped defaults (0.1 m cells, the vehicle's clearance, `max_expansions`); the time
includes building the cell costs, as the first search after the map changed does. A search
runs every `RouteConfig.period_s` in the drive loop; the planning cycle itself is bench/plan_latency.py.
Prints p50/p99/max milliseconds, how many searches found no route (a start on the line that falls
inside a post) and how many ended short of the goal (it walled in, or the expansion bound met);
docs/benchmarks.md keeps the last figures ("## Route search").

Usage:
  taskset -c 1 /work/venv/bin/python bench/route_latency.py --barn ../shared/barn
"""
import argparse
import logging
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from deploy.route import RouteMap  # noqa: E402
from deploy.stack import navigator_config  # noqa: E402
from smartbsp.vehicle import VEHICLES  # noqa: E402
from twin.barn import barn_world, parse_worlds  # noqa: E402
from twin.closed_loop import obstacle_outlines  # noqa: E402

log = logging.getLogger("smartbsp.bench")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--barn", default=str(REPO.parent / "shared" / "barn"), help="BARN worlds folder")
    ap.add_argument("--worlds", default="all", help="BARN worlds: all or 0,6,12")
    ap.add_argument("--vehicle", default="jetracer", choices=sorted(VEHICLES))
    ap.add_argument("--starts", type=int, default=10, help="search starts per world along start-goal")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    # the whole map at once: every outline within range, wherever the search starts
    config = replace(navigator_config(VEHICLES[args.vehicle], (0.0, 0.0), 1.0).route, max_range_m=100.0)
    times, short, none = [], 0, 0
    for k in parse_worlds(args.worlds):
        world = barn_world(args.barn, k)
        start, goal = np.asarray(world.start[:2]), np.asarray(world.goal)
        points = np.concatenate(obstacle_outlines(world))
        for f in np.linspace(0.0, 0.8, args.starts):
            here = start + f * (goal - start)
            route = RouteMap(config, start, goal)
            route.add(points, here)
            t0 = time.perf_counter()
            route.waypoint(here, 0.0)  # the cell costs and the search, as in the drive loop
            times.append(time.perf_counter() - t0)
            found = route.route
            none += int(found is None)  # a start on the line that falls inside a post
            short += int(found is not None and np.hypot(*(found[-1] - goal)) > route.cell_m)
    ms = np.array(times) * 1e3
    log.info("route search, %s clearance %.3f m, %d searches: p50 %.1f ms, p99 %.1f ms, max %.1f ms; "
             "%d without a route (the start inside an obstacle), %d ended short of the goal (walled in, or at the "
             "expansion bound %d)",
             args.vehicle, config.clearance_m, len(ms), np.percentile(ms, 50), np.percentile(ms, 99), ms.max(), none,
             short, config.max_expansions)
    return 0


if __name__ == "__main__":
    sys.exit(main())
