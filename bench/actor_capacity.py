"""What each actor architecture can reach on `authors` when sampling noise is taken out of training.

`authors` has only 125 distinct grids (one occupied row in each of columns 2, 3, 4), so the exact
expected cost of an actor's path distribution, sum over all 625 paths of P(path) * cost, can be
minimised with full-batch gradients over all of them. What an architecture cannot reach this way,
PPO will not reach either. Prints the grid-level success per actor (argmax path collision-free)
and the largest logit, for each architecture given.

Usage:
  python bench/actor_capacity.py                       # 2x64, 3x16 and 3x32, without and with the penalty
  python bench/actor_capacity.py --arch 3x16 --penalty 0.1 --steps 3000
"""
import argparse
import itertools
import logging

import numpy as np
import torch

from smartbsp.paths import PathSet, choice_index, probs_to_choices
from training.bank import ActorBank
from training.ppo import column_log_probs

log = logging.getLogger("smartbsp.bench")


def authors_grids() -> np.ndarray:
    grids = np.ones((125, 5, 5), np.float32)
    for i, rows in enumerate(itertools.product(range(5), repeat=3)):
        grids[i, list(rows), [2, 3, 4]] = 0.0
    return grids


def fit(layers: int, channels: int, penalty: float, steps: int, seed: int, paths: PathSet, grids) -> dict:
    bank = ActorBank("linear", channels, 5, torch.Generator().manual_seed(seed), layers)
    x = torch.from_numpy(grids).reshape(-1, 1, 5, 5)
    cost = torch.stack([torch.from_numpy(paths.costs(grids, k).astype(np.float32)) for k in range(5)], 1)
    optim = torch.optim.Adam(bank.parameters(), lr=3e-3)
    for _ in range(steps):
        logits = bank.logits(x)
        p = column_log_probs(logits).exp()  # [125, 5 actors, 4 columns, 5 rows]
        path_p = torch.einsum("nka,nkb,nkc,nkd->nkabcd", *p.unbind(2)).reshape(125, 5, 625)
        loss = (path_p * cost).sum(-1).mean() + penalty * logits.pow(2).mean()
        optim.zero_grad()
        loss.backward()
        optim.step()
    with torch.no_grad():
        probs = bank(x).numpy()
        max_logit = float(bank.logits(x).abs().max())
    index = choice_index(probs_to_choices(probs)).T  # [5 actors, 125]
    success = [float(1.0 - paths.cost_of(grids, index[k], k)[1].mean()) for k in range(5)]
    return {"success": success, "max_logit": max_logit, "expected_cost": float(loss.detach())}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--arch", action="append", help="LAYERSxCHANNELS, repeatable (default 2x64, 3x16, 3x32)")
    parser.add_argument("--penalty", type=float, action="append", help="logit penalty, repeatable (default 0, 0.1)")
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    torch.set_num_threads(1)
    paths, grids = PathSet(), authors_grids()
    log.info("%-6s %-8s %-40s %9s %14s", "arch", "penalty", "success per actor (125 grids)", "max logit",
             "expected cost")
    for arch in args.arch or ["2x64", "3x16", "3x32"]:
        layers, channels = (int(v) for v in arch.split("x"))
        for penalty in args.penalty or [0.0, 0.1]:
            r = fit(layers, channels, penalty, args.steps, args.seed, paths, grids)
            log.info("%-6s %-8g %-40s %9.1f %14.2f", arch, penalty, " ".join(f"{s:.3f}" for s in r["success"]),
                     r["max_logit"], r["expected_cost"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
