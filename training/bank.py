"""Five actors (and five critics) as one batched model, so one forward and one Adam step train all.

The five SmartBSP actors share the architecture and differ only in their weights and target. An
`ActorBank` keeps the conv weights of K actors stacked (conv1 [K*C,1,3,3], conv2 [K,C,3,3], i.e.
grouped convolutions with `groups=K`) and computes them as matrix products: on a 5x5 grid padded
with 1, a 3x3 convolution is a fixed linear map, so each layer is (weights @ a constant 0/1 tap
table) applied to the 25 interior cells plus a bias from the taps that read the padding. That is
2.5x faster than mkldnn's grouped convolution for these tiny tensors (forward and backward), and
equals K separate `Actor` modules (tested to 1e-6). The C -> C layers of deeper actors would be
[C*25, C*25] matrices per actor; those run as one grouped convolution instead, which is 3x faster
at 32 channels. Adam is element-wise, so summing the K losses
and taking one step updates each actor as its own optimizer would.

`CriticBank` does the same for the critics: the two convolutions, then the 25-128-128-128-1
layers as batched matrix products over stacked [K, in, out] weights.

Initial weights follow PyTorch's default for Conv2d/Linear, U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for
weights and biases, drawn from an explicit torch.Generator.
"""
import functools
import math

import torch
import torch.nn.functional as F
from torch import nn

from smartbsp.grid import SECTORS

from .networks import ACTOR_VARIANTS, Actor


def _uniform(shape, fan_in: int, generator: torch.Generator) -> nn.Parameter:
    bound = 1.0 / math.sqrt(fan_in)
    return nn.Parameter((torch.rand(shape, generator=generator, dtype=torch.float32) * 2.0 - 1.0) * bound)


@functools.lru_cache(maxsize=8)
def _tap_tables(rows: int = 5, cols: int = 5):
    """(S [9, M*M], P [9, M]) with M = rows * cols cells: tap t of output cell p reads interior cell q
    (S[t, q*M+p] = 1) or the padding (P[t, p] = 1), for a 3x3 kernel over the grid padded by one cell."""
    m = rows * cols
    s = torch.zeros(9, m, m)
    pad = torch.zeros(9, m)
    for p in range(m):
        r, c = divmod(p, cols)
        for t in range(9):
            rr, cc = r + t // 3 - 1, c + t % 3 - 1
            if 0 <= rr < rows and 0 <= cc < cols:
                s[t, rr * cols + cc, p] = 1.0
            else:
                pad[t, p] = 1.0
    return s.reshape(9, -1), pad


def _conv_first(x: torch.Tensor, w: torch.Tensor, b: torch.Tensor, shape) -> torch.Tensor:
    """Grouped 3x3 conv of grid x [N, M] (M cells of a grid of `shape`, one input channel shared by
    all groups), padded with 1: w [J, 1, 3, 3], b [J] -> [N, J, M]."""
    taps, pad_taps = _tap_tables(*shape)
    m = x.shape[1]
    w9 = w.reshape(w.shape[0], 9)
    dense = (w9 @ taps).view(-1, m, m).transpose(0, 1).reshape(m, -1)
    bias = (w9 @ pad_taps + b.view(-1, 1)).reshape(1, -1)
    return torch.addmm(bias, x, dense).view(x.shape[0], w.shape[0], m)


def _conv_grouped(h: torch.Tensor, w: torch.Tensor, b: torch.Tensor, shape) -> torch.Tensor:
    """Grouped 3x3 conv, one output channel per group, input padded with 1:
    h [K, N, C*M] (group k's C channels), w [K, C, 3, 3], b [K] -> [K, N, M]."""
    taps, pad_taps = _tap_tables(*shape)
    k, c = w.shape[0], w.shape[1]
    m = shape[0] * shape[1]
    w9 = w.reshape(k * c, 9)
    dense = (w9 @ taps).view(k, c * m, m)
    bias = (w9 @ pad_taps).view(k, c, m).sum(dim=1) + b.view(k, 1)
    return torch.baddbmm(bias.unsqueeze(1), h, dense)


def _conv_body(grid: torch.Tensor, w1, b1, w2, b2, groups: int, hidden=()) -> torch.Tensor:
    """conv1 (1 -> C per group), ReLU, [hidden C -> C convs, ReLU,] last conv (C -> 1 per group):
    grid [N,1,S,R] -> [K, N, S*R]. `hidden` holds (weight [K*C, C, 3, 3], bias [K*C]) pairs."""
    n = grid.shape[0]
    shape = tuple(grid.shape[-2:])
    m = shape[0] * shape[1]
    h = F.relu(_conv_first(grid.reshape(n, m), w1, b1, shape))  # [N, K*C, M]
    for w, b in hidden:
        # a C -> C layer is 800x800 per actor as a dense matrix: grouped conv is 3x faster here
        x = F.pad(h.view(n, -1, *shape), (1, 1, 1, 1), value=1.0)
        h = F.relu(F.conv2d(x, w, b, groups=groups)).view(n, -1, m)
    h = h.view(n, groups, -1).transpose(0, 1)  # [K, N, C*M]
    return _conv_grouped(h, w2, b2, shape)


class ActorBank(nn.Module):
    """K actors: grid [N,1,S,R] -> logits [N, K, S rows, R columns] (all actors see the same grids;
    any grid shape, 5 x 5 for the paper).

    Weights: w1/b1 the first layer, hidden_w/hidden_b the C -> C layers (none for two layers),
    w2/b2 the last layer (the names of the published two-layer bank)."""

    def __init__(self, variant: str = "paper", channels: int = 20, actors: int = SECTORS,
                 generator: torch.Generator = None, layers: int = 2):
        super().__init__()
        if variant not in ACTOR_VARIANTS:
            raise ValueError(f"unknown actor variant {variant!r}; choose from {ACTOR_VARIANTS}")
        if layers < 2:
            raise ValueError(f"an actor needs at least 2 conv layers, got {layers}")
        if generator is None:
            generator = torch.Generator().manual_seed(0)
        self.variant = variant
        self.channels = channels
        self.actors = actors
        self.layers = layers
        k, c = actors, channels
        # drawn in layer order, so a two-layer bank gets the same weights as before `layers` existed
        self.w1 = _uniform((k * c, 1, 3, 3), 9, generator)
        self.b1 = _uniform((k * c,), 9, generator)
        self.hidden_w = nn.ParameterList()
        self.hidden_b = nn.ParameterList()
        for _ in range(layers - 2):
            self.hidden_w.append(_uniform((k * c, c, 3, 3), 9 * c, generator))
            self.hidden_b.append(_uniform((k * c,), 9 * c, generator))
        self.w2 = _uniform((k, c, 3, 3), 9 * c, generator)
        self.b2 = _uniform((k,), 9 * c, generator)

    def logits(self, grid: torch.Tensor) -> torch.Tensor:
        z = _conv_body(grid, self.w1, self.b1, self.w2, self.b2, self.actors,
                       zip(self.hidden_w, self.hidden_b))  # [K, N, S*R]
        z = z.transpose(0, 1).reshape((grid.shape[0], self.actors) + tuple(grid.shape[-2:]))
        return F.relu(z) if self.variant == "paper" else z

    def forward(self, grid: torch.Tensor) -> torch.Tensor:
        """probs [N, K, S, R], each column a softmax over the S rows."""
        return torch.softmax(self.logits(grid), dim=2)

    def _layer_weights(self):
        """[(weight, bias)] per layer, each stacked over the K actors along the output channels."""
        return [(self.w1, self.b1), *zip(self.hidden_w, self.hidden_b), (self.w2, self.b2)]

    def to_actors(self):
        """K separate `Actor` modules with this bank's weights (what checkpoints and ONNX use)."""
        out = []
        for k in range(self.actors):
            actor = Actor(self.variant, self.channels, self.layers)
            with torch.no_grad():
                for conv, (w, b) in zip(actor.convs(), self._layer_weights()):
                    rows = w.shape[0] // self.actors
                    conv.weight.copy_(w[k * rows:(k + 1) * rows])
                    conv.bias.copy_(b[k * rows:(k + 1) * rows])
            out.append(actor.eval())
        return out

    @classmethod
    def from_actors(cls, actors) -> "ActorBank":
        """A bank holding copies of the weights of `actors` (same variant, channels and layers)."""
        first = actors[0]
        if any((a.variant, a.channels, a.layers) != (first.variant, first.channels, first.layers) for a in actors):
            raise ValueError("all actors of a bank need the same variant, channels and layers")
        bank = cls(first.variant, first.channels, len(actors), layers=first.layers)
        with torch.no_grad():
            for i, (w, b) in enumerate(bank._layer_weights()):
                w.copy_(torch.cat([a.convs()[i].weight for a in actors]))
                b.copy_(torch.cat([a.convs()[i].bias for a in actors]))
        return bank


class CriticBank(nn.Module):
    """K critics: grid [N,1,S,R] -> estimated cost [N, K] (the `Critic` architecture, stacked; `cells`
    = S * R, the width of its first linear layer)."""

    def __init__(self, channels: int = 10, hidden: int = 128, actors: int = SECTORS,
                 generator: torch.Generator = None, cells: int = 25):
        super().__init__()
        if generator is None:
            generator = torch.Generator().manual_seed(0)
        k, c, h = actors, channels, hidden
        self.actors = actors
        self.w1 = _uniform((k * c, 1, 3, 3), 9, generator)
        self.b1 = _uniform((k * c,), 9, generator)
        self.w2 = _uniform((k, c, 3, 3), 9 * c, generator)
        self.b2 = _uniform((k,), 9 * c, generator)
        sizes = [cells, h, h, h, 1]
        self.weights = nn.ParameterList(
            [_uniform((k, n_in, n_out), n_in, generator) for n_in, n_out in zip(sizes[:-1], sizes[1:])])
        self.biases = nn.ParameterList(
            [_uniform((k, 1, n_out), n_in, generator) for n_in, n_out in zip(sizes[:-1], sizes[1:])])

    def forward(self, grid: torch.Tensor) -> torch.Tensor:
        h = F.relu(_conv_body(grid, self.w1, self.b1, self.w2, self.b2, self.actors))  # [K, N, S*R]
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.baddbmm(b, h, w)
            if i < last:
                h = F.relu(h)
        return h[..., 0].transpose(0, 1)  # [N, K]
