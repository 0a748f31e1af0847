"""The navigator against a kinematic bicycle model integrated here: replanning rule, stops, frames."""
import math

import numpy as np
import pytest

from deploy.navigator import Navigator, NavigatorConfig, world_to_frame
from deploy.planner import Planner
from deploy.tracker import PurePursuitTracker, path_to_world
from smartbsp.grid import GridSpec

L = 0.145
DT = 0.02


def step(pose, speed, steer):
    x, y, yaw = pose
    return (x + speed * math.cos(yaw) * DT, y + speed * math.sin(yaw) * DT, yaw + speed * math.tan(steer) / L * DT)


class RecordingPlanner(Planner):
    def __init__(self):
        super().__init__(None)
        self.calls = []

    def plan(self, points_body, goal_body):
        self.calls.append((np.array(points_body), tuple(goal_body)))
        return super().plan(points_body, goal_body)


def test_world_to_frame_inverts_path_to_world():
    pose = (1.0, -2.0, 0.7)
    pts = np.random.default_rng(0).normal(size=(10, 2))
    np.testing.assert_allclose(world_to_frame(path_to_world(pts, pose), pose), pts, atol=1e-12)


def test_replans_every_tenth_of_the_path_and_reaches_goal():
    planner = RecordingPlanner()
    nav = Navigator(planner, PurePursuitTracker(), goal_world=(4.0, 0.5), config=NavigatorConfig(goal_tolerance_m=0.2))
    pose = (0.0, 0.0, 0.0)
    driven, at_replan, lengths = 0.0, [], []
    for _ in range(2000):
        cmd = nav.update(pose, DT, np.empty((0, 2)))
        if cmd.replanned:
            at_replan.append(driven)
            lengths.append(nav._path_length)
        if cmd.stop_reason == "goal":
            break
        new = step(pose, cmd.speed, cmd.steer)
        driven += math.hypot(new[0] - pose[0], new[1] - pose[1])
        pose = new
    assert cmd.stop_reason == "goal" and math.hypot(pose[0] - 4.0, pose[1] - 0.5) <= 0.2
    gaps = np.diff(at_replan)
    rule = 0.1 * np.array(lengths[:-1])
    assert (gaps >= rule - 1e-9).all() and (gaps <= rule + 0.3 * DT + 1e-9).all()
    assert len(at_replan) == nav.replans == len(planner.calls) and nav.replans > 10
    assert len(nav.plan_latencies_s) == nav.replans


def test_scan_and_goal_reach_the_planner_in_the_planning_frame():
    planner = RecordingPlanner()
    nav = Navigator(planner, PurePursuitTracker(), goal_world=(0.0, 5.0),
                    config=NavigatorConfig(planning_origin_m=(0.06, 0.0)))
    pose = (1.0, 1.0, math.pi / 2)  # facing +y
    nav.update(pose, DT, np.array([[0.56, 0.0]]))
    points, goal = planner.calls[0]
    np.testing.assert_allclose(points, [[0.5, 0.0]])
    np.testing.assert_allclose(goal, (4.0 - 0.06, 1.0), atol=1e-12)
    assert nav.plan.grid[2, 0] == 0.0  # 0.5 m straight ahead of the LiDAR: ring 0, centre row


def test_blocked_and_safety_stop_and_silent_lidar():
    spec = GridSpec()
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(5.0, 0.0))
    wall = spec.cell_centers()[:, 1]
    cmd = nav.update((0, 0, 0), DT, wall)
    assert (cmd.speed, cmd.steer, cmd.stop_reason) == (0.0, 0.0, "blocked")
    cmd = nav.update((0, 0, 0), DT, np.array([[0.2, 0.0]]))  # replans at once: the last plan was blocked
    assert cmd.replanned and cmd.stop_reason == "safety_stop" and cmd.speed == 0.0
    cmd = nav.update((0, 0, 0), DT, np.empty((0, 2)))
    assert cmd.stop_reason is None and cmd.speed > 0
    for _ in range(24):  # 0.48 s without a scan: keep going
        cmd = nav.update((0, 0, 0), DT, None)
        assert cmd.stop_reason is None
    nav.update((0, 0, 0), DT, None)
    assert nav.update((0, 0, 0), DT, None).stop_reason == "no_scan"  # 0.52 s
    assert nav.update((0, 0, 0), DT, np.empty((0, 2))).stop_reason is None


def test_no_scan_yet_means_no_motion():
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(5.0, 0.0))
    assert nav.update((0, 0, 0), DT, None).stop_reason == "no_scan"
    with pytest.raises(ValueError):
        NavigatorConfig(replan_fraction=0)
