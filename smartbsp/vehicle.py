"""Vehicle figures and the kinematic bicycle / Ackermann geometry, plain numpy.

Every figure is documented in docs/vehicle.md with where it came from.
"""
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class VehicleParams:
    """Physical limits of an Ackermann car. Defaults: the Waveshare JetRacer (1:18 class)."""

    name: str = "jetracer"
    wheelbase_m: float = 0.145
    track_m: float = 0.145  # front wheel centre to centre
    length_m: float = 0.24
    width_m: float = 0.17
    wheel_radius_m: float = 0.0325
    mass_kg: float = 1.3
    max_steer_rad: float = 0.6
    max_steer_rate_radps: float = 3.0
    max_speed_mps: float = 0.3
    max_accel_mps2: float = 1.0
    # Added for the twin (all in the body frame: origin at the rear-axle centre on the ground plane,
    # x forward, y left). See docs/vehicle.md for where each figure comes from.
    wheel_width_m: float = 0.025
    body_height_m: float = 0.05
    body_center_x_m: float = 0.0725  # chassis centre ahead of the rear axle (wheelbase / 2)
    ground_clearance_m: float = 0.02  # chassis underside above the ground
    lidar_mount_x_m: float = 0.06
    lidar_mount_y_m: float = 0.0
    lidar_mount_z_m: float = 0.16
    lidar_mount_yaw_rad: float = math.pi  # the Waveshare kit mounts the RPLIDAR facing backwards
    lidar_model: str = "rplidar_a1"  # a key of smartbsp.lidar.LIDARS

    @property
    def min_turning_radius_m(self) -> float:
        return self.wheelbase_m / math.tan(self.max_steer_rad)

    @property
    def rear_overhang_m(self) -> float:
        """Chassis length behind the rear axle."""
        return self.length_m / 2.0 - self.body_center_x_m


    @property
    def steering(self) -> str:
        """What the command's second value is: a steering angle."""
        return "ackermann"


JETRACER = VehicleParams()


@dataclass(frozen=True)
class DiffDriveParams:
    """The paper's simulated differential-drive robot. Body frame origin: mid-axle on the ground."""

    name: str = "diffdrive"
    wheelbase_m: float = 0.15  # the paper's "wheelbase": left-right wheel separation
    wheel_radius_m: float = 0.05
    wheel_width_m: float = 0.02
    length_m: float = 0.20
    width_m: float = 0.17  # chassis between the wheels; the wheels stick out to 0.17 m overall
    body_height_m: float = 0.06
    body_center_x_m: float = 0.0
    ground_clearance_m: float = 0.02
    mass_kg: float = 1.5
    max_speed_mps: float = 0.3
    max_yaw_rate_radps: float = 2.0
    max_accel_mps2: float = 1.0
    max_yaw_accel_radps2: float = 6.0
    lidar_mount_x_m: float = 0.0
    lidar_mount_y_m: float = 0.0
    lidar_mount_z_m: float = 0.16
    lidar_mount_yaw_rad: float = 0.0
    lidar_model: str = "rplidar_a1"  # a key of smartbsp.lidar.LIDARS
    drive_torque_nm: float = 0.5  # per wheel, in the twin; traction, not the motor, limits the robot
    wheel_mass_kg: float = 0.04

    @property
    def rear_overhang_m(self) -> float:
        return self.length_m / 2.0 - self.body_center_x_m

    @property
    def steering(self) -> str:
        """What the command's second value is: a yaw rate."""
        return "yaw_rate"


PAPER_DIFFDRIVE = DiffDriveParams()

# Clearpath Jackal as used by BARN (docs/vehicle.md has the source of every figure): skid steer on
# four wheels, modelled as a differential drive on its track; footprint 0.508 x 0.430 m overall.
JACKAL = DiffDriveParams(
    name="jackal", wheelbase_m=0.37559, wheel_radius_m=0.098, wheel_width_m=0.04, length_m=0.508,
    width_m=0.430, body_height_m=0.184, body_center_x_m=0.0, ground_clearance_m=0.0655, mass_kg=17.0,
    max_speed_mps=2.0, max_yaw_rate_radps=4.0, max_accel_mps2=20.0, max_yaw_accel_radps2=25.0,
    lidar_mount_x_m=0.12, lidar_mount_y_m=0.0, lidar_mount_z_m=0.297, lidar_mount_yaw_rad=0.0,
    lidar_model="hokuyo_ust10", drive_torque_nm=8.0, wheel_mass_kg=0.477)
VEHICLES = {"jetracer": JETRACER, "diffdrive": PAPER_DIFFDRIVE, "jackal": JACKAL}  # by the name a world file gives


def diffdrive_wheel_speeds(speed: float, yaw_rate: float, wheel_separation: float, wheel_radius: float):
    """(left, right) wheel angular velocities (rad/s) for a body speed and yaw rate."""
    half = wheel_separation / 2.0
    return (speed - yaw_rate * half) / wheel_radius, (speed + yaw_rate * half) / wheel_radius


def yaw_rate_from_steer(speed: float, steer: float, wheelbase: float) -> float:
    """Bicycle model: yaw rate = v * tan(delta) / L."""
    return speed * math.tan(steer) / wheelbase


def steer_from_yaw_rate(speed: float, yaw_rate: float, wheelbase: float) -> float:
    """Inverse of the bicycle model; 0 when the car does not move (steering is then undefined)."""
    if abs(speed) < 1e-9:
        return 0.0
    return math.atan(yaw_rate * wheelbase / speed)


def ackermann_wheel_angles(steer: float, wheelbase: float, track: float):
    """(left, right) front wheel angles for a bicycle steering angle, from the common turn centre."""
    if abs(steer) < 1e-12:
        return 0.0, 0.0
    radius = wheelbase / math.tan(steer)  # signed: > 0 turning left
    left = math.atan(wheelbase / (radius - track / 2.0))
    right = math.atan(wheelbase / (radius + track / 2.0))
    return left, right


def clamp(value: float, low: float, high: float) -> float:
    return low if value < low else high if value > high else value
