"""Planning-cycle latency, side by side: onnxruntime runtime, the same pipeline with PyTorch eager, exact planner.

A cycle is a 360-beam LaserScan in and the planned path out (`deploy.cmd_bench.plan_cycle`: scan to
points, then `deploy.planner.Planner.plan`, Algorithm 1 with its fallbacks). The three pipelines run
the same planner on the same scans; only the actors differ: the merged ONNX graph under onnxruntime
(one call for five actors), the five PyTorch actors in eager mode (five forward calls, as
`training.checkpoints.load_policy` runs them), or no actors (the exact planner over all 625 paths).
One thread each (torch.set_num_threads(1), onnxruntime intra_op_num_threads=1), pinned to one core
with --cpu. Prints p50/p99 over --cycles cycles and ratios to onnxruntime; docs/benchmarks.md keeps
the last figures ("## Planner latency").

Usage:
  nice -n -5 taskset -c 1 /work/venv/bin/python bench/plan_latency.py --cpu 1
  /work/venv/bin/python bench/plan_latency.py --models deploy/models --checkpoints training/pretrained
"""
import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np
import torch

from deploy import cmd_bench
from deploy.actors import DEFAULT_MODELS, load_actors
from smartbsp.grid import RINGS, SECTORS, GridSpec

log = logging.getLogger("smartbsp.bench")
REPO = Path(__file__).resolve().parents[1]


class TorchActors:
    """The five PyTorch actors behind the planner's `probs(grids) -> [N, 5, 5, 5]` interface, eager mode."""

    def __init__(self, actors):
        self.actors = [a.eval() for a in actors]

    def probs(self, grids: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(np.ascontiguousarray(grids, dtype=np.float32).reshape(-1, 1, SECTORS, RINGS))
        with torch.inference_mode():
            return torch.stack([a(x) for a in self.actors], dim=1).numpy()


def torch_actors(checkpoints):
    from training.checkpoints import load_actors as load_checkpoints
    from training.networks import Actor

    if checkpoints is None:
        default = REPO / "training" / "pretrained"
        if (default / "checkpoint.json").is_file():
            checkpoints = default
    if checkpoints is None:
        log.warning("no checkpoints given and training/pretrained missing: PyTorch runs random-init actors "
                    "(the same network, so the same latency)")
        torch.manual_seed(0)
        return TorchActors([Actor() for _ in range(SECTORS)]), "random init"
    actors, _ = load_checkpoints(checkpoints)
    return TorchActors(actors), str(checkpoints)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--models", default=str(DEFAULT_MODELS), help="models folder (default: deploy/models)")
    parser.add_argument("--checkpoints", default=None, help="checkpoints for the PyTorch pipeline "
                        "(default: training/pretrained)")
    parser.add_argument("--cycles", type=int, default=10000)
    parser.add_argument("--scans", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cpu", type=int, default=None, help="pin to this CPU")
    parser.add_argument("--json", default=None, help="write the figures here")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    cmd_bench.pin_cpu(args.cpu)
    torch.set_num_threads(1)
    spec = GridSpec()
    onnx_actors = load_actors(args.models, spec, threads=1)
    eager, source = torch_actors(args.checkpoints)
    scans = cmd_bench.make_scans(args.scans, args.seed)
    pipelines = [cmd_bench.planner_pipeline("onnxruntime", onnx_actors, spec),
                 cmd_bench.planner_pipeline("pytorch eager", eager, spec),
                 cmd_bench.planner_pipeline("exact (625 paths)", None, spec),
                 cmd_bench.actors_pipeline("onnxruntime actors only", onnx_actors, spec, scans),
                 cmd_bench.actors_pipeline("pytorch actors only", eager, spec, scans)]
    results = cmd_bench.measure(pipelines, scans, args.cycles)
    log.info("models %s; PyTorch %s (torch %s, 1 thread)", onnx_actors.folder, source, torch.__version__)
    cmd_bench.report(results, "onnxruntime", args.cycles)
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": cmd_bench.machine(), "models": str(onnx_actors.folder),
                                               "torch_actors": source,
                                               "results": [r.to_dict() for r in results]}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
