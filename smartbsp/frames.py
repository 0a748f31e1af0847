"""Planar frames and the rigid transforms between them, named once (numpy only, Python 3.8).

Axes everywhere are REP 103's: x forward, y left, angles counter-clockwise. A pose (x, y, yaw) is a
child frame's origin and heading in its parent. The frames the product uses:

- `world`: the twin's ground truth, or on the car the odometry frame (where the car started).
- `body`: the vehicle, origin at the rear-axle centre (the car) or the wheel axle (diffdrive).
- `lidar`: the sensor, at its mount pose in `body` (the Waveshare kit's faces backwards).
- `planning`: the polar grid's frame: the LiDAR's position with the body's heading.

`to_parent(points, pose)` takes points from a frame into its parent, `to_child` the other way.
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
    return np.stack([pose[0] + c * p[:, 0] - s * p[:, 1], pose[1] + s * p[:, 0] + c * p[:, 1]], axis=1)


def to_child(points: np.ndarray, pose: Sequence[float]) -> np.ndarray:
    """Points [N, 2] in the parent frame -> the frame at `pose`."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = p[:, 0] - pose[0], p[:, 1] - pose[1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=1)
