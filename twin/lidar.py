"""The twin's LiDAR: scan geometry (beam angles, ranges -> body-frame points, the planner's field of
view), `rayTestBatch` ray casting from the sensor's mount pose, and range noise and dropouts.

The sensor's figures are smartbsp.lidar's `LidarParams`; a beam ``i`` points at ``beam_angles(params)[i]``
in the sensor frame. A range is NaN when the beam gave no valid return (nothing within range, closer
than the minimum range, or a dropout). Nothing here imports a simulator: the client is injected.
"""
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
    a = beam_angles(params) + params.mount_yaw_rad
    pts = np.stack([params.mount_x_m + r * np.cos(a), params.mount_y_m + r * np.sin(a)], axis=1)
    if keep_nan:
        return pts
    return pts[np.isfinite(r)]


def filter_to_fov(points: np.ndarray, fov_rad: float, range_m: float,
                  origin: Sequence[float] = (0.0, 0.0)) -> np.ndarray:
    """Body-frame points [N, 2] within the planner's field of view and range around `origin`.

    Keeps finite points with |bearing| <= fov/2 and distance <= range_m, measured from `origin`
    (the body origin by default), as the paper's car fed its planner.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    d = pts - np.asarray(origin, dtype=np.float64)
    finite = np.all(np.isfinite(d), axis=1)
    d_f = np.where(finite[:, None], d, 0.0)
    dist = np.hypot(d_f[:, 0], d_f[:, 1])
    bearing = np.arctan2(d_f[:, 1], d_f[:, 0])
    keep = finite & (dist <= range_m) & (np.abs(bearing) <= fov_rad / 2.0 + 1e-12)
    return pts[keep]


def ray_endpoints(pose: Sequence[float], params: LidarParams, z: Optional[float] = None):
    """Ray start and end points, each [beams, 3], in the world for a body pose (x, y, yaw).

    Rays start at the sensor and end at max range; `z` defaults to the mount height (the car is
    assumed level). A hit at fraction f of the ray is at range f * max_range_m.
    """
    sx, sy, syaw = mount_pose_world(pose, params)
    height = params.mount_z_m if z is None else float(z)
    world_angles = syaw + beam_angles(params)
    starts = np.empty((params.beams, 3))
    starts[:, 0] = sx
    starts[:, 1] = sy
    starts[:, 2] = height
    ends = starts.copy()
    ends[:, 0] += params.max_range_m * np.cos(world_angles)
    ends[:, 1] += params.max_range_m * np.sin(world_angles)
    return starts, ends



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


class BulletLidar:
    """A planar LiDAR in an injected PyBullet client.

    `scan(pose)` casts `params.beams` rays from the mount pose of a body at (x, y, yaw) and returns
    ranges [beams] in the sensor's beam order (beam_angles); NaN where nothing was hit
    within range, closer than min_range, or the beam dropped out. Noise and dropouts come from the
    `rng` passed in (a seeded np.random.Generator); without one the scan is exact. Rays run at the
    mount height, above the car's own collision shapes, so the car never sees itself.
    """

    def __init__(self, client, params: LidarParams, rng: Optional[np.random.Generator] = None,
                 num_threads: int = 1):
        if rng is None and (params.range_noise_std_m > 0 or params.dropout_prob > 0):
            raise ValueError("LiDAR noise or dropouts need an np.random.Generator (rng=...)")
        self.client = client
        self.params = params
        self.rng = rng
        self.num_threads = num_threads
        self.last_hit_ids = np.zeros(0, dtype=int)

    def exact_ranges(self, pose: Sequence[float]) -> np.ndarray:
        """Noise-free ranges [beams] (NaN for no return)."""
        starts, ends = ray_endpoints(pose, self.params)
        hits = self.client.rayTestBatch(starts.tolist(), ends.tolist(), numThreads=self.num_threads)
        ids = np.fromiter((h[0] for h in hits), dtype=np.int64, count=len(hits))
        frac = np.fromiter((h[2] for h in hits), dtype=np.float64, count=len(hits))
        self.last_hit_ids = ids
        ranges = np.where(ids >= 0, frac * self.params.max_range_m, np.nan)
        return validate_ranges(ranges, self.params)

    def scan(self, pose: Sequence[float]) -> np.ndarray:
        ranges = self.exact_ranges(pose)
        if self.rng is not None:
            ranges = corrupt_ranges(ranges, self.params, self.rng)
        return ranges

    def scan_points(self, pose: Sequence[float]) -> np.ndarray:
        """The scan as body-frame points [N, 2] (beams without a return dropped)."""
        return ranges_to_body_points(self.scan(pose), self.params)
