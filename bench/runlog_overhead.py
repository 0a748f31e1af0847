"""What the run log (deploy/runlog.py) costs the drive loop: the same ticks with and without it.

A navigator on the shipped models drives at 0.3 m/s toward a goal 5 m ahead, 50 control ticks per
second, a new 360-beam scan (a wall segment ahead, at a distance that shrinks as the car moves) every
fifth tick; the same ticks run once bare and once with `RunLog.tick` after every `Navigator.update`,
interleaved over rounds. Prints the time per tick, the ratio, and the log's size per second of run.

Usage:
  python bench/runlog_overhead.py [--ticks 1500] [--rounds 3]
"""
import argparse
import logging
import math
import os
import tempfile
import time

import numpy as np

from deploy.actors import DEFAULT_MODELS, load_actors
from deploy.navigator import Navigator, NavigatorConfig
from deploy.planner import Planner
from deploy.runlog import RunLog
from deploy.tracker import PurePursuitTracker
from smartbsp.grid import GridSpec

log = logging.getLogger("smartbsp.bench")
ANGLES = np.linspace(-math.pi, math.pi, 360, endpoint=False)


def scan_points(x: float) -> np.ndarray:
    """A 1 m wide wall 2.5 m ahead of the start, seen from x (body frame), no returns elsewhere."""
    ahead = 2.5 - x
    r = np.where(np.abs(ahead * np.tan(ANGLES)) <= 0.5, ahead / np.maximum(np.cos(ANGLES), 1e-9), np.nan)
    r = np.where((np.abs(ANGLES) < math.pi / 2) & (ahead > 0.1), r, np.nan)
    return np.stack([r * np.cos(ANGLES), r * np.sin(ANGLES)], axis=1)


def run(actors, ticks: int, log_path=None) -> float:
    planner = Planner(actors)
    runlog = RunLog(log_path, run={"command": "bench"}, clock_ns=lambda: int(tick * 2e7)) if log_path else None
    if runlog is not None:
        planner = runlog.watch(planner)
    nav = Navigator(planner, PurePursuitTracker(), (5.0, 0.0), NavigatorConfig())
    scans = [scan_points(0.006 * k) for k in range(ticks)]
    t0 = time.perf_counter()
    for tick in range(ticks):
        pose = (0.006 * tick, 0.0, 0.0)
        points = scans[tick] if tick % 5 == 0 else None
        cmd = nav.update(pose, 0.02, points, pose if points is not None else None)
        if runlog is not None:
            runlog.tick(pose, cmd, nav, points, pose if points is not None else None, status={"tick": tick})
    elapsed = time.perf_counter() - t0
    if runlog is not None:
        runlog.close()
    return elapsed / ticks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ticks", type=int, default=1500)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logging.getLogger("deploy.runlog").setLevel(logging.WARNING)
    actors = load_actors(DEFAULT_MODELS, GridSpec(), threads=1)
    bare, logged, sizes = [], [], []
    with tempfile.TemporaryDirectory() as folder:
        for i in range(args.rounds):
            bare.append(run(actors, args.ticks))
            path = os.path.join(folder, f"run{i}.mcap")
            logged.append(run(actors, args.ticks, path))
            sizes.append(os.path.getsize(path))
    b, w = float(np.median(bare)), float(np.median(logged))
    seconds = args.ticks / 50.0
    log.info("%d ticks (%.0f s of driving at 50 Hz, a scan every 5th tick), median of %d rounds", args.ticks, seconds,
             args.rounds)
    log.info("  navigator alone      %7.1f us per tick", 1e6 * b)
    log.info("  navigator + run log  %7.1f us per tick  (%.2fx, +%.1f us, %.2f%% of a 20 ms tick)", 1e6 * w, w / b,
             1e6 * (w - b), 100.0 * (w - b) / 0.02)
    log.info("  log size             %7.1f kB per second of driving", float(np.median(sizes)) / seconds / 1000.0)


if __name__ == "__main__":
    main()
