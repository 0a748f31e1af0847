"""Metrics of a driven run, pure numpy: path length, mean |curvature|, footprint clearance, latency.

Everything works on the trajectory recorded at every control tick, after the run, so the loop itself
pays nothing for it.
"""
from typing import Dict, Sequence

import numpy as np

from smartbsp.frames import wrap_angle
from twin.geometry import WorldGeometry
from twin.polygon import points_in_polygon

CURVATURE_SPACING_M = 0.05  # arc-length spacing the driven path is resampled at for its curvature


def path_length(xy: np.ndarray) -> float:
    """Length (m) of a polyline [N, 2]."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    return float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) if len(xy) > 1 else 0.0


def resample_by_arc_length(xy: np.ndarray, spacing: float) -> np.ndarray:
    """Points every `spacing` metres of arc length along a polyline (standing still adds nothing)."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(xy) < 2:
        return xy
    seg = np.hypot(*np.diff(xy, axis=0).T)
    keep = np.concatenate([[True], seg > 1e-12])  # drop repeated points: arc length strictly increasing
    xy = xy[keep]
    s = np.concatenate([[0.0], np.cumsum(seg[seg > 1e-12])])
    if len(xy) < 2:
        return xy
    u = np.arange(0.0, s[-1] + 1e-12, spacing)
    return np.stack([np.interp(u, s, xy[:, 0]), np.interp(u, s, xy[:, 1])], axis=1)


def mean_abs_curvature(xy: np.ndarray, spacing: float = CURVATURE_SPACING_M) -> float:
    """Mean |curvature| (1/m) of a driven path [N, 2].

    The path is resampled every `spacing` m of arc length; the curvature at each inner sample is the
    turning angle between its two segments divided by `spacing` (a circle of radius R gives
    2 asin(spacing / 2R) / spacing, within 0.01% of 1/R for R >= 0.2 m). Resampling by arc length
    keeps standing still and pose jitter at 50 Hz out of it. 0 for a path shorter than 2 spacings.
    """
    p = resample_by_arc_length(xy, spacing)
    if len(p) < 3:
        return 0.0
    d = np.diff(p, axis=0)
    heading = np.arctan2(d[:, 1], d[:, 0])
    turn = np.abs(wrap_angle(np.diff(heading)))
    return float(np.mean(turn / spacing))


def latency_percentiles_ms(latencies_s: Sequence[float]) -> Dict[str, float]:
    """{"p50", "p99"} in milliseconds (0 when there were none)."""
    if len(latencies_s) == 0:
        return {"p50": 0.0, "p99": 0.0}
    a = 1e3 * np.asarray(latencies_s, dtype=np.float64)
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99))}


def _rect_distance(px: np.ndarray, py: np.ndarray, x0: float, x1: float, hy: float) -> np.ndarray:
    """Distance from body-frame points to the solid rectangle [x0, x1] x [-hy, hy] (0 inside)."""
    dx = np.maximum(np.maximum(x0 - px, px - x1), 0.0)
    dy = np.maximum(np.abs(py) - hy, 0.0)
    return np.hypot(dx, dy)


def _segment_hits_rect(ax, ay, bx, by, x0, x1, hy) -> np.ndarray:
    """Liang-Barsky: does segment a-b meet the rectangle [x0, x1] x [-hy, hy]? (arrays broadcast)"""
    dx, dy = bx - ax, by - ay
    t0 = np.zeros(np.broadcast(ax, bx).shape)
    t1 = np.ones_like(t0)
    ok = np.ones(t0.shape, dtype=bool)
    for p, q in ((-dx, ax - x0), (dx, x1 - ax), (-dy, ay + hy), (dy, hy - ay)):
        parallel = np.abs(p) < 1e-15
        ok &= ~(parallel & (q < 0))
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(parallel, 0.0, q / np.where(parallel, 1.0, p))
        t0 = np.where(~parallel & (p < 0), np.maximum(t0, r), t0)
        t1 = np.where(~parallel & (p > 0), np.minimum(t1, r), t1)
    return ok & (t0 <= t1)


def _point_segment(px, py, ax, ay, bx, by) -> np.ndarray:
    abx, aby = bx - ax, by - ay
    denom = np.maximum(abx * abx + aby * aby, 1e-18)
    t = np.clip(((px - ax) * abx + (py - ay) * aby) / denom, 0.0, 1.0)
    return np.hypot(px - ax - t * abx, py - ay - t * aby)


def footprint_clearances(geometry: WorldGeometry, poses: np.ndarray, length: float, width: float,
                         center_x: float = 0.0, chunk: int = 512) -> np.ndarray:
    """Distance [T] from the body rectangle at each pose [T, 3] to the nearest obstacle (0 on overlap,
    inf in an empty world): exact for circles and for polygon edges (segment to rectangle), computed
    in each pose's body frame, in chunks of `chunk` poses."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    x0, x1, hy = center_x - length / 2.0, center_x + length / 2.0, width / 2.0
    corners = np.array([[x0, -hy], [x1, -hy], [x1, hy], [x0, hy]])
    out = np.full(len(poses), np.inf)
    for k in range(0, len(poses), chunk):
        p = poses[k:k + chunk]
        c, s = np.cos(p[:, 2])[:, None], np.sin(p[:, 2])[:, None]

        def to_body(pts, c=c, s=s, p=p):
            dx, dy = pts[None, :, 0] - p[:, 0:1], pts[None, :, 1] - p[:, 1:2]
            return c * dx + s * dy, -s * dx + c * dy  # each [t, n]

        best = np.full(len(p), np.inf)
        if len(geometry.circle_radii):
            bx, by = to_body(geometry.circle_centers)
            d = _rect_distance(bx, by, x0, x1, hy) - geometry.circle_radii[None]
            best = np.minimum(best, np.maximum(d, 0.0).min(axis=1))
        if len(geometry.edge_a):
            ax, ay = to_body(geometry.edge_a)
            bx, by = to_body(geometry.edge_b)
            d = np.minimum(_rect_distance(ax, ay, x0, x1, hy), _rect_distance(bx, by, x0, x1, hy))
            for cx, cy in corners:
                d = np.minimum(d, _point_segment(cx, cy, ax, ay, bx, by))
            d[_segment_hits_rect(ax, ay, bx, by, x0, x1, hy)] = 0.0
            best = np.minimum(best, d.min(axis=1))
            centre = p[:, :2] + np.stack([c[:, 0], s[:, 0]], axis=1) * center_x
            for poly in geometry.polygons:  # the whole car inside a polygon: no edge near, still 0
                best[points_in_polygon(centre, poly)] = 0.0
        out[k:k + chunk] = best
    return out
