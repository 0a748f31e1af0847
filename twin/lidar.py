"""The twin's LiDAR: scan geometry (beam angles, ranges -> body-frame points, the planner's field of
view), ray casting from the sensor's mount pose against the world's obstacles, and range noise and
dropouts.

The sensor's figures are smartbsp.lidar's `LidarParams`; a beam ``i`` points at ``beam_angles(params)[i]``
in the sensor frame. A range is NaN when the beam gave no valid return (nothing within range, closer
than the minimum range, or a dropout). Nothing here imports a simulator.
"""
import functools
import logging
from typing import Optional, Sequence, Tuple

import numpy as np

from smartbsp.frames import compose
from smartbsp.lidar import LidarParams

log = logging.getLogger(__name__)


def beam_angles(params: LidarParams) -> np.ndarray:
    """Beam directions [beams] in the sensor frame (rad, CCW), from -fov/2 upward."""
    start = -params.fov_rad / 2.0
    return start + params.angle_increment_rad * np.arange(params.beams, dtype=np.float64)


def mount_pose_world(pose: Sequence[float], params: LidarParams) -> Tuple[float, float, float]:
    """(x, y, yaw) of the sensor in the world for a body pose (x, y, yaw) in the world."""
    return compose(pose, (params.mount_x_m, params.mount_y_m, params.mount_yaw_rad))


def ranges_to_sensor_points(ranges: np.ndarray, params: LidarParams) -> np.ndarray:
    """Points [beams, 2] in the sensor frame; NaN rows where the range is NaN."""
    r = np.asarray(ranges, dtype=np.float64)
    a = beam_angles(params)
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


def ranges_to_body_points(ranges: np.ndarray, params: LidarParams, keep_nan: bool = False) -> np.ndarray:
    """Scan -> points [N, 2] in the body frame (mount offset and mount yaw applied).

    With keep_nan=False (the default) beams without a return are dropped.
    """
    r = np.asarray(ranges, dtype=np.float64)
    cos_a, sin_a = _body_beam_directions(params)
    pts = np.empty((len(r), 2))
    pts[:, 0] = params.mount_x_m + r * cos_a
    pts[:, 1] = params.mount_y_m + r * sin_a
    if keep_nan:
        return pts
    return pts.compress(np.isfinite(r), axis=0)


@functools.lru_cache(maxsize=16)
def _body_beam_directions(params: LidarParams) -> Tuple[np.ndarray, np.ndarray]:
    """cos and sin [beams] of each beam's direction in the body frame (read-only: shared per params)."""
    a = beam_angles(params) + params.mount_yaw_rad
    cos_a, sin_a = np.cos(a), np.sin(a)
    cos_a.flags.writeable = sin_a.flags.writeable = False
    return cos_a, sin_a


def filter_to_fov(points: np.ndarray, fov_rad: float, range_m: float,
                  origin: Sequence[float] = (0.0, 0.0)) -> np.ndarray:
    """Body-frame points [N, 2] within the planner's field of view and range around `origin`.

    Keeps finite points with |bearing| <= fov/2 and distance <= range_m, measured from `origin`
    (the body origin by default), as the paper's car fed its planner.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    dx, dy = pts[:, 0] - float(origin[0]), pts[:, 1] - float(origin[1])
    finite = np.isfinite(dx) & np.isfinite(dy)
    dx, dy = np.where(finite, dx, 0.0), np.where(finite, dy, 0.0)
    keep = finite & (np.hypot(dx, dy) <= range_m) & (np.abs(np.arctan2(dy, dx)) <= fov_rad / 2.0 + 1e-12)
    return pts.compress(keep, axis=0)


def validate_ranges(ranges: np.ndarray, params: LidarParams) -> np.ndarray:
    """Copy of `ranges` with everything outside [min_range, max_range] (or not finite) set to NaN."""
    out = np.array(ranges, dtype=np.float64, copy=True)
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(out) | (out < params.min_range_m) | (out > params.max_range_m)
    out[bad] = np.nan
    return out



def corrupt_ranges(ranges: np.ndarray, params: LidarParams, rng: np.random.Generator) -> np.ndarray:
    """Add Gaussian range noise and dropouts drawn from `rng`, then re-apply the range limits.

    The same number of draws is taken whatever the ranges are, so a seed gives the same noise
    sequence in every world.
    """
    out = np.array(ranges, dtype=np.float64, copy=True)
    if params.range_noise_std_m > 0.0:
        out = out + rng.normal(0.0, params.range_noise_std_m, size=out.shape)
    if params.dropout_prob > 0.0:
        out[rng.random(out.shape) < params.dropout_prob] = np.nan
    return validate_ranges(out, params)


class RayCastLidar:
    """A planar LiDAR in the twin's world.

    `scan(pose)` casts `params.beams` rays from the mount pose of a body at (x, y, yaw) against the
    obstacles of `geometry` (a twin.geometry.WorldGeometry: exact ray-circle and ray-edge crossings,
    the obstacles' outlines at the mount height, where PyBullet's bodies are the same extruded
    shapes) and returns ranges [beams] in the sensor's beam order (beam_angles); NaN where nothing
    was hit within range, closer than min_range, or the beam dropped out. Noise and dropouts come
    from the `rng` passed in (a seeded np.random.Generator); without one the scan is exact. The car
    is not an obstacle: it never sees itself. Assign `geometry` when the world's obstacles change.
    """

    def __init__(self, geometry, params: LidarParams, rng: Optional[np.random.Generator] = None):
        if rng is None and (params.range_noise_std_m > 0 or params.dropout_prob > 0):
            raise ValueError("LiDAR noise or dropouts need an np.random.Generator (rng=...)")
        self.geometry = geometry
        self.params = params
        self.rng = rng

    def exact_ranges(self, pose: Sequence[float]) -> np.ndarray:
        """Noise-free ranges [beams] (NaN for no return)."""
        p = self.params
        sx, sy, syaw = mount_pose_world(pose, p)
        d = self.geometry.ray_distances((sx, sy), syaw + beam_angles(p)[0], p.angle_increment_rad, p.beams,
                                        p.max_range_m)
        return validate_ranges(np.where(np.isfinite(d), d, np.nan), p)

    def scan(self, pose: Sequence[float]) -> np.ndarray:
        ranges = self.exact_ranges(pose)
        if self.rng is not None:
            ranges = corrupt_ranges(ranges, self.params, self.rng)
        return ranges

    def scan_points(self, pose: Sequence[float]) -> np.ndarray:
        """The scan as body-frame points [N, 2] (beams without a return dropped)."""
        return ranges_to_body_points(self.scan(pose), self.params)
