"""One time base for the twin: physics, control and LiDAR rates derived from the physics step."""
import math
from dataclasses import dataclass


def _ratio(num: float, den: float, what: str) -> int:
    q = num / den
    n = int(round(q))
    if n < 1 or not math.isclose(q, n, rel_tol=0.0, abs_tol=1e-9):
        raise ValueError(f"{what}: {num:g} Hz / {den:g} Hz = {q:g} is not a whole number of steps")
    return n


@dataclass(frozen=True)
class Timing:
    """Physics, control and LiDAR rates (Hz). Checked at construction: the physics rate must be a
    whole multiple of the control rate and the control rate a whole multiple of the LiDAR rate,
    so every control tick falls on a physics step and every scan on a control tick.

    Defaults: 250 / 50 / 10 Hz. (PyBullet's customary 240 Hz does not divide into a 50 Hz control
    loop: 240 / 50 = 4.8 steps, so `Timing(240, 50, 10)` raises ValueError; 240 / 60 / 10 and
    240 / 40 / 10 are consistent alternatives.)
    """

    physics_hz: float = 250.0
    control_hz: float = 50.0
    lidar_hz: float = 10.0

    def __post_init__(self):
        for name in ("physics_hz", "control_hz", "lidar_hz"):
            if not getattr(self, name) > 0:
                raise ValueError(f"Timing.{name} must be > 0, got {getattr(self, name)!r}")
        _ratio(self.physics_hz, self.control_hz, "Timing physics_hz / control_hz")
        _ratio(self.control_hz, self.lidar_hz, "Timing control_hz / lidar_hz")

    @property
    def dt(self) -> float:
        """The one physics time step (s); everything else is a whole number of these."""
        return 1.0 / self.physics_hz

    @property
    def steps_per_control(self) -> int:
        return _ratio(self.physics_hz, self.control_hz, "physics/control")

    @property
    def controls_per_lidar(self) -> int:
        return _ratio(self.control_hz, self.lidar_hz, "control/lidar")

    @property
    def steps_per_lidar(self) -> int:
        return self.steps_per_control * self.controls_per_lidar

    @property
    def control_dt(self) -> float:
        return self.steps_per_control * self.dt
