"""Point-exact collisions: which of the 625 paths a scan point blocks, with the vehicle's own body
swept along each path.

The grid's cells are what the actors see; they are 0.5 m x 20 deg on the paper grid, so one point
marks a cell that a 0.17 m wide car could pass through with room to spare. What is free is decided
here instead, from the points themselves: a point blocks a path when it lies within `margin_m` of
the vehicle's body rectangle at some pose along the path (the body's axis on the path's tangent).

Cost per cycle: a table lookup per point. `SweptTable` rasterizes the plane around the paths
into `RASTER_M` cells and stores, per cell, a bit per path: set when any point of the cell could
lie within the margin of the swept body. A cycle gathers the rows of its points' cells and ORs them.
The table is conservative: a path is never free with a point within its margin, and may be called
blocked by a point up to `SweptTable.excess` beyond it (one raster diagonal, 2.8 cm at 2 cm cells,
plus half the largest move of a body point between two swept poses).

The sweep is continuous, not only at the path's 101 samples: each B-spline span is sampled
densely (`SPAN_SAMPLES`), and the body is inflated by half the largest move of any body point
between two consecutive samples, so the body at any parameter between samples stays inside the
inflated bodies at the samples. The cubic B-spline's local support means the first span depends
on the ring-1 and ring-2 choices only (25 shapes), the second on rings 1..3 (125), the last on all
four (625): each span is swept once and a path's bits are the OR of its three spans.
"""
import math
from dataclasses import dataclass

import numpy as np

from . import bspline
from .grid import SECTORS

RASTER_M = 0.02
SPAN_SAMPLES = 80  # fewest swept poses per B-spline span (three spans per path), at most 2x this
SWEEP_STEP_M = 0.015  # the arc length between swept poses on the longest span, within those bounds


@dataclass(frozen=True)
class BodyFootprint:
    """The vehicle's body as a rectangle in the frame of a path point (x along the path's tangent).

    `front_m` ahead of and `rear_m` behind the path point, `half_width_m` to each side, and the
    clearance `margin_m` a point must keep from the body (tracking error, LiDAR noise)."""

    front_m: float
    rear_m: float
    half_width_m: float
    margin_m: float = 0.03

    def __post_init__(self):
        for name in ("front_m", "rear_m", "half_width_m", "margin_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"BodyFootprint.{name} must be finite and >= 0, got {v!r}")
        if self.front_m + self.rear_m <= 0.0 or self.half_width_m <= 0.0:
            raise ValueError("BodyFootprint needs a body of positive length and width")

    @classmethod
    def of_vehicle(cls, params, planning_origin_x_m: float, margin_m: float = 0.03) -> "BodyFootprint":
        """The body of a vehicle (`length_m`, `width_m`, `body_center_x_m` in its body frame) for
        paths planned from `planning_origin_x_m` (the LiDAR's x in the body frame).

        The tracker steers the body origin (the car's rear axle) along a path that starts at the
        LiDAR, so the body's place relative to a path point lies between "origin on the path" and
        "LiDAR on the path": the rectangle spans both."""
        front = params.body_center_x_m + params.length_m / 2.0
        back = params.body_center_x_m - params.length_m / 2.0
        return cls(front_m=front - min(0.0, planning_origin_x_m), rear_m=max(max(0.0, planning_origin_x_m) - back, 0.0),
                   half_width_m=params.width_m / 2.0, margin_m=margin_m)


def _span_poses(control_points: np.ndarray, span: int):
    """Poses (x, y, heading) [P, n, 3] along B-spline span `span` of paths [P, 6, 2], evenly spaced
    in arc length, at most `SWEEP_STEP_M` apart on the longest of them."""
    fine = np.linspace(span, span + 1, 8 * SPAN_SAMPLES)
    xy = bspline.evaluate(control_points, bspline.basis_matrix(fine))
    arc = np.concatenate([np.zeros(xy.shape[:-2] + (1,)), np.cumsum(np.hypot(*np.moveaxis(np.diff(xy, axis=-2), -1, 0)),
                                                                     axis=-1)], axis=-1)
    n = int(min(max(math.ceil(arc[:, -1].max() / SWEEP_STEP_M) + 1, SPAN_SAMPLES), 2 * SPAN_SAMPLES))
    # the parameters at evenly spaced arc lengths along each path's span
    u = np.stack([np.interp(np.linspace(0.0, a[-1], n), a, fine) for a in arc])  # [P, n]
    xy, d = (np.einsum("pnj,pjd->pnd", bspline.basis_matrix(u.reshape(-1), derivative=k).reshape(u.shape + (-1,)),
                       control_points) for k in (0, 1))
    return np.concatenate([xy, np.arctan2(d[..., 1], d[..., 0])[..., None]], axis=-1)


def _sweep_poses(poses: np.ndarray, body: BodyFootprint):
    """Body centres (x, y) [G, n], heading cosines and sines [G, n] and inflation [G] along the
    poses [G, n, 3] of G span shapes: the margin, the raster's half diagonal, and half the largest
    move of a body point between consecutive poses of that shape."""
    cx = 0.5 * (body.front_m - body.rear_m)  # body centre ahead of the path point
    grow = body.margin_m + RASTER_M * math.sqrt(0.5) + 0.5 * _span_step(poses, body)
    c, s = np.cos(poses[..., 2]), np.sin(poses[..., 2])
    return poses[..., 0] + cx * c, poses[..., 1] + cx * s, c, s, grow


def _span_step(poses: np.ndarray, body: BodyFootprint) -> np.ndarray:
    """[G] the largest move of a body point between consecutive poses [G, n, 3] of each span shape."""
    reach = math.hypot(max(body.front_m, body.rear_m), body.half_width_m)
    return (np.hypot(*np.moveaxis(np.diff(poses[..., :2], axis=1), -1, 0))
            + reach * np.abs(np.diff(np.unwrap(poses[..., 2], axis=1), axis=1))).max(axis=1)


def _line_in_box(dx, c, s, a, b):
    """(lo, hi) of t where (dx, t) lies in the box of half extents (a, b) rotated by (c, s):
    |dx c + t s| <= a and |-dx s + t c| <= b, each linear in t."""
    lo = np.full(dx.shape, -np.inf)
    hi = np.full(dx.shape, np.inf)
    for k, offset, half in ((s, dx * c, a), (c, -dx * s, b)):
        tiny = np.abs(k) < 1e-12
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (-half - offset) / k, (half - offset) / k
        inside = np.abs(offset) <= half
        lo = np.where(tiny, np.where(inside, lo, np.inf), np.maximum(lo, np.minimum(t1, t2)))
        hi = np.where(tiny, np.where(inside, hi, -np.inf), np.minimum(hi, np.maximum(t1, t2)))
    return lo, hi


def _covered_cells(poses: np.ndarray, body: BodyFootprint, x0: float, y0: float, nx: int, ny: int) -> np.ndarray:
    """[G, nx * ny] raster cells whose centre lies within the inflation (`_sweep_poses`) of the body
    at one of the poses [G, n, 3] of each of G span shapes.

    The body grown by g is a rounded rectangle: the union of the box grown by g along its length, the
    box grown by g across, and discs of radius g at the four corners. It is convex, so a raster
    column's centre line meets it in one interval, the hull of the line's intervals in the pieces."""
    g_shapes, n = poses.shape[:2]
    px, py, c, s, grow = _sweep_poses(poses, body)
    px, py, c, s = px.reshape(-1), py.reshape(-1), c.reshape(-1), s.reshape(-1)
    g = np.repeat(grow, n)
    shape_of = np.repeat(np.arange(g_shapes), n)
    hx, hy = 0.5 * (body.front_m + body.rear_m), body.half_width_m
    extent = hx * np.abs(c) + hy * np.abs(s) + g  # half width of each grown body's x interval
    # the raster columns whose centre x0 + (i + 0.5) RASTER_M lies in each x interval
    i0 = np.clip(np.ceil((px - extent - x0) / RASTER_M - 0.5), 0, nx).astype(np.int64)
    i1 = np.clip(np.floor((px + extent - x0) / RASTER_M - 0.5) + 1, 0, nx).astype(np.int64)
    count = np.maximum(i1 - i0, 0)
    box = np.repeat(np.arange(len(px)), count)
    col = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count) + i0[box]
    dx = x0 + (col + 0.5) * RASTER_M - px[box]
    cb, sb, gb = c[box], s[box], g[box]
    lo, hi = _line_in_box(dx, cb, sb, hx + gb, hy)
    lo2, hi2 = _line_in_box(dx, cb, sb, hx, hy + gb)
    lo, hi = np.minimum(lo, lo2), np.maximum(hi, hi2)
    for ex, ey in ((hx, hy), (hx, -hy), (-hx, hy), (-hx, -hy)):
        off = dx - (ex * cb - ey * sb)
        with np.errstate(invalid="ignore"):
            half = np.sqrt(gb * gb - off * off)  # NaN where the column misses the disc
        cy = ex * sb + ey * cb
        hit = np.abs(off) <= gb
        lo = np.where(hit, np.minimum(lo, cy - half), lo)
        hi = np.where(hit, np.maximum(hi, cy + half), hi)
    # the rows j whose centre y0 + (j + 0.5) RASTER_M lies in [lo, hi] + py
    with np.errstate(invalid="ignore"):
        j0 = np.clip(np.ceil((lo + py[box] - y0) / RASTER_M - 0.5), 0, ny)
        j1 = np.clip(np.floor((hi + py[box] - y0) / RASTER_M - 0.5) + 1, 0, ny)
    keep = j1 > j0
    base = (shape_of[box] * nx + col) * (ny + 1)
    # +1 where a covered run starts, -1 past its end, summed along each column
    marks = np.concatenate([base[keep] + j0[keep].astype(np.int64), base[keep] + j1[keep].astype(np.int64)])
    weights = np.concatenate([np.ones(keep.sum()), -np.ones(keep.sum())])
    diff = np.bincount(marks, weights, minlength=g_shapes * nx * (ny + 1)).astype(np.int16)
    diff = diff.reshape(g_shapes, nx, ny + 1)
    return (np.cumsum(diff[..., :ny], axis=2, dtype=np.int16) > 0).reshape(g_shapes, nx * ny)


class SweptTable:
    """Per raster cell, the bits of the paths [P, 6, 2] whose swept body a point there would touch.

    The raster covers the inflated body along every path and nothing behind the body's back at the
    start (x < -rear_m - margin): a point there concerns no forward path."""

    def __init__(self, control_points: np.ndarray, body: BodyFootprint):
        cp = np.asarray(control_points, dtype=np.float64)
        n = cp.shape[0]
        if n != SECTORS ** 4:
            raise ValueError(f"SweptTable needs the {SECTORS ** 4} grid paths, got {n}")
        self.body = body
        idx = np.arange(n)
        # representatives: span 0 depends on rings 1-2 (index // 25), span 1 on rings 1-3 (// 5)
        groups = [idx[::SECTORS ** 2], idx[::SECTORS], idx]
        poses = [_span_poses(cp[g], span) for span, g in enumerate(groups)]
        reach = math.hypot(max(body.front_m, body.rear_m), body.half_width_m) + body.margin_m + 2 * RASTER_M
        allxy = np.concatenate([p[..., :2].reshape(-1, 2) for p in poses])
        self.x0 = -body.rear_m - body.margin_m - RASTER_M
        self.y0 = float(allxy[:, 1].min() - reach)
        self.nx = int(math.ceil((allxy[:, 0].max() + reach - self.x0) / RASTER_M))
        self.ny = int(math.ceil((allxy[:, 1].max() + reach - self.y0) / RASTER_M))
        self._origin, self._extent = np.array([self.x0, self.y0]), np.array([self.nx, self.ny])
        self._strides = np.array([self.ny, 1], dtype=np.int64)  # flat cell = ix * ny + iy
        cover = [_covered_cells(p, body, self.x0, self.y0, self.nx, self.ny) for p in poses]  # [25|125|625, cells]
        first = cover[0][idx // SECTORS ** 2]  # [625, cells] the first span
        near = cover[1][idx // SECTORS] | first  # the first two spans
        blocked = cover[2] | near
        self.n_paths = n
        # [P] how far beyond the margin a point may be and still block each path: a raster diagonal
        # and half the largest move between two swept poses of the path
        steps = [_span_step(p, body) for p in poses]
        self.excess = RASTER_M * math.sqrt(2.0) + 0.5 * np.maximum.reduce(
            [steps[2], steps[1][idx // SECTORS], steps[0][idx // SECTORS ** 2]])
        # every point that can block a path lies within this of the origin
        self.radius = math.hypot(max(-self.x0, self.x0 + self.nx * RASTER_M),
                                 max(-self.y0, self.y0 + self.ny * RASTER_M))
        self.bits = _packed_rows(blocked)
        self.near_bits = _packed_rows(near)
        self.first_bits = _packed_rows(first)

    def cells_of(self, points: np.ndarray) -> np.ndarray:
        """Flat raster cells of the points [K, 2] inside the raster (the others block nothing)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        with np.errstate(invalid="ignore"):
            xy = (p - self._origin) * (1.0 / RASTER_M)  # [K, 2] in raster cells
            within = (xy >= 0.0) & (xy < self._extent)  # NaN: False
        # truncation is floor for the non-negative coordinates kept
        return xy[within[:, 0] & within[:, 1]].astype(np.int64) @ self._strides

    def blocked(self, points: np.ndarray) -> np.ndarray:
        """[625] whether any of the points [K, 2] (planning frame) blocks each path."""
        return self._lookup(self.bits, points)

    def blocked_near(self, points: np.ndarray) -> np.ndarray:
        """[625] whether any of the points blocks each path's first two spans (of three): the part
        the car drives before it has replanned several times (deploy.planner, "partial")."""
        return self._lookup(self.near_bits, points)

    def blocked_first(self, points: np.ndarray) -> np.ndarray:
        """[625] whether any of the points blocks each path's first span (about its first metre)."""
        return self._lookup(self.first_bits, points)

    def _lookup(self, bits: np.ndarray, points: np.ndarray) -> np.ndarray:
        cells = self.cells_of(points)
        if len(cells) == 0:
            return np.zeros(self.n_paths, dtype=bool)
        row = np.bitwise_or.reduce(bits[cells], axis=0)
        return np.unpackbits(row.view(np.uint8), count=self.n_paths).view(bool)  # 0 / 1 bytes: no copy


def _packed_rows(blocked: np.ndarray) -> np.ndarray:
    """[cells, words] of a [paths, cells] table: path i is bit i of the packed bytes, padded to
    whole 64-bit words so that a cycle ORs a few words per point."""
    packed = np.packbits(blocked.T, axis=1)
    words = -(-packed.shape[1] // 8)
    padded = np.zeros((packed.shape[0], words * 8), dtype=np.uint8)
    padded[:, :packed.shape[1]] = packed
    bits = padded.view(np.uint64)
    bits.setflags(write=False)
    return bits


_TABLES = {}


def swept_table_for(paths, body: BodyFootprint) -> SweptTable:
    """The SweptTable of a PathSet's paths and a body, computed once per geometry in a process."""
    key = (paths.spec, body)
    if key not in _TABLES:
        _TABLES[key] = SweptTable(paths.control_points, body)
    return _TABLES[key]


def line_blocks(end, points: np.ndarray, body: BodyFootprint) -> np.ndarray:
    """[K] whether each point [K, 2] lies within the margin of the body driven along the straight
    line from the origin to `end` (x, y), heading along it (the direct path to the goal)."""
    q = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    length = math.hypot(end[0], end[1])
    c, s = (end[0] / length, end[1] / length) if length > 1e-12 else (1.0, 0.0)
    u = q[:, 0] * c + q[:, 1] * s
    v = -q[:, 0] * s + q[:, 1] * c
    du = np.maximum(np.maximum(u - (length + body.front_m), -body.rear_m - u), 0.0)
    dv = np.maximum(np.abs(v) - body.half_width_m, 0.0)
    with np.errstate(invalid="ignore"):
        return du * du + dv * dv <= body.margin_m ** 2
