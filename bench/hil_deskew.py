"""De-skewed scans in HIL: the same worlds driven with and without the drive loop's de-skewing.

A revolution of the RPLIDAR takes 100 ms; the HIL's emulated LiDAR sends each sample from the
twin's state of the moment it goes out, so a turning car sees the world smeared, as the real one
does. Each world is driven twice, de-skewed and not, back to back (same seed, same machine load),
and the figures printed side by side: outcome, time to the goal, blocked cycles, safety stops,
fallbacks, the minimum clearance (on the twin's ground truth) and the path length.

    nice /work/venv/bin/python bench/hil_deskew.py [--worlds W.json ...] [--repeats N] [--planner smartbsp]

HIL runs in real time: each run takes as long as the drive.
"""
import argparse
import logging
import os
import platform

from twin.hil import HilConfig, hil_run
from twin.world import load_world

log = logging.getLogger("bench.hil_deskew")

DEFAULT_WORLDS = ["twin/worlds/car_test1_seed0.json", "twin/worlds/car_test2_seed0.json",
                  "twin/worlds/scenario1_seed0.json", "twin/worlds/scenario1_seed1.json"]
FIELDS = ("outcome", "sim_time_s", "blocked", "safety_stops", "fallbacks", "min_clearance_m", "path_length_m")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--worlds", nargs="+", default=DEFAULT_WORLDS)
    parser.add_argument("--repeats", type=int, default=1, help="runs of each world and setting (default 1)")
    parser.add_argument("--planner", default="smartbsp", choices=("smartbsp", "exact"))
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    print(f"machine: {platform.machine()}, {os.cpu_count()} cpus, load {os.getloadavg()[0]:.1f}; "
          f"planner {args.planner}, serial bridge, 0.3 m/s")
    print(f"{'world':<24} {'deskew':<6} " + " ".join(f"{f:>15}" for f in FIELDS) + f" {'max_lag_s':>9}")
    totals = {True: [], False: []}
    for path in args.worlds:
        world = load_world(path)
        for rep in range(args.repeats):
            for deskew in (True, False):
                data = hil_run(world, planner=args.planner, config=HilConfig(deskew=deskew), seed=rep,
                               world_file=path).to_json()
                totals[deskew].append(data)
                row = " ".join(f"{_fmt(data[f]):>15}" for f in FIELDS)
                print(f"{world.name:<24} {'on' if deskew else 'off':<6} {row} {data['max_lag_s']:>9.2f}", flush=True)
    for deskew in (True, False):
        runs = totals[deskew]
        reached = sum(d["outcome"] == "reached" for d in runs)
        blocked = sum(d["blocked"] for d in runs)
        clear = min(d["min_clearance_m"] for d in runs if d["min_clearance_m"] is not None)
        time_s = sum(d["sim_time_s"] for d in runs if d["outcome"] == "reached")
        print(f"deskew {'on ' if deskew else 'off'}: reached {reached}/{len(runs)}, blocked cycles {blocked}, "
              f"collisions {sum(d['collided'] for d in runs)}, min clearance {clear:.3f} m, "
              f"time over the reached runs {time_s:.1f} s")
    return 0


def _fmt(v):
    return f"{v:.3f}" if isinstance(v, float) else str(v)


if __name__ == "__main__":
    raise SystemExit(main())
