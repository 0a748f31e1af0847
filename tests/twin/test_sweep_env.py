"""The sweep (parallel processes, resumable, summary) and the Gymnasium-style environment."""
import json
import math

import numpy as np
import pytest

from smartbsp.cli import main
from twin.env import COLLISION_PENALTY, TwinEnv
from twin.world import Box, world_from_dict

pytest.importorskip("pybullet")


def test_sweep_two_processes_writes_runs_and_summary_and_resumes(tmp_path):
    out = tmp_path / "sweep"
    args = ["twin", "sweep", "--generator", "car_test1", "--worlds", "2", "--seed", "10", "--jobs", "2",
            "--planner", "exact", "--max-time", "3", "--out", str(out)]
    assert main(args) == 0
    runs = sorted((out / "exact").glob("*/result.json"))
    assert [p.parent.name for p in runs] == ["car_test1_seed10", "car_test1_seed11"]
    assert all((p.parent / "path.png").exists() for p in runs)
    summary = json.loads((out / "summary.json").read_text())
    row = summary["planners"]["exact"]
    assert row["runs"] == 2 and row["success"] + row["collisions"] + row["timeouts"] + row["stuck"] == 2
    assert "| success (reached, no collision) |" in (out / "summary.md").read_text()
    stamps = [p.stat().st_mtime_ns for p in runs]
    assert main(args[:-4] + ["--jobs", "1", "--max-time", "3", "--out", str(out)]) == 0  # finished runs are skipped
    assert [p.stat().st_mtime_ns for p in runs] == stamps


def test_env_reset_step_progress_reward_and_collision():
    world = world_from_dict({"name": "wall_ahead", "start": [0, 0, 0], "goal": [3, 0], "time_limit": 20.0,
                             "obstacles": [Box((0.9, 0.0), (0.1, 2.0)).to_dict()]})
    with TwinEnv(world, vehicle="jetracer", seed=3) as env:
        obs, info = env.reset()
        assert set(obs) == {"scan", "pose", "goal", "goal_body"}
        assert obs["scan"].shape == (360,) and obs["scan"].dtype == np.float32 and np.all(np.isfinite(obs["scan"]))
        assert obs["goal_body"] == pytest.approx([3.0, 0.0], abs=1e-3) and info["seed"] == 3
        obs, reward, terminated, truncated, info = env.step((0.3, 0.0))
        assert reward > -0.01 and not terminated and not truncated  # moved toward the goal
        collided = False
        for _ in range(60):
            obs, reward, terminated, truncated, info = env.step((0.3, 0.0))
            if terminated:
                collided = info["collided"]
                break
        assert collided and reward < -COLLISION_PENALTY / 2  # drove straight into the wall
        obs2, _ = env.reset(seed=3)  # the same seed starts from the same state
        assert obs2["pose"] == pytest.approx(world.start, abs=1e-4)


def test_env_over_a_generator_draws_seeded_worlds():
    with TwinEnv("car_test1", seed=5) as env:
        _, info_a = env.reset()
        _, info_b = env.reset()
        assert (info_a["world"], info_b["world"]) == ("car_test1_seed5", "car_test1_seed6")
        _, r, *_ = env.step((0.0, 0.0))
        assert math.isfinite(r)
