"""The ROS node's parameters and message conversions (deploy/ros.py), without ROS installed."""
import argparse
import math

import numpy as np
import pytest

from deploy.cmd_drive import add_arguments
from deploy.planner import Planner, PlannerConfig
from deploy.ros import (
    grid_cell_outline,
    laser_to_body_points,
    quaternion_of_yaw,
    ranges_for_message,
    read_parameters,
    yaw_of_quaternion,
)
from smartbsp.errors import InputError
from smartbsp.grid import GridSpec

YAW_PI = quaternion_of_yaw(math.pi)
ROLL_PI = (1.0, 0.0, 0.0, 0.0)  # upside down: x stays, y and z flip


def test_parameters_default_to_the_drive_flags():
    drive = argparse.ArgumentParser()
    add_arguments(drive)
    cli = vars(drive.parse_args(["--bridge", "serial:loop://", "--lidar", "udp://127.0.0.1:1", "--goal", "1", "2"]))
    params = vars(read_parameters(lambda name, default: default))
    shared = set(params) & set(cli)
    assert {"planner", "models", "providers", "tracker", "speed", "fov_deg", "range_m", "replan_fraction",
            "goal_tolerance", "time_limit"} <= shared
    assert {k: params[k] for k in shared - {"goal"}} == {k: cli[k] for k in shared - {"goal"}}
    assert params["goal"] is None and params["control_hz"] == 50.0 and params["base_frame"] == ""


def test_parameters_take_ros_values_and_name_the_bad_one():
    given = {"goal": [2, -1.5], "speed": 0.2, "planner": "exact", "fov_deg": 120, "no_log": True}
    params = read_parameters(lambda name, default: given.get(name, default))
    assert params.goal == (2.0, -1.5) and params.speed == 0.2 and params.planner == "exact" and params.no_log
    assert params.fov_deg == 120.0 and isinstance(params.fov_deg, float)
    for bad, field in (({"speed": "fast"}, "~speed"), ({"planner": "astar"}, "~planner"), ({"goal": [1]}, "~goal"),
                       ({"goal": "1 2"}, "~goal"), ({"odom_timeout": 0}, "~odom_timeout"),
                       ({"speed": True}, "~speed"), ({"range_m": float("nan")}, "~range_m"),
                       ({"no_log": "yes"}, "~no_log")):
        with pytest.raises(InputError, match=field):
            read_parameters(lambda name, default, bad=bad: bad.get(name, default))


def test_a_backwards_lidar_sees_ahead_what_its_rear_beam_measures():
    # the Waveshare kit: LiDAR 6 cm ahead of the rear axle, facing backwards (yaw pi)
    ranges = [1.0, 2.0, 0.5, float("inf"), float("nan"), 0.05]  # beams at 0, 90, 180, 270 deg, ...
    points = laser_to_body_points(ranges, 0.0, math.pi / 2, 0.15, 12.0, (0.06, 0.0, 0.1), YAW_PI)
    # beam 0 (laser +x) points backwards, beam 1 (laser +y) to the right, beam 2 forward;
    # inf, NaN and the range under range_min are no returns
    np.testing.assert_allclose(points, [[0.06 - 1.0, 0.0], [0.06, -2.0], [0.56, 0.0]], atol=1e-12)


def test_an_upside_down_lidar_mirrors_left_and_right():
    points = laser_to_body_points([1.0, 1.0], 0.0, math.pi / 2, 0.1, 5.0, (0.0, 0.0, 0.0), ROLL_PI)
    np.testing.assert_allclose(points, [[1.0, 0.0], [0.0, -1.0]], atol=1e-12)


def test_yaw_quaternion_round_trip():
    for yaw in (-3.0, -math.pi / 2, 0.0, 0.3, 2.5):
        assert yaw_of_quaternion(*quaternion_of_yaw(yaw)) == pytest.approx(yaw)
    # a quarter turn left about z, written out: (0, 0, sin 45 deg, cos 45 deg)
    np.testing.assert_allclose(quaternion_of_yaw(math.pi / 2), (0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)))


def test_no_return_is_plus_infinity_in_a_laser_scan():
    assert ranges_for_message(np.array([1.5, np.nan])) == [1.5, math.inf]


def test_cell_outlines_lie_on_the_grid_edges():
    spec = GridSpec(fov_deg=100.0, range_m=3.0)
    outline = grid_cell_outline(spec, 0, 0)
    r = np.hypot(outline[:, 0], outline[:, 1])
    a = np.arctan2(outline[:, 1], outline[:, 0])
    np.testing.assert_allclose(r[:5], 0.5) and np.testing.assert_allclose(r[5:], 1.0)
    assert a.max() == pytest.approx(math.radians(50.0)) and a.min() == pytest.approx(math.radians(30.0))


def test_plans_carry_the_actors_candidate_paths():
    from deploy.actors import load_actors, shipped_models_for

    spec = GridSpec()
    planner = Planner(load_actors(shipped_models_for(spec), spec), PlannerConfig(spec=spec))
    wall = np.array([[1.6, 0.55], [1.6, 0.6]])  # something in view, left of the way ahead
    plan = planner.plan(wall, np.array([2.9, 0.0]))
    assert plan.source in ("actor", "fallback_target") and plan.candidates.shape == (5,) + plan.path.shape
    assert any(np.array_equal(plan.path, c) for c in plan.candidates)
    assert Planner(None, PlannerConfig(spec=spec)).plan(wall, np.array([2.9, 0.0])).candidates is None
