"""PPO for the one-step SmartBSP problem: sampling paths, their log-probabilities, costs, losses.

A path is one sector row for each of the actor's columns 1..4, sampled from the four column
distributions; its log-probability is the sum of the four. Its cost is the core's cost toward the
actor's normalized target, read from the PathSet's tables: path index = `choice_index(rows)`, cost
= free_cost[target, index] + obs * collides[grid, index]. A whole batch's costs are two gathers.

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

from smartbsp.grid import RINGS, SECTORS
from smartbsp.paths import PathSet

COLUMNS = RINGS - 1  # actor columns 1..4 are the choices; column 0 is not used
_PLACE = torch.tensor([SECTORS ** (COLUMNS - 1 - j) for j in range(COLUMNS)], dtype=torch.int64)


def cost_surrogate_loss(ratio: torch.Tensor, advantage: torch.Tensor, clip: float) -> torch.Tensor:
    """PPO's clipped surrogate for a cost advantage, to minimise: mean(max(r*A, clip(r)*A))."""
    return torch.maximum(ratio * advantage, ratio.clamp(1.0 - clip, 1.0 + clip) * advantage).mean()


def published_surrogate_loss(ratio: torch.Tensor, advantage: torch.Tensor, clip: float) -> torch.Tensor:
    """The authors' objective, mean(min(r*A, clip(r)*A)) on a cost: kept for comparison only."""
    return torch.minimum(ratio * advantage, ratio.clamp(1.0 - clip, 1.0 + clip) * advantage).mean()


SURROGATE_LOSSES = {"cost": cost_surrogate_loss, "published": published_surrogate_loss}


def column_log_probs(logits: torch.Tensor) -> torch.Tensor:
    """[..., 4 columns, 5 rows] log-probabilities of columns 1..4 from logits [..., 5 rows, 5 columns]."""
    return torch.log_softmax(logits, dim=-2)[..., 1:].transpose(-1, -2)


def sample_choices(col_logp: torch.Tensor, samples: int, generator: torch.Generator) -> torch.Tensor:
    """Rows [N, K, S, 4] drawn from column log-probs [N, K, 4, 5] by inverse CDF (S per grid)."""
    cdf = col_logp.detach().exp().cumsum(dim=-1).unsqueeze(2)  # [N, K, 1, 4, 5]
    u = torch.rand(col_logp.shape[:2] + (samples, COLUMNS, 1), generator=generator, dtype=cdf.dtype)
    return (u > cdf).sum(dim=-1).clamp_(max=SECTORS - 1)


def path_log_prob(col_logp: torch.Tensor, choices: torch.Tensor) -> torch.Tensor:
    """[N, K, S] log-probability of each sampled path: the sum over its four columns."""
    n, k, s, c = choices.shape
    table = col_logp.unsqueeze(2).expand(n, k, s, c, SECTORS)
    return table.gather(-1, choices.unsqueeze(-1)).squeeze(-1).sum(dim=-1)


def path_index(choices: torch.Tensor) -> torch.Tensor:
    """Path index (smartbsp.paths.choice_index) of rows [..., 4]."""
    return (choices * _PLACE).sum(dim=-1)


def column_entropy(col_logp: torch.Tensor) -> torch.Tensor:
    """[N, K] summed entropy of the four column distributions."""
    return -(col_logp.exp() * col_logp).sum(dim=(-1, -2))


@dataclass(frozen=True)
class CostTable:
    """The PathSet's grid-independent costs and a dataset's collision table, as torch tensors.

    free_cost [K targets, 625]; collides [G grids, 625] (bool); obs: the collision weight.
    """

    free_cost: torch.Tensor
    collides: torch.Tensor
    obs: float

    @classmethod
    def build(cls, paths: PathSet, grids: np.ndarray) -> "CostTable":
        return cls(torch.from_numpy(paths.free_cost.astype(np.float32)),
                   torch.from_numpy(paths.collisions(grids)), float(paths.weights.obs))

    def costs(self, grid_ids: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
        """[N, K, S] cost of path `index` [N, K, S] on grids `grid_ids` [N], actor k toward target k."""
        n, k, s = index.shape
        target = torch.arange(k).view(1, k, 1)
        hit = self.collides[grid_ids.view(n, 1, 1), index]
        return self.free_cost[target, index] + self.obs * hit.to(self.free_cost.dtype)


def normalise(advantage: torch.Tensor) -> torch.Tensor:
    """Advantages [N, K, S] normalised per actor over the batch (zero mean, unit std), as published."""
    flat = advantage.transpose(0, 1).reshape(advantage.shape[1], -1)
    mean = flat.mean(dim=1).view(1, -1, 1)
    std = flat.std(dim=1).view(1, -1, 1) if flat.shape[1] > 1 else torch.ones_like(mean)
    return (advantage - mean) / (std + 1e-8)
