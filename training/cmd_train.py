"""Train the SmartBSP actors (one per target sector) with PPO and write a checkpoints folder.

A preset gives every hyperparameter (`paper`: the published schedule; `default`: the shipped one,
see docs/training.md); any field can then be overridden. An interrupted run resumes from its last
checkpoint when started again with the same arguments.

Examples:
  smartbsp train --out runs/default
  smartbsp train --out runs/paper --preset paper --seed 8 --variant linear
  smartbsp train --out training/pretrained_fov120_r80cm --fov-deg 120 --range-m 0.8   # another sensor
  smartbsp train --out runs/grid9x9 --sectors 9 --rings 9 --layers 5   # a finer grid (docs/training.md)
  smartbsp evaluate --checkpoints runs/default --dataset authors --dataset mixed --dataset density:0.2
"""
import dataclasses
import logging

from smartbsp import validate as v
from smartbsp.errors import InputError

log = logging.getLogger("smartbsp.train")

# TrainConfig field -> (argparse type, checked as parsed; help); every field is settable.
_FLAGS = {
    "seed": (v.SEED, "seed of the dataset, initial weights and sampling"),
    "dataset": (str, "training grids: authors, mixed or density:P"),
    "grids": (v.integer(1, 10_000_000), "number of training grids"),
    "epochs": (v.COUNT, "passes over the training grids"),
    "batch_size": (v.COUNT, "grids per PPO batch"),
    "samples_per_grid": (v.COUNT, "paths sampled per grid and actor in a batch"),
    "updates": (v.COUNT, "Adam steps per batch"),
    "lr": (v.POSITIVE, "Adam learning rate (actor and critic)"),
    "lr_schedule": (str, "constant or linear (decay to 0)"),
    "clip": (v.real(0.0, 1.0, lo_open=True, hi_open=True), "PPO clip epsilon, in (0, 1)"),
    "entropy_coef": (v.NON_NEGATIVE, "column-entropy bonus weight"),
    "surrogate": (str, "cost (correct clipped bound) or published (the authors' min, for comparison)"),
    "variant": (str, "actor variant: paper (final ReLU) or linear"),
    "channels": (v.integer(1, 1024), "actor hidden channels"),
    "layers": (v.integer(2, 64), "actor 3x3 conv layers (2 = the paper)"),
    "logit_penalty": (v.NON_NEGATIVE, "weight of the actors' mean squared logit (keeps them trainable)"),
    "critic_channels": (v.integer(1, 1024), "critic conv channels"),
    "critic_hidden": (v.integer(1, 65536), "critic hidden width"),
    "cost": (str, "cost weights preset: paper or authors"),
    "checkpoint_every": (v.COUNT, "batches between resumable checkpoints"),
    "fov_deg": (v.FOV_DEG, "grid geometry: the sensor's field of view in degrees (the paper's 100)"),
    "range_m": (v.POSITIVE, "grid geometry: the sensor's range in metres (the paper's 3.0)"),
    "sectors": (v.integer(2, 64), "grid size: sectors, one actor each (the paper's 5)"),
    "rings": (v.integer(3, 64), "grid size: rings (the paper's 5); S^(R-1) paths, scored per span beyond 20,000"),
}


def add_arguments(parser):
    from .config import PRESETS

    parser.add_argument("--out", required=True, metavar="DIR", type=v.OUT_DIR, help="checkpoints folder to write")
    parser.add_argument("--preset", default="default", choices=sorted(PRESETS),
                        help="hyperparameter preset (default: default)")
    for name, (kind, text) in _FLAGS.items():
        parser.add_argument("--" + name.replace("_", "-"), dest=name, type=kind, default=None,
                            help=text + " (default: the preset's)")
    parser.add_argument("--threads", type=v.integer(1, 1024), default=1,
                        help="torch CPU threads (default 1: fastest for these tiny tensors)")
    parser.add_argument("--restart", action="store_true",
                        help="discard an unfinished or finished run in --out instead of resuming it")
    parser.add_argument("--keep-state", action="store_true",
                        help="keep the resumable train_state.pt (optimizer, critic) after the run")
    parser.add_argument("--eval-grids", type=v.integer(0, v.MAX_SAMPLES), default=2000,
                        help="held-out authors grids scored into checkpoint.json (0 to skip)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def config_from_args(args):
    from .config import preset

    base = preset(args.preset)
    changes = {name: getattr(args, name) for name in _FLAGS if getattr(args, name, None) is not None}
    try:
        return dataclasses.replace(base, **changes)
    except ValueError as exc:
        raise InputError(str(exc)) from None


def run(args) -> int:
    from .train import train

    cfg = config_from_args(args)
    log.info("preset %s: %s", args.preset, cfg)
    out = train(cfg, args.out, progress=not args.no_progress, restart=args.restart,
                keep_state=args.keep_state, eval_grids=args.eval_grids, extra_meta={"preset": args.preset},
                threads=args.threads)
    from .checkpoints import read_meta

    heldout = read_meta(out).get("metrics", {}).get("heldout")
    if heldout:
        log.info("held-out authors success per actor: %s",
                 " ".join(f"{s:.4f}" for s in heldout["success_rate"]))
    log.info("wrote %s", out)
    return 0
