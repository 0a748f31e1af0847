"""Training speed: our batched five-actor PPO against the published loop's per-sample style.

Ours: `training.train.train` on the `paper` preset (10,000 grids x 3 epochs, batches of 10, five
updates per batch), all five actors at once. `--fraction F` runs that share of the schedule and
extrapolates (labelled as such in the output).

Published style: a faithful re-implementation of the authors' loop for one actor (their code
trains one actor per run): per grid a forward pass on that grid alone, four `random.choices`
draws, the spline and the cost of that one path, then five updates whose log-probabilities are
gathered in a Python double loop, with separate actor and critic optimizers and backward passes.
Their per-update `print` calls are left out (that only flatters them). It runs `--published-grids`
grids and is extrapolated to the paper schedule for five actors.

Both figures are actor-grids per second: grids visited per second, times the number of actors
trained on them. Run on an idle machine:

  nice python bench/train_speed.py                 # full paper schedule for ours
  python bench/train_speed.py --fraction 0.2       # a fifth of it, extrapolated
"""
import argparse
import logging
import random
import tempfile
import time

import numpy as np
import torch

from smartbsp import bspline
from smartbsp.cost import CostWeights, end_distance, squared_curvature_integral
from smartbsp.datasets import make_grids
from smartbsp.grid import SECTORS, GridSpec, cell_of_points
from smartbsp.paths import control_points
from training.config import preset
from training.networks import Actor, Critic
from training.train import train

log = logging.getLogger("bench.train_speed")


def published_style(grids: np.ndarray, target: int, seed: int, batch_size: int = 10, updates: int = 5,
                    lr: float = 1e-3, clip: float = 0.2) -> float:
    """Seconds for one epoch of the authors' per-sample PPO loop over `grids` for one actor."""
    spec, weights = GridSpec(), CostWeights()
    goal = spec.targets()[target]
    u = bspline.sampling_matrices(101)[0]
    rng = random.Random(seed)
    torch.manual_seed(seed)
    actor, critic = Actor("paper"), Critic()
    actor_optim = torch.optim.Adam(actor.parameters(), lr=lr)
    critic_optim = torch.optim.Adam(critic.parameters(), lr=lr)
    order = np.random.default_rng(seed).permutation(len(grids))
    t0 = time.perf_counter()
    for start in range(0, len(grids) - batch_size + 1, batch_size):
        batch = torch.from_numpy(grids[order[start:start + batch_size]])
        batch_actions, batch_log_probs, batch_cost = [], [], []
        for i in range(batch.shape[0]):  # rollout, one grid at a time
            grid = batch[i]
            dist_map = actor(grid.view(1, 1, 5, 5)).detach().numpy()
            actions, log_probs = [], []
            for col in range(4):
                column = dist_map[0, :, col + 1]
                action = rng.choices(range(SECTORS), column)[0]
                actions.append(action)
                log_probs.append(np.log(column[action]))
            points, curvature, speed = bspline.sample(control_points(np.array(actions), spec), 101)
            row, colm, inside = cell_of_points(points, spec)
            collides = bool((grid.numpy()[row, colm] < 0.5).any())
            cost = (weights.dist * end_distance(points, goal) + weights.curv
                    * squared_curvature_integral(curvature, speed, u) + weights.obs * collides)
            batch_cost.append(float(cost))
            batch_actions.append(actions)
            batch_log_probs.append(float(np.sum(log_probs)))
        cost_t = torch.tensor(batch_cost, dtype=torch.float32)
        actions_t = torch.tensor(batch_actions, dtype=torch.int64)
        old_log_probs = torch.tensor(batch_log_probs, dtype=torch.float32)
        x = batch.view(-1, 1, 5, 5)
        advantage = cost_t - critic(x).squeeze().detach()
        advantage = (advantage - advantage.mean()) / (advantage.std() + 1e-10)
        for _ in range(updates):
            value = critic(x).squeeze()
            dist_map = actor(x)
            current = []
            for ii in range(actions_t.shape[0]):
                logp = 0
                for jj in range(actions_t.shape[1]):
                    logp = logp + torch.log(dist_map[ii, :, jj + 1][actions_t[ii, jj]])
                current.append(logp)
            ratios = torch.exp(torch.stack(current) - old_log_probs)
            surr1 = ratios * advantage
            surr2 = torch.clamp(ratios, 1 - clip, 1 + clip) * advantage
            actor_loss = torch.max(surr1, surr2).mean()  # the corrected bound; same cost as their min
            critic_loss = torch.nn.MSELoss()(value, cost_t)
            actor_optim.zero_grad()
            actor_loss.backward(retain_graph=True)
            actor_optim.step()
            critic_optim.zero_grad()
            critic_loss.backward()
            critic_optim.step()
    return time.perf_counter() - t0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fraction", type=float, default=1.0, help="share of the paper schedule to run (ours)")
    parser.add_argument("--published-grids", type=int, default=1000, help="grids for the published-style loop")
    parser.add_argument("--threads", type=int, default=1, help="torch threads for both")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    torch.set_num_threads(args.threads)
    paper = preset("paper")
    cfg = paper.replace(grids=max(paper.batch_size, int(round(paper.grids * args.fraction))))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        train(cfg, tmp, eval_grids=0, threads=args.threads)
        ours_s = time.perf_counter() - t0
    ours_rate = cfg.grids_seen * SECTORS / ours_s
    paper_visits = paper.grids_seen * SECTORS
    grids = make_grids("authors", args.published_grids, paper.seed)
    pub_s = published_style(grids, target=2, seed=paper.seed)
    pub_rate = (len(grids) // paper.batch_size) * paper.batch_size / pub_s
    label = "measured" if args.fraction == 1.0 else f"extrapolated from {args.fraction:g} of it"
    print(f"paper schedule: {paper.grids} grids x {paper.epochs} epochs, batch {paper.batch_size}, "
          f"{paper.updates} updates/batch, 5 actors; torch threads {args.threads}")
    print(f"ours (batched 5 actors): {ours_rate:8.0f} actor-grids/s; paper schedule, 5 actors: "
          f"{paper_visits / ours_rate:7.1f} s ({label})")
    print(f"published style (1 actor): {pub_rate:6.0f} actor-grids/s; paper schedule, 5 actors: "
          f"{paper_visits / pub_rate:7.1f} s (extrapolated from {len(grids)} grids)")
    print(f"ratio: {ours_rate / pub_rate:.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
