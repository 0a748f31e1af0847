"""Path costs: C = rho1 * C_dist + rho2 * C_curv + rho3 * C_obs.

C_dist is the distance from the path's end to the target; C_obs is 1 when the path collides with
an occupied cell, else 0. Two curvature terms:
- `paper`: the integral of squared curvature over arc length, as the paper writes it;
- `authors`: the sum of the discrete three-point (Menger) curvature over the sampled path, as
  the published code computes it, with its weights 100 / 1 / 1000.

Default `paper` weights, 10 / 1 / 1000 (figures from the paper grid, fov 100 deg, R 3 m, 101
samples; docs/cost.md): ending one sector away from the target costs 10 * 0.955 m = 9.6, while
the smoothest paths to the five targets have a squared-curvature integral of 0, 0.59 and 1.44
(1/m), and wiggling paths up to 176. So the actor's own target wins over any path that is merely
a little smoother, but a path that would need more than 9.6 of extra curvature to reach it loses
to a smooth one ending a sector away: the car (minimum turning radius 0.21 m) cannot track a
wiggle. A collision costs 1000, more than any free path's distance and curvature together (at
most 211), so a free path always beats a colliding one.
"""
from dataclasses import dataclass

import numpy as np

CURVATURE_TERMS = ("paper", "authors")


@dataclass(frozen=True)
class CostWeights:
    dist: float = 10.0
    curv: float = 1.0
    obs: float = 1000.0
    curvature: str = "paper"

    def __post_init__(self):
        if self.curvature not in CURVATURE_TERMS:
            raise ValueError(f"curvature term must be one of {CURVATURE_TERMS}, got {self.curvature!r}")

    def to_dict(self) -> dict:
        return {"dist": self.dist, "curv": self.curv, "obs": self.obs, "curvature": self.curvature}

    @classmethod
    def preset(cls, name: str) -> "CostWeights":
        if name not in COST_PRESETS:
            raise ValueError(f"unknown cost preset {name!r}; choose from {sorted(COST_PRESETS)}")
        return COST_PRESETS[name]


COST_PRESETS = {
    "paper": CostWeights(),
    "authors": CostWeights(dist=100.0, curv=1.0, obs=1000.0, curvature="authors"),
}


def squared_curvature_integral(curvature: np.ndarray, speed: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Integral of kappa^2 ds = integral of kappa(u)^2 |p'(u)| du (trapezoid rule over u)."""
    f = curvature**2 * speed
    du = np.diff(u)
    return np.sum(0.5 * (f[..., 1:] + f[..., :-1]) * du, axis=-1)


def discrete_curvature_sum(points: np.ndarray) -> np.ndarray:
    """Sum over interior samples of the three-point curvature 4 * area / (|a| |b| |c|)."""
    a = points[..., 1:-1, :] - points[..., :-2, :]
    b = points[..., 2:, :] - points[..., 1:-1, :]
    c = points[..., 2:, :] - points[..., :-2, :]
    cross = np.abs(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])
    denom = np.hypot(a[..., 0], a[..., 1]) * np.hypot(b[..., 0], b[..., 1]) * np.hypot(c[..., 0], c[..., 1])
    return np.sum(2.0 * cross / np.maximum(denom, 1e-12), axis=-1)


def end_distance(points: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Distance from each path's last sample to the target [2]."""
    d = points[..., -1, :] - np.asarray(target, dtype=np.float64)
    return np.hypot(d[..., 0], d[..., 1])
