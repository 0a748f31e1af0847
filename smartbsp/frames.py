"""Planar frames and the rigid transforms between them, named once (numpy only, Python 3.8).

Axes everywhere are REP 103's: x forward, y left, angles counter-clockwise. A pose (x, y, yaw) is a
child frame's origin and heading in its parent. The frames the product uses:

- `world`: the twin's ground truth, or on the car the odometry frame (where the car started).
- `body`: the vehicle, origin at the rear-axle centre (the car) or the wheel axle (diffdrive).
- `lidar`: the sensor, at its mount pose in `body` (the Waveshare kit's faces backwards).
- `planning`: the polar grid's frame: the LiDAR's position with the body's heading.

`to_parent(points, pose)` takes points from a frame into its parent, `to_child` the other way.

Point sets are [N, 2] arrays worked on column by column: numpy's reductions along a two-long row
axis (`.sum(axis=1)`, `.all(axis=1)`) and boolean row indexing cost 5-10x as much as the column
arithmetic and `compress` below (numpy 2.4; docs/benchmarks.md), and these run on every scan.
"""
import math
from typing import Sequence, Tuple

import numpy as np

Pose = Tuple[float, float, float]


def wrap_angle(a):
    """Angle (a float or an array) in [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def compose(parent: Sequence[float], child: Sequence[float]) -> Pose:
    """Pose of `child` (given in `parent`'s frame) in `parent`'s own parent."""
    c, s = math.cos(parent[2]), math.sin(parent[2])
    return (float(parent[0] + c * child[0] - s * child[1]), float(parent[1] + s * child[0] + c * child[1]),
            float(parent[2] + child[2]))


def to_parent(points: np.ndarray, pose: Sequence[float]) -> np.ndarray:
    """Points [N, 2] in the frame at `pose` -> the parent frame."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    out = np.empty_like(p)
    out[:, 0] = pose[0] + c * p[:, 0] - s * p[:, 1]
    out[:, 1] = pose[1] + s * p[:, 0] + c * p[:, 1]
    return out


def to_child(points: np.ndarray, pose: Sequence[float]) -> np.ndarray:
    """Points [N, 2] in the parent frame -> the frame at `pose`."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = p[:, 0] - pose[0], p[:, 1] - pose[1]
    out = np.empty_like(p)
    out[:, 0] = c * dx + s * dy
    out[:, 1] = -s * dx + c * dy
    return out


def finite_rows(points: np.ndarray) -> np.ndarray:
    """The points [N, 2] whose two coordinates are finite."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return p.compress(np.isfinite(p[:, 0]) & np.isfinite(p[:, 1]), axis=0)


def within(points: np.ndarray, centre: Sequence[float], radius: float) -> np.ndarray:
    """The points [N, 2] no farther than `radius` from `centre` (x, y)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    dx, dy = p[:, 0] - float(centre[0]), p[:, 1] - float(centre[1])
    return p.compress(dx * dx + dy * dy <= radius * radius, axis=0)
