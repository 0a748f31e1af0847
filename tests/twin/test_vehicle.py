"""The twin's vehicles against physics we can compute: bicycle radius, Ackermann angles, limits."""
import math
import os

import numpy as np
import pytest

from smartbsp.vehicle import JETRACER, PAPER_DIFFDRIVE, VEHICLES, ackermann_wheel_angles
from twin.bullet_world import build_ground
from twin.timing import Timing
from twin.urdf import asset_path, diffdrive_urdf, jetracer_urdf
from twin.vehicle import AckermannCar, DiffDriveRobot, make_vehicle

DT = 1.0 / 250.0


def run(client, vehicle, seconds, record_after=None):
    poses = []
    for i in range(int(round(seconds / DT))):
        vehicle.apply(DT)
        client.stepSimulation()
        if record_after is not None and i * DT >= record_after:
            poses.append(vehicle.pose())
    return np.asarray(poses)


def fit_circle_radius(xy):
    a = np.c_[2 * xy, np.ones(len(xy))]
    cx, cy, c = np.linalg.lstsq(a, (xy ** 2).sum(axis=1), rcond=None)[0]
    return math.sqrt(c + cx * cx + cy * cy)


@pytest.fixture
def car(client):
    build_ground(client)
    return AckermannCar(client)


@pytest.mark.parametrize("steer", [0.2, 0.4, -0.6])
def test_turning_radius_matches_bicycle_model(client, car, steer):
    car.command(0.3, steer)
    poses = run(client, car, 7.0, record_after=1.5)  # after the speed and steering ramps
    radius = fit_circle_radius(poses[:, :2])
    expected = JETRACER.wheelbase_m / math.tan(abs(steer))
    assert radius == pytest.approx(expected, rel=0.05)
    # turning the commanded way: yaw grows for a left (positive) steer
    assert np.sign(np.unwrap(poses[:, 2])[-1] - poses[0, 2]) == np.sign(steer)


def test_inner_wheel_turns_more_and_matches_ackermann(client, car):
    for steer in (0.3, -0.5):
        car.command(0.1, steer)
        run(client, car, 1.0)
        left, right = car.wheel_angles()
        exp_left, exp_right = ackermann_wheel_angles(steer, JETRACER.wheelbase_m, JETRACER.track_m)
        assert left == pytest.approx(exp_left, abs=0.01)
        assert right == pytest.approx(exp_right, abs=0.01)
        inner, outer = (left, right) if steer > 0 else (right, left)
        assert abs(inner) > abs(outer) + 0.05  # not PyBullet racecar's single angle


def test_speed_and_steering_saturate_and_rates_are_limited(client, car):
    car.command(5.0, 2.0)
    assert car.target_speed == JETRACER.max_speed_mps and car.target_steer == JETRACER.max_steer_rad
    steers, speeds = [], []
    for _ in range(int(0.1 / DT)):
        car.apply(DT)
        client.stepSimulation()
        steers.append(car.steer)
        speeds.append(car.speed)
    assert max(np.diff(steers)) <= JETRACER.max_steer_rate_radps * DT + 1e-12
    assert steers[-1] == pytest.approx(JETRACER.max_steer_rate_radps * 0.1)
    assert speeds[-1] == pytest.approx(JETRACER.max_accel_mps2 * 0.1)
    car.command(-5.0, -2.0)
    assert car.target_speed == -JETRACER.max_speed_mps and car.target_steer == -JETRACER.max_steer_rad

    # straight at a commanded 1 m/s: the car settles at its 0.3 m/s top speed
    car.set_pose((0.0, 0.0, 0.0))
    car.command(1.0, 0.0)
    run(client, car, 1.0)
    x0 = car.pose()[0]
    run(client, car, 2.0)
    assert (car.pose()[0] - x0) / 2.0 == pytest.approx(JETRACER.max_speed_mps, rel=0.05)
    assert abs(car.pose()[1]) < 0.01


def test_pose_is_the_rear_axle_and_set_pose_round_trips(client, car):
    car.set_pose((1.0, -2.0, 0.7))
    run(client, car, 0.2)
    x, y, yaw = car.pose()
    assert (x, y, yaw) == pytest.approx((1.0, -2.0, 0.7), abs=2e-3)
    link = client.getLinkState(car.body_id, car.joints["rear_left_wheel_joint"], computeForwardKinematics=True)
    # the rear-left wheel centre sits track/2 to the left of the pose
    expected = (x - math.sin(yaw) * JETRACER.track_m / 2, y + math.cos(yaw) * JETRACER.track_m / 2)
    assert link[4][:2] == pytest.approx(expected, abs=2e-3)


@pytest.mark.parametrize("name, speed, yaw_rate", [("diffdrive", 0.2, 0.5), ("jackal", 0.5, 0.5)])
def test_diffdrive_turns_on_the_commanded_radius(client, name, speed, yaw_rate):
    build_ground(client)
    robot = make_vehicle(client, name)
    assert isinstance(robot, DiffDriveRobot)
    robot.command(speed, yaw_rate)
    poses = run(client, robot, 8.0, record_after=1.0)
    assert fit_circle_radius(poses[:, :2]) == pytest.approx(speed / yaw_rate, rel=0.06)
    robot.command(5.0, -9.0)
    assert robot.target_speed == VEHICLES[name].max_speed_mps
    assert robot.target_yaw_rate == -VEHICLES[name].max_yaw_rate_radps


def test_jackal_preset_is_the_published_robot_with_its_hokuyo():
    from smartbsp.lidar import lidar_for_vehicle

    j = VEHICLES["jackal"]
    assert (j.length_m, j.width_m, j.max_speed_mps, j.max_yaw_rate_radps) == (0.508, 0.430, 2.0, 4.0)
    lidar = lidar_for_vehicle(j)
    assert (lidar.name, lidar.beams, lidar.fov_deg, lidar.max_range_m) == ("hokuyo_ust10", 720, 270.0, 30.0)
    assert (lidar.mount_x_m, lidar.mount_yaw_rad) == (0.12, 0.0)
    assert lidar_for_vehicle(VEHICLES["jetracer"]).name == "rplidar_a1"


def test_missing_joint_fails_loudly(client, tmp_path):
    broken = jetracer_urdf().replace("front_left_steer_joint", "front_left_hinge")
    path = tmp_path / "broken.urdf"
    path.write_text(broken)
    with pytest.raises(KeyError, match="front_left_steer_joint"):
        AckermannCar(client, urdf_path=str(path))


def test_unknown_vehicle_name_is_an_error(client):
    with pytest.raises(ValueError, match="unknown vehicle"):
        make_vehicle(client, "tank")


def test_shipped_urdfs_are_generated_from_the_params():
    with open(asset_path("jetracer.urdf"), encoding="utf-8") as fh:
        assert fh.read() == jetracer_urdf(JETRACER)
    with open(asset_path("diffdrive.urdf"), encoding="utf-8") as fh:
        assert fh.read() == diffdrive_urdf(PAPER_DIFFDRIVE)
    assert os.path.dirname(asset_path("jetracer.urdf")).endswith(os.path.join("twin", "assets"))


def test_mass_and_geometry_come_from_params(client):
    car = AckermannCar(client)
    total = sum(client.getDynamicsInfo(car.body_id, j)[0] for j in [-1] + list(car.joints.values()))
    assert total == pytest.approx(JETRACER.mass_kg, rel=0.01)
    aabb_min, aabb_max = client.getAABB(car.body_id, -1)
    assert aabb_max[0] - aabb_min[0] == pytest.approx(JETRACER.length_m, abs=0.01)
    assert aabb_max[1] - aabb_min[1] == pytest.approx(JETRACER.width_m, abs=0.01)


def test_timing_is_checked_at_construction():
    t = Timing()
    assert (t.steps_per_control, t.controls_per_lidar, t.steps_per_lidar) == (5, 5, 25)
    assert t.dt == pytest.approx(0.004)
    assert Timing(240, 60, 10).steps_per_control == 4
    with pytest.raises(ValueError, match="physics_hz / control_hz"):
        Timing(240, 50, 10)  # 4.8 physics steps per control tick
    with pytest.raises(ValueError, match="control_hz / lidar_hz"):
        Timing(250, 50, 15)
    with pytest.raises(ValueError):
        Timing(250, 0, 10)
