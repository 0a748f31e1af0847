"""The car's search of its arcs (deploy.lattice) as the navigator calls it in clutter: how long one takes.

Drives the JetRacer through worlds of the `clutter` generator in the twin (learned planner, shipped
models) and times every `deploy.lattice.search` call the navigator makes, with the points and the
route it had then (the navigator searches when the grid has no free path or the route's point lies
behind the car, at the end of each arc of the way it follows, and when a scan finds the rest of that
way no longer clear). Prints the number of
calls, how many found a way, p50/p99/max milliseconds, and the search's share of the navigator's
work per simulated second; docs/benchmarks.md keeps the last figures ("## The car's search").

Usage:
  taskset -c 1 python bench/lattice_latency.py --worlds 5 --seed 1000
"""
import argparse
import logging
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import deploy.lattice as lattice  # noqa: E402
from twin.closed_loop import run_closed_loop  # noqa: E402
from twin.generators import generate  # noqa: E402

log = logging.getLogger("smartbsp.bench")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--worlds", type=int, default=5, help="clutter worlds, seeds from --seed on")
    ap.add_argument("--seed", type=int, default=1000)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logging.getLogger("deploy").setLevel(logging.WARNING)
    times, found = [], []
    search = lattice.search

    def timed(*args):
        t0 = time.perf_counter()
        out = search(*args)
        times.append(time.perf_counter() - t0)
        found.append(out is not None)
        return out

    lattice.search = timed  # the navigator calls it through the module
    simulated = 0.0
    try:
        for seed in range(args.seed, args.seed + args.worlds):
            result = run_closed_loop(generate("clutter", seed))
            simulated += result.sim_time_s
            log.info("clutter seed %d: %s in %.1f s, %d searches so far", seed, result.outcome, result.sim_time_s,
                     len(times))
    finally:
        lattice.search = search
    if not times:
        log.info("no search was made")
        return 0
    ms = np.array(times) * 1e3
    log.info("lattice search, %d calls in %.0f simulated s (%d found a way): p50 %.1f ms, p99 %.1f ms, max %.1f ms; "
             "%.1f ms of search per simulated second", len(ms), simulated, sum(found), np.percentile(ms, 50),
             np.percentile(ms, 99), ms.max(), ms.sum() / simulated)
    return 0


if __name__ == "__main__":
    sys.exit(main())
