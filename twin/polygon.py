"""Planar polygon algorithms (numpy, no pybullet): area, simplicity, ear-clipping triangulation,
point-in-polygon and point-to-segment distances, for the world's validation (twin.world), its
geometry (twin.geometry) and its PyBullet bodies (twin.bullet_world)."""
from typing import List, Sequence, Tuple

import numpy as np


def signed_area(points: np.ndarray) -> float:
    """Shoelace area, > 0 for counter-clockwise."""
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def segments_cross(a0, a1, b0, b1) -> np.ndarray:
    """Proper or touching intersection of segment sets a [A,2]x2 and b [B,2]x2 -> bool [A, B]."""
    def orient(p, q, r):
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])

    A0, A1 = a0[:, None, :], a1[:, None, :]
    B0, B1 = b0[None, :, :], b1[None, :, :]
    d1, d2 = orient(A0, A1, B0), orient(A0, A1, B1)
    d3, d4 = orient(B0, B1, A0), orient(B0, B1, A1)
    return (d1 * d2 <= 0) & (d3 * d4 <= 0) & ~((d1 == 0) & (d2 == 0) & (d3 == 0) & (d4 == 0))


def is_simple_polygon(points: np.ndarray) -> bool:
    """No two non-adjacent edges intersect."""
    n = len(points)
    a0, a1 = points, np.roll(points, -1, axis=0)
    cross = segments_cross(a0, a1, a0, a1)
    idx = np.arange(n)
    adjacent = (np.abs(idx[:, None] - idx[None, :]) <= 1) | (np.abs(idx[:, None] - idx[None, :]) == n - 1)
    return not bool(np.any(cross & ~adjacent))


def triangulate(points: Sequence[Sequence[float]]) -> List[Tuple[int, int, int]]:
    """Ear-clipping triangulation of a simple polygon (any orientation) -> index triples (CCW)."""
    pts = np.asarray(points, dtype=np.float64)
    idx = list(range(len(pts)))
    if signed_area(pts) < 0:
        idx.reverse()
    tris: List[Tuple[int, int, int]] = []

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    guard = 0
    while len(idx) > 3:
        guard += 1
        if guard > 10 * len(pts) ** 2:
            raise ValueError("ear clipping failed: polygon is not simple")
        n = len(idx)
        for k in range(n):
            i0, i1, i2 = idx[k - 1], idx[k], idx[(k + 1) % n]
            a, b, c = pts[i0], pts[i1], pts[i2]
            if cross(a, b, c) <= 1e-12:
                continue  # reflex or degenerate corner
            inside = False
            for j in idx:
                if j in (i0, i1, i2):
                    continue
                p = pts[j]
                if cross(a, b, p) >= 0 and cross(b, c, p) >= 0 and cross(c, a, p) >= 0:
                    inside = True
                    break
            if not inside:
                tris.append((i0, i1, i2))
                del idx[k]
                break
        else:
            raise ValueError("ear clipping found no ear: polygon is not simple")
    tris.append((idx[0], idx[1], idx[2]))
    return tris


def points_in_polygon(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd test, bool [N]."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    a, b = poly, np.roll(poly, -1, axis=0)
    px, py = p[:, 0:1], p[:, 1:2]
    straddle = (a[None, :, 1] > py) != (b[None, :, 1] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = a[None, :, 0] + (py - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / (b[None, :, 1] - a[None, :, 1])
    return (np.sum(straddle & (px < x_at), axis=1) % 2) == 1


def point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances [N, E] from points [N,2] to segments a[E,2]-b[E,2]."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)[:, None, :]
    ab = (b - a)[None, :, :]
    ap = p - a[None, :, :]
    denom = np.maximum(np.sum(ab * ab, axis=-1), 1e-18)
    t = np.clip(np.sum(ap * ab, axis=-1) / denom, 0.0, 1.0)
    d = ap - t[..., None] * ab
    return np.hypot(d[..., 0], d[..., 1])
