"""Which `clutter` worlds have a way through the field itself, and which only round the outside.

The clutter generator keeps a draw when start and goal connect on its occupancy grid inflated by
the footprint clearance (twin.geometry.footprint_path_exists). That grid reaches 1 m beyond the
world's bounds, and the side walls end at x = -1 and x = 15: a way round the outside of a side wall
counts. This script closes the field's ends with two walls and checks again, for every world of
the seeds asked for. With a sweep's output (`--results`, the folder of `twin sweep --out`, or a
folder of several) it also counts the outcomes on each side: which failures had no way inside at
the generator's own clearance. docs/benchmarks.md ("Our own generators", sessions 12 and 13) has the figures.

Usage:
  python bench/clutter_inside.py --seeds 1000 3000 5000 7000 9000 --worlds 20 --results runs/clutter
"""
import argparse
import json
import logging
import sys
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from twin.generators import FOOTPRINT_CLEARANCE_M, generate  # noqa: E402
from twin.geometry import footprint_path_exists  # noqa: E402
from twin.world import Box  # noqa: E402

log = logging.getLogger("smartbsp.bench")
ENDS = tuple(Box(center=(x, 0.0), size=(0.1, 5.4)) for x in (-1.05, 15.05))  # beyond the side walls' ends


def outcomes(folder: Path) -> dict:
    """Seed -> outcome of every clutter run (result.json) below `folder`."""
    found = {}
    for path in folder.rglob("result.json"):
        result = json.loads(path.read_text())
        if str(result.get("world", "")).startswith("clutter_seed"):
            found[int(result["world"][len("clutter_seed"):])] = result["outcome"]
    return found


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1000], help="first seed of each set")
    ap.add_argument("--worlds", type=int, default=20, help="worlds per set, seeds from each --seeds on")
    ap.add_argument("--results", type=Path, help="a sweep's output folder: count its outcomes on each side")
    args = ap.parse_args(argv)
    if args.results is not None and not args.results.is_dir():
        ap.error(f"--results {args.results}: no such folder")
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    runs = outcomes(args.results) if args.results else {}
    inside, outside = [], []
    for first in args.seeds:
        for seed in range(first, first + args.worlds):
            world = generate("clutter", seed)
            closed = replace(world, obstacles=world.obstacles + ENDS)
            (inside if footprint_path_exists(closed, FOOTPRINT_CLEARANCE_M) else outside).append(seed)
    total = len(inside) + len(outside)
    log.info("clutter, %d worlds: %d with a way through the field at the generator's clearance (%.3f m), "
             "%d only round the outside or narrower", total, len(inside), FOOTPRINT_CLEARANCE_M, len(outside))
    log.info("no way inside: %s", ", ".join(map(str, outside)) or "none")
    if runs:
        for name, seeds in (("with a way inside", inside), ("without", outside)):
            ran = [s for s in seeds if s in runs]
            reached = [s for s in ran if runs[s] == "reached"]
            log.info("%s: reached %d of %d run; not reached: %s", name, len(reached), len(ran),
                     ", ".join(f"{s} ({runs[s]})" for s in ran if runs[s] != "reached") or "none")
    return 0


if __name__ == "__main__":
    sys.exit(main())
