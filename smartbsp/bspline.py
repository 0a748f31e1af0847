"""Cubic B-spline paths over control points, evaluated with precomputed basis matrices.

The planner's path is the clamped cubic B-spline with uniform knots over its control points
(docs/planner.md): six for the paper's 5 rings, [0,0,0,0,1,2,3,3,3,3]; n in general, knots
0 (x4), 1, ..., n-4, n-3 (x4), so n - 3 spans. It starts at A1, ends at A_n, and the basis matrices
depend only on the sample parameters: computed once, every path is one matrix product. On span j
(u in [j, j+1]) only control points j..j+3 have non-zero basis functions: the local support the
exact planner's dynamic programme uses (smartbsp.spans).
"""
from functools import lru_cache

import numpy as np

DEGREE = 3
KNOTS = np.array([0, 0, 0, 0, 1, 2, 3, 3, 3, 3], dtype=np.float64)  # the paper's 6 control points
N_CONTROL = len(KNOTS) - DEGREE - 1  # 6


@lru_cache(maxsize=16)
def clamped_knots(n_control: int) -> np.ndarray:
    """The clamped uniform cubic knot vector over `n_control` >= 4 control points (KNOTS for 6)."""
    if n_control < DEGREE + 1:
        raise ValueError(f"a cubic B-spline needs at least {DEGREE + 1} control points, got {n_control}")
    spans = n_control - DEGREE
    knots = np.concatenate([np.zeros(DEGREE), np.arange(spans + 1, dtype=np.float64), np.full(DEGREE, spans)])
    knots.setflags(write=False)
    return knots


def basis_matrix(u, knots=KNOTS, degree: int = DEGREE, derivative: int = 0) -> np.ndarray:
    """[len(u), n] values (or `derivative`-th derivatives) of the B-spline basis at parameters u.

    Cox-de Boor recursion; derivatives by the standard recursion on the degree-(k-1) basis. The
    last knot belongs to the last non-empty interval, so the clamped spline reaches its end point.
    """
    u = np.asarray(u, dtype=np.float64).reshape(-1)
    t = np.asarray(knots, dtype=np.float64)
    if derivative > 0:
        lower = basis_matrix(u, t, degree - 1, derivative - 1)
        n = len(t) - degree - 1
        out = np.zeros((u.size, n))
        for i in range(n):
            a = t[i + degree] - t[i]
            b = t[i + degree + 1] - t[i + 1]
            if a > 0:
                out[:, i] += degree / a * lower[:, i]
            if b > 0:
                out[:, i] -= degree / b * lower[:, i + 1]
        return out
    n0 = len(t) - 1
    basis = np.zeros((u.size, n0))
    for i in range(n0):
        basis[:, i] = (t[i] <= u) & (u < t[i + 1])
    last = max(i for i in range(n0) if t[i] < t[i + 1])
    basis[u >= t[-1], last] = 1.0
    for d in range(1, degree + 1):
        nxt = np.zeros((u.size, n0 - d))
        for i in range(n0 - d):
            a = t[i + d] - t[i]
            b = t[i + d + 1] - t[i + 1]
            if a > 0:
                nxt[:, i] += (u - t[i]) / a * basis[:, i]
            if b > 0:
                nxt[:, i] += (t[i + d + 1] - u) / b * basis[:, i + 1]
        basis = nxt
    return basis


@lru_cache(maxsize=16)
def sampling_matrices(samples: int, n_control: int = N_CONTROL):
    """(u, B, dB, ddB) for `samples` parameters evenly spaced over the knots' range [0, n_control - 3]."""
    if samples < 3:
        raise ValueError(f"a path needs at least 3 samples, got {samples}")
    knots = clamped_knots(n_control)
    u = np.linspace(knots[0], knots[-1], samples)
    mats = tuple(basis_matrix(u, knots, derivative=d) for d in range(3))
    for m in (u,) + mats:
        m.setflags(write=False)
    return (u,) + mats


def evaluate(control_points: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """[..., S, 2] points for control points [..., n, 2] and a basis matrix [S, n]."""
    return np.einsum("sj,...jd->...sd", basis, control_points)


def curvature_from_derivatives(d1: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """Signed curvature (x'y'' - y'x'') / |p'|^3 of a planar curve from its derivatives [..., 2]."""
    cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
    speed = np.hypot(d1[..., 0], d1[..., 1])
    return cross / np.maximum(speed, 1e-12) ** 3


def points(control_points: np.ndarray, samples: int = 101) -> np.ndarray:
    """Points [..., S, 2] of the paths: `sample`'s first result, without the derivatives."""
    return evaluate(control_points, sampling_matrices(samples, np.shape(control_points)[-2])[1])


def sample(control_points: np.ndarray, samples: int = 101):
    """Points [..., S, 2], signed curvature [..., S] and speed |dp/du| [..., S] of the paths."""
    _, b0, b1, b2 = sampling_matrices(samples, np.shape(control_points)[-2])
    d1 = evaluate(control_points, b1)
    d2 = evaluate(control_points, b2)
    return evaluate(control_points, b0), curvature_from_derivatives(d1, d2), np.hypot(d1[..., 0], d1[..., 1])
