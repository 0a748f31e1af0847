"""Actor and critic networks of SmartBSP (the published architecture and its variants).

Actor, `paper` variant: pad with 1 (free), 3x3 conv 1->20, ReLU, pad with 1, 3x3 conv 20->1,
ReLU, softmax over the 5 rows of each column: 381 parameters. The published code's final ReLU
forces the logits to be non-negative; the `linear` variant drops it (same parameters).

`layers` counts the 3x3 convolutions (2 = published). Two 3x3 layers see a 5x5 window, so the
logit of column 1 cannot see column 4, nor row 0 rows 3 and 4; three layers (7x7) let every
column's decision see the far rings (docs/training.md has the measurements). Hidden layers are
all `channels` wide and pad with 1 too; layer k is the attribute `conv{k}`, so the published
two-layer state dicts keep their keys.
"""
import torch
import torch.nn.functional as F
from torch import nn

ACTOR_VARIANTS = ("paper", "linear")


class Actor(nn.Module):
    """grid [N,1,S,R] (1 free, 0 occupied) -> probs [N,S,R], each column a softmax over rows (any grid
    shape: the weights do not depend on it; 5 x 5 for the paper)."""

    def __init__(self, variant: str = "paper", channels: int = 20, layers: int = 2):
        super().__init__()
        if variant not in ACTOR_VARIANTS:
            raise ValueError(f"unknown actor variant {variant!r}; choose from {ACTOR_VARIANTS}")
        if layers < 2:
            raise ValueError(f"an actor needs at least 2 conv layers, got {layers}")
        self.variant = variant
        self.channels = channels
        self.layers = layers
        widths = [1] + [channels] * (layers - 1) + [1]
        for k in range(layers):
            self.add_module(f"conv{k + 1}", nn.Conv2d(widths[k], widths[k + 1], 3))

    def convs(self):
        return [getattr(self, f"conv{k + 1}") for k in range(self.layers)]

    def logits(self, grid: torch.Tensor) -> torch.Tensor:
        h = grid
        for k, conv in enumerate(self.convs()):
            h = conv(F.pad(h, (1, 1, 1, 1), value=1.0))
            if k < self.layers - 1:
                h = F.relu(h)
        z = h[:, 0]
        return F.relu(z) if self.variant == "paper" else z

    def forward(self, grid: torch.Tensor) -> torch.Tensor:
        return torch.softmax(self.logits(grid), dim=1)


class Critic(nn.Module):
    """grid [N,1,5,5] -> expected cost [N]: the actor's conv layers (10 channels), then 25-128-128-128-1."""

    def __init__(self, channels: int = 10, hidden: int = 128):
        super().__init__()
        self.conv1 = nn.Conv2d(1, channels, 3)
        self.conv2 = nn.Conv2d(channels, 1, 3)
        self.mlp = nn.Sequential(
            nn.Linear(25, hidden), nn.ReLU(),
            nn.Linear(hidden, hidden), nn.ReLU(),
            nn.Linear(hidden, hidden), nn.ReLU(),
            nn.Linear(hidden, 1),
        )

    def forward(self, grid: torch.Tensor) -> torch.Tensor:
        h = F.relu(self.conv1(F.pad(grid, (1, 1, 1, 1), value=1.0)))
        h = F.relu(self.conv2(F.pad(h, (1, 1, 1, 1), value=1.0)))
        return self.mlp(h.flatten(1))[:, 0]
