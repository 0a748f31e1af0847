"""The LiDAR's figures: a planar scanning sensor's parameters and mount, the presets, a vehicle's LiDAR.

Frames (smartbsp/frames.py, REP 103): x forward, y left, angles counter-clockwise. A scan is an array of
ranges, one per beam, in the *sensor* frame, which sits at ``(mount_x, mount_y)`` in the body frame,
rotated by ``mount_yaw``; beams run counter-clockwise from -fov/2.

Plain data: the car's stack (deploy/stack.py) takes the LiDAR's field of view and mount yaw from
here, the twin its whole sensor. The twin's scan geometry, ray casting and noise are in twin/lidar.py;
the car's drivers (deploy/lidar/) decode their own sensor's samples into body-frame points.
"""
import math
from dataclasses import dataclass
from typing import Optional


@dataclass(frozen=True)
class LidarParams:
    """A planar scanning LiDAR and its mount. Defaults: RPLIDAR A1 on the Waveshare JetRacer kit."""

    name: str = "rplidar_a1"
    beams: int = 360
    fov_deg: float = 360.0  # angular range, centred on the sensor's x axis
    min_range_m: float = 0.15
    max_range_m: float = 12.0
    rate_hz: float = 10.0
    range_noise_std_m: float = 0.0  # Gaussian range noise (A1 datasheet: ~1% of range; off by default)
    dropout_prob: float = 0.0  # probability that a beam returns nothing
    mount_x_m: float = 0.06
    mount_y_m: float = 0.0
    mount_z_m: float = 0.16
    mount_yaw_rad: float = math.pi  # the Waveshare kit mounts the LiDAR facing backwards

    def __post_init__(self):
        if self.beams < 1:
            raise ValueError(f"LidarParams.beams must be >= 1, got {self.beams!r}")
        if not 0.0 < self.fov_deg <= 360.0:
            raise ValueError(f"LidarParams.fov_deg must be in (0, 360], got {self.fov_deg!r}")
        if not 0.0 <= self.min_range_m < self.max_range_m:
            raise ValueError("LidarParams needs 0 <= min_range_m < max_range_m")
        if self.rate_hz <= 0.0:
            raise ValueError("LidarParams.rate_hz must be > 0")
        if self.range_noise_std_m < 0.0 or not 0.0 <= self.dropout_prob <= 1.0:
            raise ValueError("LidarParams noise must be >= 0 and dropout_prob in [0, 1]")

    @property
    def fov_rad(self) -> float:
        return math.radians(self.fov_deg)

    @property
    def angle_increment_rad(self) -> float:
        """Angle between neighbouring beams; a full circle does not repeat its first beam."""
        if self.fov_deg >= 360.0:
            return 2.0 * math.pi / self.beams
        return self.fov_rad / max(self.beams - 1, 1)

    def with_mount(self, x: float, y: float, z: float, yaw: float) -> "LidarParams":
        from dataclasses import replace

        return replace(self, mount_x_m=x, mount_y_m=y, mount_z_m=z, mount_yaw_rad=yaw)


RPLIDAR_A1 = LidarParams()
# The Jackal's Hokuyo UST-10LX as its Gazebo model simulates it for BARN (jackal_description
# hokuyo_ust10.urdf.xacro: 720 samples over 270 deg, 0.1-30 m, 50 Hz; docs/vehicle.md).
HOKUYO_UST10 = LidarParams(name="hokuyo_ust10", beams=720, fov_deg=270.0, min_range_m=0.1, max_range_m=30.0,
                           rate_hz=50.0, mount_x_m=0.0, mount_z_m=0.0, mount_yaw_rad=0.0)
LIDARS = {p.name: p for p in (RPLIDAR_A1, HOKUYO_UST10)}


def lidar_for_vehicle(vehicle, base: Optional[LidarParams] = None) -> LidarParams:
    """`base` (default: the vehicle's own `lidar_model`, else the RPLIDAR A1) with the mount pose
    taken from a vehicle's params (anything with lidar_mount_* fields)."""
    if base is None:
        base = LIDARS[getattr(vehicle, "lidar_model", RPLIDAR_A1.name)]
    return base.with_mount(vehicle.lidar_mount_x_m, vehicle.lidar_mount_y_m, vehicle.lidar_mount_z_m,
                           vehicle.lidar_mount_yaw_rad)
