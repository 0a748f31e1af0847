"""Trackers drive a kinematic bicycle / unicycle model (plain numpy, here) along a line and a circle."""
import math

import numpy as np
import pytest

from deploy.tracker import (
    DiffDrivePIDTracker,
    PIDHeadingTracker,
    PIDTrackerConfig,
    PurePursuitConfig,
    PurePursuitTracker,
    cross_track_error,
    lookahead_point,
)
from smartbsp.frames import to_parent, wrap_angle
from smartbsp.vehicle import JETRACER

L = JETRACER.wheelbase_m
DT = 0.02  # 50 Hz control
MAX_STEER = JETRACER.max_steer_rad


def bicycle_step(pose, speed, steer, dt=DT):
    x, y, yaw = pose
    steer = float(np.clip(steer, -MAX_STEER, MAX_STEER))
    return (x + speed * math.cos(yaw) * dt, y + speed * math.sin(yaw) * dt,
            wrap_angle(yaw + speed * math.tan(steer) / L * dt))


def unicycle_step(pose, speed, omega, dt=DT):
    x, y, yaw = pose
    return x + speed * math.cos(yaw) * dt, y + speed * math.sin(yaw) * dt, wrap_angle(yaw + omega * dt)


LINE = np.stack([np.linspace(0.0, 12.0, 241), np.zeros(241)], axis=1)
_th = np.linspace(-math.pi / 2, 3 * math.pi / 2 - 0.2, 400)  # radius 1 m, centre (0, 1), CCW from (0, 0)
CIRCLE = np.stack([np.cos(_th), 1.0 + np.sin(_th)], axis=1)


def drive(tracker, path, pose, seconds, step=bicycle_step):
    errors = []
    for _ in range(int(seconds / DT)):
        a, b = tracker.update(path, pose, DT)
        pose = step(pose, a, b)
        errors.append(cross_track_error(path, pose[:2]))
    return np.asarray(errors), pose


TRACKERS = {
    "pid": lambda: PIDHeadingTracker(PIDTrackerConfig()),
    "pure_pursuit": lambda: PurePursuitTracker(PurePursuitConfig()),
}


@pytest.mark.parametrize("name", sorted(TRACKERS))
def test_straight_line_converges_from_an_offset(name):
    errors, pose = drive(TRACKERS[name](), LINE, (0.0, 0.25, 0.3), 20.0)
    assert errors[0] > 0.2
    assert errors.max() < 0.4  # no overshoot into a wide oscillation
    assert errors[-250:].max() < 0.01  # last 5 s on the line
    assert pose[0] > 5.0  # it made progress along the line
    assert abs(pose[2]) < 0.05


@pytest.mark.parametrize("name", sorted(TRACKERS))
def test_circle_of_radius_one_metre(name):
    errors, pose = drive(TRACKERS[name](), CIRCLE, (0.0, 0.0, 0.0), 15.0)
    # Steady state on a 1 m circle with a 0.3 m look-ahead: the chord cuts inside by
    # about l_d^2 / (8 R) ~ 1 cm for pure pursuit; the heading PID's offset is of the same order.
    assert errors[100:].max() < 0.05
    assert errors.max() < 0.08


def test_diffdrive_tracker_follows_line_and_circle():
    errors, _ = drive(DiffDrivePIDTracker(), LINE, (0.0, -0.3, -0.4), 20.0, unicycle_step)
    assert errors[-250:].max() < 0.01
    errors, _ = drive(DiffDrivePIDTracker(), CIRCLE, (0.0, 0.0, 0.0), 15.0, unicycle_step)
    assert errors[100:].max() < 0.05


def test_commands_saturate_and_speed_is_constant():
    behind = np.array([[0.0, 0.0], [-1.0, 0.0]])  # path straight behind: full lock
    for tracker in (PIDHeadingTracker(), PurePursuitTracker()):
        speed, steer = tracker.update(behind, (0.0, 0.0, 0.0), DT)
        assert speed == pytest.approx(0.3)
        assert abs(steer) == pytest.approx(MAX_STEER)
    speed, omega = DiffDrivePIDTracker().update(behind, (0.0, 0.0, 0.0), DT)
    assert abs(omega) == pytest.approx(2.0)


def test_lookahead_and_frames():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    np.testing.assert_allclose(lookahead_point(path, (0.5, 0.1), 0.3), [0.8, 0.0])
    np.testing.assert_allclose(lookahead_point(path, (0.9, 0.0), 0.5), [1.0, 0.4])
    np.testing.assert_allclose(lookahead_point(path, (1.0, 0.9), 0.5), [1.0, 1.4])  # extrapolated
    world = to_parent(np.array([[1.0, 0.0], [0.0, 1.0]]), (2.0, 3.0, math.pi / 2))
    np.testing.assert_allclose(world, [[2.0, 4.0], [1.0, 3.0]], atol=1e-12)
    with pytest.raises(ValueError):
        lookahead_point(np.zeros((1, 2)), (0, 0), 0.3)
