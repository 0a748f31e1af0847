"""Geometry on a World (numpy, no pybullet): obstacle distances and clearance (`WorldGeometry`),
a vehicle's body rectangle at a pose, and whether start and goal are connected (`free_path_exists`,
`footprint_path_exists`, the generators' solvability check)."""
import math
from typing import Sequence

import numpy as np

from twin.polygon import point_segment_distance, points_in_polygon, segments_cross
from twin.world import Circle, World


class WorldGeometry:
    """Obstacle geometry of a World packed into arrays, for distances and clearance (no pybullet)."""

    def __init__(self, world: World):
        circles = [o for o in world.obstacles if isinstance(o, Circle)]
        self.circle_centers = np.array([c.center for c in circles], dtype=np.float64).reshape(-1, 2)
        self.circle_radii = np.array([c.radius for c in circles], dtype=np.float64)
        self.polygons = [o.outline() for o in world.obstacles if not isinstance(o, Circle)]
        if self.polygons:
            self.edge_a = np.concatenate(self.polygons)
            self.edge_b = np.concatenate([np.roll(p, -1, axis=0) for p in self.polygons])
        else:
            self.edge_a = self.edge_b = np.zeros((0, 2))
        self.edge_polygon = np.repeat(np.arange(len(self.polygons)), [len(p) for p in self.polygons])

    def ray_distances(self, origin: Sequence[float], first_angle: float, increment: float, beams: int,
                      max_range: float) -> np.ndarray:
        """Distance [beams] from `origin` along each ray at angle first_angle + k * increment (world
        frame, k = 0..beams-1) to the nearest obstacle surface; inf where none lies within max_range,
        0 for every ray when `origin` is inside an obstacle.

        Exact for circles and polygon edges. Each obstacle is tested only against the rays of the
        angular interval it subtends from `origin` (a few rays for a BARN cylinder), so a scan costs
        one vectorised pass over those pairs instead of rays x obstacles (docs/benchmarks.md)."""
        o = np.asarray(origin, dtype=np.float64)
        angles = first_angle + increment * np.arange(beams)
        cos_k, sin_k = np.cos(angles), np.sin(angles)
        best = np.full(beams, np.inf)
        if len(self.circle_radii):
            v = self.circle_centers - o
            d = np.hypot(v[:, 0], v[:, 1])
            if (d <= self.circle_radii).any():
                return np.zeros(beams)
            near = np.flatnonzero(d - self.circle_radii <= max_range)
            v, d, r = v[near], d[near], self.circle_radii[near]
            half = np.arcsin(r / d)  # r < d: the origin is outside every circle
            j, k = _rays_in_intervals(np.arctan2(v[:, 1], v[:, 0]) - half, 2.0 * half, first_angle, increment, beams)
            b = v[j, 0] * cos_k[k] + v[j, 1] * sin_k[k]  # distance along the ray to the foot of the centre
            disc = r[j] ** 2 - (d[j] ** 2 - b ** 2)
            hit = (disc >= 0.0) & (b > 0.0)  # outside the circle: then the first crossing is ahead
            np.minimum.at(best, k[hit], b[hit] - np.sqrt(disc[hit]))
        if len(self.edge_a):
            dist = point_segment_distance(o, self.edge_a, self.edge_b)[0]
            if np.any(dist <= 1e-9) or self._inside_a_polygon(o):
                return np.zeros(beams)
            near = np.flatnonzero(dist <= max_range)
            w, e = self.edge_a[near] - o, self.edge_b[near] - self.edge_a[near]
            wb = w + e
            angle_a = np.arctan2(w[:, 1], w[:, 0])
            span = np.angle(np.exp(1j * (np.arctan2(wb[:, 1], wb[:, 0]) - angle_a)))  # wrapped to (-pi, pi]
            j, k = _rays_in_intervals(angle_a + np.minimum(span, 0.0), np.abs(span), first_angle, increment, beams)
            ux, uy = cos_k[k], sin_k[k]
            denom = ux * e[j, 1] - uy * e[j, 0]
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (w[j, 0] * e[j, 1] - w[j, 1] * e[j, 0]) / denom  # o + t u = a + s e
                s_ = (w[j, 0] * uy - w[j, 1] * ux) / denom
            hit = (denom != 0.0) & (t >= 0.0) & (s_ >= 0.0) & (s_ <= 1.0)
            np.minimum.at(best, k[hit], t[hit])
        best[best > max_range] = np.inf
        return best

    def _inside_a_polygon(self, point: np.ndarray) -> bool:
        """Whether `point` lies inside any polygon: points_in_polygon's even-odd rule, over every
        polygon's edges in one pass (the crossings counted per polygon)."""
        a, b = self.edge_a, self.edge_b
        straddle = (a[:, 1] > point[1]) != (b[:, 1] > point[1])
        with np.errstate(divide="ignore", invalid="ignore"):
            x_at = a[:, 0] + (point[1] - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
        crossings = np.bincount(self.edge_polygon[straddle & (point[0] < x_at)], minlength=len(self.polygons))
        return bool(np.any(crossings % 2 == 1))

    def inside_any(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        out = np.zeros(len(p), dtype=bool)
        if len(self.circle_radii):
            d = np.hypot(*(p[:, None, :] - self.circle_centers[None]).transpose(2, 0, 1))
            out |= np.any(d <= self.circle_radii[None], axis=1)
        for poly in self.polygons:
            out |= points_in_polygon(p, poly)
        return out

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance [N] from each point to the nearest obstacle surface; 0 inside an obstacle."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        best = np.full(len(p), np.inf)
        if len(self.circle_radii):
            d = np.hypot(*(p[:, None, :] - self.circle_centers[None]).transpose(2, 0, 1)) - self.circle_radii[None]
            best = np.minimum(best, d.min(axis=1))
        if len(self.edge_a):
            best = np.minimum(best, point_segment_distance(p, self.edge_a, self.edge_b).min(axis=1))
        best[self.inside_any(p)] = 0.0
        return np.maximum(best, 0.0)

    def polygon_clearance(self, shape: np.ndarray) -> float:
        """Distance from a simple polygon (e.g. the car's `body_rectangle` [4,2]) to the nearest obstacle;
        0 when they touch or overlap; inf in an empty world."""
        shape = np.asarray(shape, dtype=np.float64)
        sa, sb = shape, np.roll(shape, -1, axis=0)
        best = np.inf
        if len(self.circle_radii):
            d = point_segment_distance(self.circle_centers, sa, sb).min(axis=1) - self.circle_radii
            d[points_in_polygon(self.circle_centers, shape)] = 0.0
            best = min(best, float(np.maximum(d, 0.0).min()))
        if len(self.edge_a):
            if (np.any(segments_cross(sa, sb, self.edge_a, self.edge_b))
                    or np.any(points_in_polygon(self.edge_a, shape))
                    or any(np.any(points_in_polygon(shape, poly)) for poly in self.polygons)):
                return 0.0
            d1 = point_segment_distance(shape, self.edge_a, self.edge_b).min()
            d2 = point_segment_distance(self.edge_a, sa, sb).min()
            best = min(best, float(d1), float(d2))
        return best


def _rays_in_intervals(start: np.ndarray, width: np.ndarray, first_angle: float, increment: float,
                       beams: int):
    """(interval index, ray index) pairs [P] for every ray k (angle first_angle + k * increment) that
    may lie in an angular interval [start, start + width]; one ray of slack at each end, so that
    rounding never drops a grazing ray (the exact test decides)."""
    rel = np.mod(start - first_angle, 2.0 * np.pi)
    if abs(beams * increment - 2.0 * np.pi) < 1e-9:  # a full circle of beams: ray indices wrap round
        lo = np.floor(rel / increment).astype(np.int64)
        n = np.minimum(np.ceil((rel + width) / increment).astype(np.int64) - lo + 1, beams)
        interval = np.arange(len(start))
    else:
        lows, counts = [], []
        for turn in (-2.0 * np.pi, 0.0, 2.0 * np.pi):  # the interval may wrap past either end of the scan
            lo = np.maximum(np.floor((rel + turn) / increment).astype(np.int64), 0)
            hi = np.minimum(np.ceil((rel + turn + width) / increment).astype(np.int64), beams - 1)
            lows.append(lo)
            counts.append(np.maximum(hi - lo + 1, 0))
        lo, n = np.concatenate(lows), np.concatenate(counts)
        interval = np.tile(np.arange(len(start)), 3)
    j = np.repeat(interval, n)
    k = np.repeat(lo - np.cumsum(n) + n, n) + np.arange(int(n.sum()))
    return j, k % beams


def body_rectangle(pose: Sequence[float], length: float, width: float, center_x: float = 0.0) -> np.ndarray:
    """World corners [4, 2] (CCW) of a rectangular body whose centre is `center_x` ahead of the pose."""
    x, y, yaw = pose[0], pose[1], pose[2]
    hx, hy = length / 2.0, width / 2.0
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]]) + np.array([center_x, 0.0])
    c, s = math.cos(yaw), math.sin(yaw)
    return local @ np.array([[c, s], [-s, c]]) + np.array([x, y])


def free_path_exists(world: World, clearance_m: float, resolution_m: float = 0.05,
                     margin_m: float = 2.0) -> bool:
    """Whether start and goal are connected through cells at least `clearance_m` from any obstacle
    (an 8-connected grid flood fill over the world's bounds plus `margin_m`)."""
    xmin, ymin, xmax, ymax = world.bounds(margin_m)
    xs = np.arange(xmin, xmax + resolution_m, resolution_m)
    ys = np.arange(ymin, ymax + resolution_m, resolution_m)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    geom = WorldGeometry(world)
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    free = np.empty(len(pts), dtype=bool)
    for i in range(0, len(pts), 4096):  # bounded memory for big worlds
        free[i:i + 4096] = geom.distance(pts[i:i + 4096]) >= clearance_m
    return _start_and_goal_connected(free.reshape(gx.shape), world, (xmin, ymin), resolution_m)


def footprint_path_exists(world: World, clearance_m: float, resolution_m: float = 0.05,
                          margin_m: float = 1.0) -> bool:
    """Whether start and goal are connected on an occupancy grid of the world (cells whose centre
    lies inside an obstacle) inflated by `clearance_m`: free cells are at least clearance_m +
    resolution_m from every occupied cell centre (the extra cell keeps it conservative), found by
    a Euclidean distance transform and an 8-connected labelling. Much faster than
    `free_path_exists` on worlds of many obstacles; used by the generators of docs/worlds.md."""
    from scipy import ndimage

    xmin, ymin, xmax, ymax = world.bounds(margin_m)
    xs = np.arange(xmin, xmax + resolution_m, resolution_m)
    ys = np.arange(ymin, ymax + resolution_m, resolution_m)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    occupied = np.zeros(gx.shape, dtype=bool)
    for o in world.obstacles:  # each obstacle tests only the cells of its bounding box
        lo, hi = (np.asarray(o.center) - o.radius, np.asarray(o.center) + o.radius) if isinstance(o, Circle) \
            else (o.outline().min(axis=0), o.outline().max(axis=0))
        i0, j0 = np.maximum(np.floor((lo - (xmin, ymin)) / resolution_m).astype(int), 0)
        i1, j1 = np.minimum(np.ceil((hi - (xmin, ymin)) / resolution_m).astype(int) + 1, gx.shape)
        sub = np.stack([gx[i0:i1, j0:j1].ravel(), gy[i0:i1, j0:j1].ravel()], axis=1)
        if isinstance(o, Circle):
            inside = np.hypot(sub[:, 0] - o.center[0], sub[:, 1] - o.center[1]) <= o.radius
        else:
            inside = points_in_polygon(sub, o.outline())
        occupied[i0:i1, j0:j1] |= inside.reshape(i1 - i0, j1 - j0)
    free = ndimage.distance_transform_edt(~occupied, sampling=resolution_m) >= clearance_m + resolution_m
    return _start_and_goal_connected(free, world, (xmin, ymin), resolution_m)


def _start_and_goal_connected(free: np.ndarray, world: World, origin, resolution_m: float) -> bool:
    """Whether the world's start and goal lie in one 8-connected region of free grid cells."""
    from scipy import ndimage

    def cell(p):
        return (int(round((p[0] - origin[0]) / resolution_m)), int(round((p[1] - origin[1]) / resolution_m)))

    s, g = cell(world.start), cell(world.goal)
    if not free[s] or not free[g]:
        return False
    labels, _ = ndimage.label(free, structure=np.ones((3, 3), dtype=int))
    return bool(labels[s] == labels[g])
