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

    @property
    def min_turning_radius_m(self) -> float:
        return self.wheelbase_m / math.tan(self.max_steer_rad)


JETRACER = VehicleParams()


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
