"""Path trackers for the car and the differential-drive robot (numpy only, Python 3.8).

Input: a path [S, 2] in the world frame (e.g. the planner's body-frame path put in the world with
`smartbsp.frames.to_parent` at the pose it was planned from) and the current pose (x, y, yaw) of the body frame
(rear-axle centre for the car). Output: (speed m/s, steer rad) for the car, (speed m/s, yaw rate
rad/s) for the diffdrive robot.

- `PIDHeadingTracker`: the paper's controller, a PID on the heading error to a look-ahead point on
  the path, at constant speed.
- `PurePursuitTracker`: steer = atan(2 L sin(alpha) / l_d) toward the look-ahead point.
- `DiffDrivePIDTracker`: the same heading PID, commanding a yaw rate.

The look-ahead point is `lookahead_m` of arc length past the path point nearest the vehicle; past the
path's end it continues along the last segment, so the command stays smooth as the path runs out.
"""
import math
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np

from smartbsp.frames import wrap_angle
from smartbsp.vehicle import JETRACER, PAPER_DIFFDRIVE, DiffDriveParams, VehicleParams


def _check_path(path: np.ndarray) -> np.ndarray:
    p = np.asarray(path, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 2:
        raise ValueError(f"path must be an array [S >= 2, 2], got shape {p.shape!r}")
    return p


def nearest_on_path(path: np.ndarray, xy: Sequence[float]) -> Tuple[int, float, float]:
    """(segment index, fraction along it, distance) of the path point nearest `xy`."""
    p = _check_path(path)
    ax, ay = p[:-1, 0], p[:-1, 1]
    ex, ey = p[1:, 0] - ax, p[1:, 1] - ay
    qx, qy = float(xy[0]), float(xy[1])
    t = ((qx - ax) * ex + (qy - ay) * ey) / np.maximum(ex * ex + ey * ey, 1e-18)
    np.minimum(np.maximum(t, 0.0, out=t), 1.0, out=t)  # np.clip's Python wrapper costs 3x these two
    dx, dy = ax + t * ex - qx, ay + t * ey - qy
    d2 = dx * dx + dy * dy
    i = int(d2.argmin())
    return i, float(t[i]), math.sqrt(d2[i])


def cross_track_error(path: np.ndarray, xy: Sequence[float]) -> float:
    """Distance from `xy` to the path polyline."""
    return nearest_on_path(path, xy)[2]


def lookahead_point(path: np.ndarray, xy: Sequence[float], lookahead_m: float) -> np.ndarray:
    """The point `lookahead_m` of arc length past the path point nearest `xy` (extrapolated along
    the last segment beyond the end)."""
    p = _check_path(path)
    i, t, _ = nearest_on_path(p, xy)
    d = p[i + 1:] - p[i:-1]
    seg = np.hypot(d[:, 0], d[:, 1]).tolist()  # the segments from the nearest one on
    remaining = lookahead_m + t * seg[0]
    last = len(seg) - 1
    for j, length in enumerate(seg):  # plain floats: a path is walked 50 times a second
        if remaining <= length or j == last:
            if length < 1e-12:
                return p[i + j + 1].copy()
            return p[i + j] + d[j] * (remaining / length)
        remaining -= length
    raise AssertionError("unreachable")


def _bearing_error(target: np.ndarray, pose: Sequence[float]) -> float:
    return wrap_angle(math.atan2(target[1] - pose[1], target[0] - pose[0]) - pose[2])


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


@dataclass(frozen=True)
class PIDTrackerConfig:
    """The paper's heading PID at constant speed. Defaults tuned for the JetRacer at 0.3 m/s."""

    speed_mps: float = 0.3
    lookahead_m: float = 0.3
    kp: float = 1.5
    ki: float = 0.0
    kd: float = 0.05
    integral_limit: float = 0.5  # |integral of heading error| (rad s) is clipped to this
    vehicle: VehicleParams = JETRACER  # the steering limit

    @property
    def output_limit(self) -> float:
        return self.vehicle.max_steer_rad


@dataclass(frozen=True)
class PurePursuitConfig:
    speed_mps: float = 0.3
    lookahead_m: float = 0.3
    vehicle: VehicleParams = JETRACER  # the wheelbase and the steering limit


@dataclass(frozen=True)
class DiffDriveTrackerConfig:
    """Heading PID -> yaw rate for the paper's differential-drive robot, at constant speed."""

    speed_mps: float = 0.3
    lookahead_m: float = 0.3
    kp: float = 2.0
    ki: float = 0.0
    kd: float = 0.05
    integral_limit: float = 0.5
    vehicle: DiffDriveParams = PAPER_DIFFDRIVE  # the yaw-rate limit

    @property
    def output_limit(self) -> float:
        return self.vehicle.max_yaw_rate_radps


class _HeadingPID:
    def __init__(self, kp: float, ki: float, kd: float, integral_limit: float):
        self.kp, self.ki, self.kd, self.integral_limit = kp, ki, kd, integral_limit
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0
        self.prev_error: Optional[float] = None

    def __call__(self, error: float, dt: float) -> float:
        if dt > 0.0:
            self.integral = _clamp(self.integral + error * dt, -self.integral_limit, self.integral_limit)
        deriv = 0.0
        if self.prev_error is not None and dt > 0.0:
            deriv = wrap_angle(error - self.prev_error) / dt
        self.prev_error = error
        return self.kp * error + self.ki * self.integral + self.kd * deriv


class PIDHeadingTracker:
    """(speed, steer) from a PID on the heading error to the look-ahead point, at constant speed."""

    def __init__(self, config: PIDTrackerConfig = PIDTrackerConfig()):
        self.config = config
        self._pid = _HeadingPID(config.kp, config.ki, config.kd, config.integral_limit)
        self.last_error = 0.0

    def reset(self) -> None:
        self._pid.reset()

    def update(self, path: np.ndarray, pose: Sequence[float], dt: float) -> Tuple[float, float]:
        c = self.config
        self.last_error = _bearing_error(lookahead_point(path, pose, c.lookahead_m), pose)
        return c.speed_mps, _clamp(self._pid(self.last_error, dt), -c.output_limit, c.output_limit)


class PurePursuitTracker:
    """(speed, steer) by pure pursuit of the look-ahead point, at constant speed."""

    def __init__(self, config: PurePursuitConfig = PurePursuitConfig()):
        self.config = config

    def reset(self) -> None:
        """Pure pursuit has no state; present for symmetry with the PID tracker."""

    def update(self, path: np.ndarray, pose: Sequence[float], dt: float = 0.0) -> Tuple[float, float]:
        c, car = self.config, self.config.vehicle
        target = lookahead_point(path, pose, c.lookahead_m)
        alpha = _bearing_error(target, pose)
        ld = max(math.hypot(target[0] - pose[0], target[1] - pose[1]), 1e-6)
        if abs(alpha) > math.pi / 2.0:  # target behind: sin(alpha) would shrink; turn at full lock
            return c.speed_mps, math.copysign(car.max_steer_rad, alpha)
        steer = math.atan2(2.0 * car.wheelbase_m * math.sin(alpha), ld)
        return c.speed_mps, _clamp(steer, -car.max_steer_rad, car.max_steer_rad)


class DiffDrivePIDTracker(PIDHeadingTracker):
    """(speed, yaw rate): the same heading PID, its output a yaw rate for the differential-drive robot."""

    def __init__(self, config: DiffDriveTrackerConfig = DiffDriveTrackerConfig()):
        super().__init__(config)
