"""Check exported ONNX models against the PyTorch checkpoints they came from (exit 1 on any mismatch).

On --samples grids of each dataset (default authors, mixed and density:0.2) plus the edge cases
(all free, all occupied, every single occupied and every single free cell): max abs difference of
probs <= --tol for the five actor files and the merged graph, identical argmax actions, identical
argmax paths, and identical plans through the runtime planner (Algorithm 1, every normalized
target as the goal). --exhaustive also runs all 2^25 binary grids through the merged graph.
Every argmax disagreement is reported with its probability margins; one whose margins are both
within --tie-tol is a tie (see training/parity.py), counted apart, and does not fail.

Examples:
  smartbsp verify deploy/models --checkpoints training/pretrained
  nice smartbsp verify deploy/models --checkpoints training/pretrained --exhaustive --json parity.json
"""
import argparse
import dataclasses
import logging
import time

from smartbsp import validate as v
from smartbsp.errors import InputError

log = logging.getLogger("smartbsp.verify")

DEFAULT_DATASETS = ("authors", "mixed", "density:0.2")
MAX_LOGGED = 1000


def add_arguments(parser):
    parser.add_argument("models", metavar="MODELS", help="models folder (manifest.json + ONNX files)")
    parser.add_argument("--checkpoints", required=True, metavar="DIR", help="checkpoints folder the models came from")
    parser.add_argument("--dataset", action="append", metavar="NAME",
                        help="authors, mixed or density:P; repeat for several (default: authors, mixed, density:0.2)")
    parser.add_argument("--samples", type=v.integer(0, v.MAX_SAMPLES), default=10000,
                        help="grids per dataset (default 10000)")
    parser.add_argument("--seed", type=v.SEED, default=1, help="dataset seed (default 1)")
    parser.add_argument("--planner-samples", type=v.integer(0, v.MAX_SAMPLES), default=None, metavar="N",
                        help="grids per set run through the planner (default: all)")
    parser.add_argument("--tol", type=v.real(0.0, 1.0, lo_open=True), default=1e-5,
                        help="max abs difference of probs, in (0, 1] (default 1e-5)")
    parser.add_argument("--tie-tol", type=v.real(0.0, 1.0), default=None,
                        help="argmax differences within this probability margin on both sides are ties "
                        "(default: --tol)")
    parser.add_argument("--exhaustive", action="store_true", help="also all 2^25 binary grids (minutes)")
    parser.add_argument("--batch", type=v.integer(1, 1 << 22), default=1 << 16,
                        help="grids per batch for --exhaustive (default 2^16)")
    parser.add_argument("--limit", type=v.integer(0), default=None, help=argparse.SUPPRESS)  # first N binary grids
    parser.add_argument("--json", metavar="FILE", type=v.OUT_FILE, help="write all figures and disagreements here")


def _log_disagreement(d) -> None:
    log.warning("argmax differs%s (%s): grid %d %s actor %d column %d: torch row %d (margin %.3g), "
                "onnxruntime row %d (margin %.3g)", " [tie]" if d.tie else "", d.graph, d.grid, d.grid_text,
                d.actor, d.column, d.torch_row, d.torch_margin, d.onnx_row, d.onnx_margin)


def run(args) -> int:
    from training.checkpoints import grid_spec
    from training.checkpoints import load_actors as load_checkpoints

    from . import parity

    if args.tie_tol is None:
        args.tie_tol = args.tol
    from deploy.actors import load_actors

    actors, meta = load_checkpoints(args.checkpoints)
    spec = grid_spec(meta, f"{args.checkpoints}/checkpoint.json")  # the geometry they were trained for
    runtime = load_actors(args.models, spec)  # also checks that the manifest's grid is the checkpoints' grid
    reference = parity.torch_probs(actors)
    reference64 = parity.torch_probs(actors, double=True)
    try:
        sets = parity.dataset_sets(args.dataset or DEFAULT_DATASETS, args.samples, args.seed, spec)
    except ValueError as exc:
        raise InputError(f"--dataset: {exc}") from None
    ok = True
    report = {"models": args.models, "checkpoints": args.checkpoints, "tol": args.tol, "seed": args.seed,
              "merged_source": runtime.merged_source, "sets": []}
    logged = 0
    for name, grids in sets:
        fig = parity.compare_set(name, grids, reference, runtime, spec, args.planner_samples, args.tie_tol,
                                 reference64)
        for graph, g in fig.graphs.items():
            log.info("%-12s %6d grids, %-6s: max |probs diff| %.2e (vs float64 %.2e), argmax mismatches %d grids "
                     "(+%d ties), path mismatches %d", name, fig.grids, graph, g.max_abs_diff, g.max_abs_diff_float64,
                     g.argmax_mismatch_grids, g.tie_grids, g.path_mismatch_grids)
        log.info("%-12s torch float32 vs float64: %.2e (the float32 floor of any parity figure)", name,
                 fig.torch_float32_error)
        log.info("%-12s planner: %d plans, %d mismatches (+%d ties); closest torch call: margin %.2e, "
                 "%d exactly tied columns; %.1f s", name, fig.planner_plans, fig.planner_mismatches,
                 fig.planner_tie_plans, fig.min_torch_margin, fig.torch_ties, fig.seconds)
        for d in fig.disagreements:
            if logged < MAX_LOGGED:
                _log_disagreement(d)
            logged += 1
        ok &= fig.ok(args.tol)
        report["sets"].append(dataclasses.asdict(fig))
    if args.exhaustive and spec.shape != (parity.SECTORS, parity.RINGS):
        raise InputError(f"--exhaustive: only the 5 x 5 grid's 2^25 binary grids can be run; {args.models} "
                         f"is for a {spec.sectors} x {spec.rings} grid")
    if args.exhaustive:
        stop = parity.N_BINARY if args.limit is None else min(args.limit, parity.N_BINARY)
        log.info("exhaustive: %d binary grids through PyTorch and the merged graph, %d per batch", stop, args.batch)
        t0 = time.perf_counter()
        counter = {"n": 0}

        def on_disagreement(d):
            if counter["n"] < MAX_LOGGED:
                _log_disagreement(d)
            counter["n"] += 1

        ex = parity.exhaustive(parity.torch_probs(actors, channels_last=True), runtime, args.batch, stop,
                               on_disagreement=on_disagreement, tie_tol=args.tie_tol)
        log.info("exhaustive: %d grids in %.0f s: max |probs diff| %.2e, argmax mismatches %d grids, "
                 "ties %d grids (%d disagreeing columns in all), path mismatches %d; closest torch call: "
                 "margin %.2e, %d exactly tied columns", ex.grids, time.perf_counter() - t0, ex.max_abs_diff,
                 ex.argmax_mismatch_grids, ex.tie_grids, len(ex.disagreements), ex.path_mismatch_grids,
                 ex.min_torch_margin, ex.torch_ties)
        ok &= ex.ok(args.tol)
        report["exhaustive"] = dataclasses.asdict(ex)
    report["ok"] = bool(ok)
    if args.json:
        from smartbsp.files import write_json_atomic

        write_json_atomic(args.json, report)
        log.info("wrote %s", args.json)
    if ok:
        log.info("parity OK: %s equals %s within %g, same actions, paths and plans (ties within %g aside)",
                 args.models, args.checkpoints, args.tol, args.tie_tol)
        return 0
    log.error("parity FAILED: %s does not match %s (see above)", args.models, args.checkpoints)
    return 1
