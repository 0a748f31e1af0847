"""The run judge (twin.outcome.Judge) on trajectories written out by hand."""
import math

import numpy as np

from twin.outcome import GROUND_CELL_M, Judge
from twin.world import world_from_dict

WORLD = world_from_dict({"name": "open", "start": [0, 0, 0], "goal": [10.0, 0.0], "goal_tolerance": 0.5,
                         "time_limit": 300.0, "obstacles": []})
DT = 0.02


def judge_until_end(positions, stuck_time_s=10.0):
    """(outcome, time) of the first tick the judge ends the run, or (None, last time)."""
    judge = Judge(WORLD, stuck_time_s, 0.05, math.dist(positions[0], WORLD.goal))
    for k, (x, y) in enumerate(positions):
        outcome = judge(k * DT, (x, y, 0.0), False)
        if outcome is not None:
            return outcome, k * DT
    return None, (len(positions) - 1) * DT


def test_driving_away_from_the_goal_on_new_ground_is_progress():
    """Round a wall across the way: 30 s at 0.3 m/s along it, never closer to the goal."""
    t = np.arange(0.0, 30.0, DT)
    outcome, _ = judge_until_end(np.stack([np.zeros_like(t), 0.3 * t], axis=1))
    assert outcome is None


def test_backing_up_and_forward_in_one_place_is_stuck_after_the_stuck_time():
    """0.3 m back and forth inside one ground cell: the closest approach to the goal comes at the
    first forward end (t = 1 s); from then on no progress, so stuck once 10 s have passed."""
    t = np.arange(0.0, 30.0, DT)
    x = 0.1 + 0.15 * (1.0 - np.cos(math.pi * t))  # 0.1 .. 0.4 m, period 2 s
    assert 0.4 < GROUND_CELL_M  # the oscillation stays in the cell [0, 0.5)
    outcome, when = judge_until_end(np.stack([x, np.full_like(t, 0.1)], axis=1))
    assert outcome == "stuck" and 10.0 <= when <= 11.0 + DT


def test_circling_over_covered_ground_is_stuck_and_arrival_wins():
    """A 1 m circle round a point 9 m from the goal: new cells on the first lap only (21 s at
    0.3 m/s), then stuck within 10 s of the last new cell. A run through the goal is reached."""
    t = np.arange(0.0, 120.0, DT)
    circle = np.stack([np.cos(0.3 * t), np.sin(0.3 * t)], axis=1)
    outcome, when = judge_until_end(circle)
    assert outcome == "stuck" and 2 * math.pi / 0.3 <= when <= 2 * math.pi / 0.3 + 10.0 + DT
    straight = np.stack([0.3 * t, np.zeros_like(t)], axis=1)
    assert judge_until_end(straight)[0] == "reached"
