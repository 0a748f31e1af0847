"""Exact-planner latency against grid size: the dynamic programme over spans and, where the paths
can be enumerated, the enumeration, side by side in one run.

    nice python bench/grid_sizes.py [--sizes 5x5 7x7 9x9 11x11] [--cycles 2000] [--cpu 0]

Per size (fov 100 deg, range 3 m, the planner's 0.05 m inflation): the number of paths S^(R-1), the
DP's table entries, its build time, then p50/p99 of (a) the exact planner alone on one grid toward
the centre target (`SpanPaths.optimal`; `PathSet.optimal` beside it where S^(R-1) <= 20,000) and
(b) a whole planning cycle of `smartbsp bench` with the exact planner (`deploy.planner.Planner`,
360-point scan in, path out), on the same synthetic scans as `smartbsp bench`. The pipelines take
turns in blocks (`deploy.cmd_bench.measure`), so a busy spell of a shared machine hits all alike.
"""
import argparse
import logging
import time

import numpy as np

from deploy import cmd_bench
from deploy.planner import PlannerConfig
from smartbsp.grid import GridSpec, bin_scan
from smartbsp.paths import MAX_ENUMERATED, PathSet, n_paths
from smartbsp.spans import SpanPaths


def size(text: str):
    s, r = text.lower().split("x")
    return int(s), int(r)


def grid_pipeline(name: str, paths, spec: GridSpec, scans: np.ndarray):
    """(name, cycle): the exact planner alone on each scan's grid (binned beforehand), centre target."""
    grids = [bin_scan(r, cmd_bench.ANGLE_MIN, cmd_bench.ANGLE_INCREMENT, spec)[None] for r in scans]
    base, stride, target = scans.ctypes.data, scans.strides[0], spec.sectors // 2

    def cycle(ranges):
        return paths.optimal(grids[(ranges.ctypes.data - base) // stride], target)

    return name, cycle


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", nargs="+", type=size, default=[(5, 5), (7, 7), (9, 9), (11, 11)],
                        help="grid sizes SxR (default 5x5 7x7 9x9 11x11)")
    parser.add_argument("--cycles", type=int, default=2000)
    parser.add_argument("--scans", type=int, default=200)
    parser.add_argument("--cpu", type=int, default=None, help="pin to this CPU")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    cmd_bench.pin_cpu(args.cpu)
    scans = cmd_bench.make_scans(args.scans, seed=0)
    inflation = PlannerConfig().inflation
    pipelines, rows = [], []
    for sectors, rings in args.sizes:
        spec = GridSpec(sectors=sectors, rings=rings)
        t0 = time.perf_counter()
        dp = SpanPaths(spec, inflation=inflation)
        built = time.perf_counter() - t0
        rows.append((f"{sectors}x{rings}", n_paths(spec), sum(len(p.curv) for p in dp.pieces), built))
        pipelines.append(grid_pipeline(f"DP {sectors}x{rings}", dp, spec, scans))
        if n_paths(spec) <= MAX_ENUMERATED:
            pipelines.append(grid_pipeline(f"enumerated {sectors}x{rings}", PathSet(spec, inflation=inflation),
                                           spec, scans))
        pipelines.append(cmd_bench.planner_pipeline(f"cycle exact {sectors}x{rings}", None, spec))
    info = cmd_bench.machine()
    print(f"machine: nproc {info['nproc']}, CPU {info['cpu']}, pinned to {info['cpus_used']}, "
          f"load average {info['load_average']}")
    print(f"{'grid':<8}{'paths':>16}{'DP entries':>12}{'DP build s':>12}")
    for name, paths, entries, built in rows:
        print(f"{name:<8}{paths:>16,}{entries:>12,}{built:>12.2f}")
    results = cmd_bench.measure(pipelines, scans, args.cycles, warmup=50)
    for line in cmd_bench.table(results, pipelines[0][0]):
        print(line)


if __name__ == "__main__":
    main()
