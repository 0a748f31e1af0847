"""Exact planner on grid datasets, and scan binning + exact planner latency for one 360-point scan.

    python bench/core_planner.py [--grids 10000] [--cycles 10000]

Prints, per dataset: success of the exact planner (argmax path collision-free), the fraction of
grids with any free path, and time per grid (all five targets); then p50/p99 of one planning
cycle (bin a 360-point scan, score 625 paths toward one target) and of its two parts.
"""
import argparse
import math
import platform
import time

import numpy as np

from smartbsp.datasets import make_grids
from smartbsp.grid import GridSpec, bin_scan
from smartbsp.paths import PathSet


def percentiles(samples_s):
    us = np.asarray(samples_s) * 1e6
    return np.percentile(us, 50), np.percentile(us, 99)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--grids", type=int, default=10000)
    parser.add_argument("--cycles", type=int, default=10000)
    args = parser.parse_args()
    spec = GridSpec()
    paths = PathSet(spec)
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}, "
          f"numpy {np.__version__}")
    paths.optimal(make_grids("authors", 100, seed=0), 0)  # warm-up
    print(f"{'dataset':<14}{'success':>9}{'feasible':>10}{'us/grid (5 targets)':>22}")
    for name in ("authors", "mixed", "density:0.2"):
        grids = make_grids(name, args.grids, seed=1)
        t0 = time.perf_counter()
        plans = [paths.optimal(grids, k) for k in range(5)]
        dt = time.perf_counter() - t0
        success = np.mean([1.0 - p.collides.mean() for p in plans])
        feasible = (~paths.collisions(grids)).any(axis=1).mean()
        print(f"{name:<14}{success:>9.4f}{feasible:>10.4f}{1e6 * dt / args.grids:>22.2f}")

    rng = np.random.default_rng(0)
    inc = 2 * math.pi / 360
    scans = rng.uniform(0.2, 6.0, size=(64, 360))
    binning, planning, total = [], [], []
    for i in range(args.cycles):
        scan = scans[i % len(scans)]
        t0 = time.perf_counter()
        grid = bin_scan(scan, -math.pi, inc, spec)
        t1 = time.perf_counter()
        paths.optimal(grid[None], 2)
        t2 = time.perf_counter()
        binning.append(t1 - t0)
        planning.append(t2 - t1)
        total.append(t2 - t0)
    print(f"\none cycle over {args.cycles} cycles (us):   p50     p99")
    for label, s in (("bin 360-point scan", binning), ("exact planner (625)", planning), ("total", total)):
        p50, p99 = percentiles(s)
        print(f"  {label:<24}{p50:>8.1f}{p99:>8.1f}")


if __name__ == "__main__":
    main()
