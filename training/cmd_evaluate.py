"""Measure a planner on seeded grid datasets: per-actor success rate and cost gap to the optimum.

Success is the paper's Table 2 metric: the argmax (or optimal) path has no sample inside an
occupied cell. `--planner exact` scores all 625 paths; `--models DIR` runs ONNX actors under
onnxruntime; `--checkpoints DIR` runs trained PyTorch actors. Writes a JSON file with `--json`.

The grid geometry (which decides every path's cells) is the one the models or checkpoints were
trained for (their manifest's or checkpoint.json's `grid`, its size included); the exact planner
uses `--fov-deg`, `--range-m`, `--sectors` and `--rings` (default the paper's 100 deg / 3.0 m,
5 x 5; on grids too fine to enumerate it is the dynamic programme of smartbsp.spans). Flags that
contradict trained actors are refused.

Examples:
  smartbsp evaluate --planner exact --dataset authors --samples 10000 --seed 1 --json exact.json
  smartbsp evaluate --models deploy/models --dataset mixed --samples 10000 --seed 1
  smartbsp evaluate --planner exact --fov-deg 120 --range-m 0.8 --dataset authors --seed 1
  smartbsp evaluate --models deploy/models_7x7 --dataset authors --samples 2000
"""
import logging

from smartbsp import validate as v
from smartbsp.errors import InputError
from smartbsp.files import write_json_atomic

log = logging.getLogger("smartbsp.evaluate")
MAX_INFLATION_M = 10.0


def add_arguments(parser):
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--planner", choices=["exact"], help="a planner that needs no model files")
    which.add_argument("--models", metavar="DIR", help="ONNX models folder (manifest.json + actor_k.onnx)")
    which.add_argument("--checkpoints", metavar="DIR", help="PyTorch checkpoints folder from `smartbsp train`")
    parser.add_argument("--dataset", action="append", metavar="NAME",
                        help="authors, mixed or density:P; repeat for several (default: authors)")
    parser.add_argument("--samples", type=v.integer(1, v.MAX_SAMPLES), default=10000,
                        help="grids per dataset (default 10000)")
    parser.add_argument("--seed", type=v.SEED, default=1, help="dataset seed (default 1; training uses 7)")
    parser.add_argument("--cost", default="paper", choices=["paper", "authors"], help="cost preset")
    parser.add_argument("--inflation", type=v.real(0.0, MAX_INFLATION_M), default=0.0,
                        help=f"collision inflation, metres, in [0, {MAX_INFLATION_M:g}] (default 0)")
    parser.add_argument("--fov-deg", type=v.FOV_DEG, default=None,
                        help="grid field of view (default: the models' or checkpoints' grid, else 100)")
    parser.add_argument("--range-m", type=v.POSITIVE, default=None,
                        help="grid range (default: the models' or checkpoints' grid, else 3.0)")
    parser.add_argument("--sectors", type=v.integer(2, 64), default=None,
                        help="grid sectors (default: the models' or checkpoints' grid, else 5)")
    parser.add_argument("--rings", type=v.integer(3, 64), default=None,
                        help="grid rings (default: the models' or checkpoints' grid, else 5)")
    parser.add_argument("--json", metavar="FILE", type=v.OUT_FILE, help="write the results here")


def _spec(args):
    """The grid geometry: the trained actors', or the flags' (missing flags: the paper's)."""
    from smartbsp.grid import GridSpec

    trained = None
    if args.models:
        from deploy.actors import models_grid

        trained = models_grid(args.models)
    elif args.checkpoints:
        from training.checkpoints import grid_spec, read_meta

        trained = grid_spec(read_meta(args.checkpoints), f"{args.checkpoints}/checkpoint.json")
    base = trained or GridSpec()
    flags = {name: getattr(args, name) for name in ("fov_deg", "range_m", "sectors", "rings")
             if getattr(args, name) is not None}
    try:
        spec = base.replace(**flags)
    except ValueError as exc:
        raise InputError(f"--fov-deg/--range-m/--sectors/--rings: {exc}") from None
    if trained is not None and not trained.matches(spec.to_dict()):
        raise InputError(f"{args.models or args.checkpoints}: trained for grid {trained.to_dict()}, but "
                         f"--fov-deg/--range-m/--sectors/--rings ask for {spec.to_dict()}")
    return spec


def _planner(args, spec):
    from smartbsp.evaluation import actor_planner

    if args.models:
        from deploy.actors import load_actors

        return "models", actor_planner(load_actors(args.models, spec).probs)
    from training.checkpoints import load_policy

    return "checkpoints", actor_planner(load_policy(args.checkpoints))


def run(args) -> int:
    from smartbsp.cost import CostWeights
    from smartbsp.datasets import make_grids
    from smartbsp.evaluation import evaluate, exact_planner
    from smartbsp.spans import paths_for

    spec = _spec(args)
    paths = paths_for(spec, CostWeights.preset(args.cost), inflation=args.inflation)
    if args.planner == "exact":
        kind, planner = "exact", exact_planner(paths)
    else:
        kind, planner = _planner(args, spec)
    results = {"planner": kind, "models": args.models or args.checkpoints, "seed": args.seed,
               "cost": paths.weights.to_dict(), "grid": spec.to_dict(), "inflation": args.inflation,
               "datasets": {}}
    for name in args.dataset or ["authors"]:
        try:
            grids = make_grids(name, args.samples, args.seed, spec)
        except ValueError as exc:
            raise InputError(f"--dataset: {exc}") from None
        res = evaluate(planner, grids, paths)
        results["datasets"][name] = res
        rates = " ".join(f"{a['success_rate']:.4f}" for a in res["actors"])
        log.info("%s on %s (%d grids, fov %g deg / range %g m, %dx%d): success per actor %s, feasible %.4f, "
                 "mean cost gap %.3f, %.2f us/grid", kind, name, args.samples, spec.fov_deg, spec.range_m,
                 spec.sectors, spec.rings, rates, res["feasible_fraction"],
                 sum(a["mean_cost_gap"] for a in res["actors"]) / spec.sectors, res["time_per_grid_us"])
    if args.json:
        write_json_atomic(args.json, results)
        log.info("wrote %s", args.json)
    return 0
