"""PPO for the one-step SmartBSP problem: sampling paths, their log-probabilities, costs, losses.

A path is one sector row for each of the actor's columns 1..R-1 (1..4 on the paper's grid), sampled
from the column distributions; its log-probability is the sum over the columns. Its cost is the
core's cost toward the actor's normalized target, read from tables (`CostTable.build`): on a grid
whose paths a PathSet enumerates, path index = `choice_index(rows)`, cost = free_cost[target,
index] + obs * collides[grid, index], two gathers per batch; on finer grids (smartbsp.spans) the
sum of each span's curvature entry, the end's distance, and obs if any span's cells are occupied.

The clipped surrogate, written for a cost
-----------------------------------------
PPO maximises a pessimistic (lower) bound on the improvement of the *reward*,
mean(min(r * A_R, clip(r, 1-eps, 1+eps) * A_R)), with r the probability ratio of new to old policy
and A_R the reward advantage. Here the signal is a cost: A = cost - V = -A_R, and the quantity to
*minimise* is the surrogate cost, whose pessimistic bound is the *upper* one:

    loss = mean(max(r * A, clip(r, 1-eps, 1+eps) * A))      (= -mean(min(r * A_R, clip(r) * A_R)))

The published code minimises mean(min(r * A, clip(r) * A)) instead. For a path that cost more than
expected (A > 0) the update should lower r; once r < 1-eps, `max` picks the clipped (constant) term
and stops, but `min` picks r * A and keeps pushing r down without limit. For a path that cost less
(A < 0) the update should raise r; `max` stops at r > 1+eps, `min` never does. So the published
objective clips only where clipping is not needed and drops the trust region exactly where PPO
needs it: it is an unclipped policy gradient in the improving direction. `tests/training/
test_ppo_loss.py` checks a hand-made case where the two differ.
"""
from dataclasses import dataclass

import numpy as np
import torch

from smartbsp.paths import PathSet
from smartbsp.spans import SpanPaths


def cost_surrogate_loss(ratio: torch.Tensor, advantage: torch.Tensor, clip: float) -> torch.Tensor:
    """PPO's clipped surrogate for a cost advantage, to minimise: mean(max(r*A, clip(r)*A))."""
    return torch.maximum(ratio * advantage, ratio.clamp(1.0 - clip, 1.0 + clip) * advantage).mean()


def published_surrogate_loss(ratio: torch.Tensor, advantage: torch.Tensor, clip: float) -> torch.Tensor:
    """The authors' objective, mean(min(r*A, clip(r)*A)) on a cost: kept for comparison only."""
    return torch.minimum(ratio * advantage, ratio.clamp(1.0 - clip, 1.0 + clip) * advantage).mean()


SURROGATE_LOSSES = {"cost": cost_surrogate_loss, "published": published_surrogate_loss}


def column_log_probs(logits: torch.Tensor) -> torch.Tensor:
    """[..., R-1 columns, S rows] log-probabilities of columns 1..R-1 from logits [..., S rows, R columns]."""
    return torch.log_softmax(logits, dim=-2)[..., 1:].transpose(-1, -2)


def sample_choices(col_logp: torch.Tensor, samples: int, generator: torch.Generator) -> torch.Tensor:
    """Rows [N, K, S, C] drawn from column log-probs [N, K, C columns, rows] by inverse CDF (S per grid)."""
    cdf = col_logp.detach().exp().cumsum(dim=-1).unsqueeze(2)  # [N, K, 1, C, rows]
    u = torch.rand(col_logp.shape[:2] + (samples, col_logp.shape[2], 1), generator=generator, dtype=cdf.dtype)
    return (u > cdf).sum(dim=-1).clamp_(max=col_logp.shape[-1] - 1)


def path_log_prob(col_logp: torch.Tensor, choices: torch.Tensor) -> torch.Tensor:
    """[N, K, S] log-probability of each sampled path: the sum over its columns."""
    n, k, s, c = choices.shape
    table = col_logp.unsqueeze(2).expand(n, k, s, c, col_logp.shape[-1])
    return table.gather(-1, choices.unsqueeze(-1)).squeeze(-1).sum(dim=-1)


def _place(sectors: int, width: int) -> torch.Tensor:
    """Place values of `width` rows, the first most significant (smartbsp.paths.choice_index)."""
    return torch.tensor([sectors ** (width - 1 - j) for j in range(width)], dtype=torch.int64)


def path_index(choices: torch.Tensor, sectors: int = 5) -> torch.Tensor:
    """Path index (smartbsp.paths.choice_index) of rows [..., R-1]."""
    return (choices * _place(sectors, choices.shape[-1])).sum(dim=-1)


def column_entropy(col_logp: torch.Tensor) -> torch.Tensor:
    """[N, K] summed entropy of the column distributions."""
    return -(col_logp.exp() * col_logp).sum(dim=(-1, -2))


@dataclass(frozen=True)
class CostTable:
    """A PathSet's grid-independent costs and a dataset's collision table, as torch tensors.

    free_cost [K targets, P]; collides [G grids, P] (bool); obs: the collision weight."""

    free_cost: torch.Tensor
    collides: torch.Tensor
    obs: float
    sectors: int

    @staticmethod
    def build(paths: PathSet, grids: np.ndarray):
        """The table of `paths` (a PathSet, or a SpanPaths: `SpanCostTable`) on the dataset `grids`."""
        if isinstance(paths, SpanPaths):
            return SpanCostTable.build(paths, grids)
        return CostTable(torch.from_numpy(paths.free_cost.astype(np.float32)),
                         torch.from_numpy(paths.collisions(grids)), float(paths.weights.obs), paths.spec.sectors)

    def costs(self, grid_ids: torch.Tensor, choices: torch.Tensor) -> torch.Tensor:
        """[N, K, S] cost of the paths of rows `choices` [N, K, S, R-1] on grids `grid_ids` [N], actor k
        toward target k."""
        index = path_index(choices, self.sectors)
        n, k, s = index.shape
        target = torch.arange(k).view(1, k, 1)
        hit = self.collides[grid_ids.view(n, 1, 1), index]
        return self.free_cost[target, index] + self.obs * hit.to(self.free_cost.dtype)


@dataclass(frozen=True)
class SpanCostTable:
    """The per-span costs of a SpanPaths and a dataset's occupancy, for grids too fine to enumerate.

    A path's cost is dist[target, last row] + the sum over spans of curv[span][entry] + obs if any
    cell of any span's entry is occupied; `cells[span]` [E, M] lists an entry's cells, padded with
    the index of an extra always-free cell, so a batch's collisions are gathers, not a table of
    every path on every grid."""

    dist: torch.Tensor  # [K targets, S rows] weighted
    curv: tuple  # per span [E] weighted curvature cost
    cells: tuple  # per span [E, M] int64
    windows: tuple  # per span (lo, hi): the rows its entry depends on
    occupied: torch.Tensor  # [G, cells + 1] bool
    obs: float
    sectors: int

    @staticmethod
    def build(paths: SpanPaths, grids: np.ndarray) -> "SpanCostTable":
        spec = paths.spec
        cells = []
        for p in paths.pieces:
            width = max(int(p.footprint.sum(axis=1).max()), 1)
            padded = np.full((len(p.curv), width), spec.cells, dtype=np.int64)
            entry, cell = np.nonzero(p.footprint)
            slot = np.arange(len(entry)) - np.searchsorted(entry, entry)  # position within its entry
            padded[entry, slot] = cell
            cells.append(torch.from_numpy(padded))
        occupied = np.zeros((len(grids), spec.cells + 1), dtype=bool)
        occupied[:, :spec.cells] = np.asarray(grids, dtype=np.float32).reshape(len(grids), -1) < 0.5
        return SpanCostTable(torch.from_numpy((paths.weights.dist * paths.dist_cost).astype(np.float32)),
                             tuple(torch.from_numpy(p.cost.astype(np.float32)) for p in paths.pieces),
                             tuple(cells), tuple((p.lo, p.hi) for p in paths.pieces),
                             torch.from_numpy(occupied), float(paths.weights.obs), spec.sectors)

    def costs(self, grid_ids: torch.Tensor, choices: torch.Tensor) -> torch.Tensor:
        """[N, K, S] cost of the paths of rows `choices` [N, K, S, R-1] on grids `grid_ids` [N]."""
        n, k, s, _ = choices.shape
        target = torch.arange(k).view(1, k, 1)
        cost = self.dist[target, choices[..., -1]]
        occupied = self.occupied[grid_ids].view(n, 1, 1, -1).expand(n, k, s, -1)
        hit = torch.zeros((n, k, s), dtype=torch.bool)
        for (lo, hi), curv, cells in zip(self.windows, self.curv, self.cells):
            entry = path_index(choices[..., lo:hi + 1], self.sectors)
            cost = cost + curv[entry]
            hit |= occupied.gather(-1, cells[entry].view(n, k, s, -1)).any(dim=-1)
        return cost + self.obs * hit.to(cost.dtype)


def normalise(advantage: torch.Tensor) -> torch.Tensor:
    """Advantages [N, K, S] normalised per actor over the batch (zero mean, unit std), as published."""
    flat = advantage.transpose(0, 1).reshape(advantage.shape[1], -1)
    mean = flat.mean(dim=1).view(1, -1, 1)
    std = flat.std(dim=1).view(1, -1, 1) if flat.shape[1] > 1 else torch.ones_like(mean)
    return (advantage - mean) / (std + 1e-8)
