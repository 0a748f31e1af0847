"""`twin barn`: the challenge's metric and optimal time by hand, and BARN worlds end to end."""
import json
import os

import numpy as np
import pytest

from smartbsp.cli import main
from smartbsp.errors import InputError
from twin import barn

BARN_DIR = os.path.join(os.path.dirname(os.path.dirname(__file__)), "data", "barn")


def test_metric_is_the_challenges_formula():
    # optimal 5 s: clip(actual, 10 s, 40 s) in the denominator
    assert barn.metric(True, 12.0, 5.0) == pytest.approx(5.0 / 12.0)
    assert barn.metric(True, 8.0, 5.0) == pytest.approx(0.5)  # faster than 2x optimal counts as 2x
    assert barn.metric(True, 50.0, 5.0) == pytest.approx(0.125)  # slower than 8x optimal counts as 8x
    assert barn.metric(False, 12.0, 5.0) == 0.0


def test_optimal_time_from_path_cells():
    # cells (15, 0), (15, 10) are (-2.325, 5.075) and (-2.325, 6.575) m; the polyline from the start
    # (-2.25, 3) through them to the goal (-2.25, 13) is 2.076355 + 1.5 + 6.425438 = 10.001793 m
    cells = np.array([[15, 0], [15, 10]])
    assert barn.reference_path_m(cells) == pytest.approx(np.array([[-2.325, 5.075], [-2.325, 6.575]]))
    assert barn.optimal_time_s(cells) == pytest.approx(5.000896, abs=1e-6)


def test_parse_worlds():
    assert barn.parse_worlds("all") == list(range(0, 300, 6)) and len(barn.parse_worlds("all")) == 50
    assert barn.parse_worlds("0,6,6,12") == [0, 6, 12]
    for bad in ("zero", "", "-6"):
        with pytest.raises(InputError, match="--worlds"):
            barn.parse_worlds(bad)


def test_table_rates_and_means_over_worlds():
    def row(k, outcome, t, opt=5.0):
        return {"barn_world": k, "optimal_time_s": opt, "reached": outcome == "reached",
                "collided": outcome == "collision", "outcome": outcome, "sim_time_s": t, "min_clearance_m": 0.2,
                "blocked": 2, "recoveries": 1}

    rows = [row(0, "reached", 12.0), row(0, "collision", 3.0), row(6, "timeout", 100.0), row(6, "timeout", 100.0)]
    t = barn.table(rows, [0, 6])
    w0, w6, mean = t["worlds"]["0"], t["worlds"]["6"], t["mean"]
    assert (w0["success"], w0["collision"], w0["timeout"]) == (0.5, 0.5, 0.0)
    assert w0["metric"] == pytest.approx((5.0 / 12.0 + 0.0) / 2, abs=1e-4) and w0["time_s"] == 7.5
    assert (w6["success"], w6["timeout"], w6["metric"]) == (0.0, 1.0, 0.0)
    assert mean["success"] == 0.25 and mean["timeout"] == 0.5 and mean["metric"] == pytest.approx(0.1042, abs=1e-4)


def test_barn_end_to_end_short_runs_and_resume(tmp_path, caplog):
    out = tmp_path / "barn"
    args = ["twin", "barn", "--dir", BARN_DIR, "--worlds", "0,6", "--planner", "exact", "--max-time", "1.0",
            "--out", str(out)]
    assert main(args) == 0
    summary = json.loads((out / "barn.json").read_text())
    table = summary["planners"]["exact"]["table"]
    assert set(table["worlds"]) == {"0", "6"} and table["mean"]["runs"] == 2
    for k in (0, 6):
        res = json.loads((out / "exact" / f"world_{k}_run_0" / "result.json").read_text())
        assert res["outcome"] == "timeout" and res["sim_time_s"] == pytest.approx(1.0)  # cut short, not stuck
        assert res["barn_world"] == k and res["goal"] == [-2.25, 13.0] and res["goal_tolerance"] == 1.0
        assert res["optimal_time_s"] == pytest.approx(
            barn.optimal_time_s(np.load(os.path.join(BARN_DIR, "path_files", f"path_{k}.npy"))))
        assert res["sensor"]["lidar"] == "rplidar_a1" and res["sensor"]["planner_fov_deg"] == 100.0
        assert (out / "exact" / f"world_{k}_run_0" / "path.png").stat().st_size > 0
    assert "| **mean of 2** | 2 | 0.000 | 0.000 | 1.000 |" in (out / "barn.md").read_text()
    stamp = (out / "exact" / "world_0_run_0" / "result.json").stat().st_mtime_ns
    caplog.clear()
    with caplog.at_level("INFO"):
        assert main(args) == 0  # resumes: nothing left to run
    assert (out / "exact" / "world_0_run_0" / "result.json").stat().st_mtime_ns == stamp
    assert any("2 of 2 runs already finished" in r.getMessage() for r in caplog.records)
    # another vehicle's finished runs in the same folder are not taken for this one's
    assert main(args[:-2] + ["--vehicle", "diffdrive", "--out", str(out)]) == 2


def test_runs_differ_only_with_range_noise(tmp_path, caplog):
    """The twin is deterministic: two runs of a world with an exact LiDAR are the same run (and the
    command says so); with --range-noise each run has its own LiDAR noise seed (0 and 1: what the
    planner sees then differs, as the next test shows), and the table names the noise. Whether the
    runs also drive apart is the planner's: in these 15 s of world 0 the exact planner's choices
    came out the same for both seeds once the car's route kept off the posts (session 19)."""
    def trajectories(extra, out):
        args = ["twin", "barn", "--dir", BARN_DIR, "--worlds", "0", "--planner", "exact", "--max-time", "15.0",
                "--runs", "2", "--out", str(out)] + extra
        assert main(args) == 0
        runs = [json.loads((out / "exact" / f"world_0_run_{r}" / "result.json").read_text()) for r in (0, 1)]
        return runs, (out / "barn.md").read_text()

    with caplog.at_level("WARNING"):
        exact, md = trajectories([], tmp_path / "exact")
    assert any("the same run" in r.getMessage() for r in caplog.records)
    assert exact[0]["path_length_m"] == exact[1]["path_length_m"] and "range noise" not in md
    noisy, md = trajectories(["--range-noise", "0.01"], tmp_path / "noisy")
    assert noisy[0]["sensor"]["range_noise_std_m"] == 0.01 and "range noise 0.01 m" in md
    assert [r["seed"] for r in noisy] == [0, 1] and [r["seed"] for r in exact] == [0, 1]
    assert main(["twin", "barn", "--dir", BARN_DIR, "--range-noise", "-0.1"]) == 2


def test_the_noise_seed_decides_the_points_the_planner_sees():
    """A run's LiDAR noise seed (`run_closed_loop(seed=...)`, as `twin barn --runs` gives each run):
    the same seed, the same points seen; another seed, other points."""
    from dataclasses import replace

    from smartbsp.lidar import lidar_for_vehicle
    from smartbsp.vehicle import JETRACER
    from twin.closed_loop import ClosedLoopConfig, run_closed_loop

    config = ClosedLoopConfig(max_sim_time_s=1.0, lidar=replace(lidar_for_vehicle(JETRACER), range_noise_std_m=0.01))
    world = barn.barn_world(BARN_DIR, 0)
    seen = [run_closed_loop(world, "exact", seed=seed, config=config).observed_points for seed in (0, 0, 1)]
    assert len(seen[0]) > 100
    np.testing.assert_array_equal(seen[0], seen[1])
    assert not np.array_equal(seen[0], seen[2])  # False too when the counts differ


def test_missing_world_is_an_input_error(tmp_path):
    assert main(["twin", "barn", "--dir", str(tmp_path), "--worlds", "0", "--planner", "exact"]) == 2
