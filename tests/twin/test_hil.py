"""Hardware in the loop: deploy.drive with the real bridge and LiDAR driver, over the car's wire
protocols, against the emulated boards and RPLIDAR played by the twin in real time.

Each run takes as long as the drive (a few seconds of wall clock); nothing here asserts a time."""
import json

import numpy as np
import pytest

from smartbsp.cli import main
from twin.closed_loop import RESULT_KEYS
from twin.world import world_from_dict

pytest.importorskip("pybullet")

# a post on the straight line to the goal: the car has to go round it
POST = {"type": "circle", "center": [1.25, 0.12], "radius": 0.15}
AROUND_THE_POST = {"name": "hil_post", "start": [0.0, 0.0, 0.0], "goal": [2.4, 0.0], "goal_tolerance": 0.3,
                   "time_limit": 25.0, "obstacles": [POST]}


def assert_ended_stopped(data):
    """The bridge's last frames reached the board as a stop and the twin's car came to rest."""
    assert data["stopped_by_vehicle"] is True
    assert data["final_command"] == {"speed": 0.0, "steer": 0.0}
    assert abs(data["final_speed_mps"]) < 0.01 and data["final_steer_rad"] == 0.0


def assert_went_round_the_post(data, trajectory=None):
    assert data["outcome"] == "reached" and data["reached"] and not data["collided"]
    assert data["final_distance_m"] <= AROUND_THE_POST["goal_tolerance"]
    # the body rectangle stayed clear of the post (the straight line passes it closer than the car's
    # half width plus its radius, so going straight would have hit it)
    assert data["min_clearance_m"] > 0.0
    assert data["replans"] >= 5 and data["path_length_m"] > 2.4 - AROUND_THE_POST["goal_tolerance"]
    if trajectory is not None:
        beside = trajectory[np.abs(trajectory[:, 1] - POST["center"][0]) < 0.05]
        assert len(beside) and np.all(np.abs(beside[:, 2] - POST["center"][1]) > POST["radius"])


def test_serial_hil_run_through_the_cli_reaches_the_goal_round_the_post(tmp_path):
    world = tmp_path / "post.json"
    world.write_text(json.dumps(AROUND_THE_POST))
    out = tmp_path / "out"
    assert main(["hil", str(world), "--out", str(out)]) == 0
    data = json.loads((out / "result.json").read_text())
    assert set(RESULT_KEYS) <= set(data)
    assert set(data["plan_latency_ms"]) == {"p50", "p99"}
    assert (out / "path.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert_went_round_the_post(data)
    assert data["mode"] == "hil" and data["bridge"] == "serial" and data["bridge_spec"].startswith("serial:")
    assert data["lidar_spec"].startswith("rplidar:") and data["lidar_samples"] > 0
    assert data["planner"] == "smartbsp" and data["vehicle_error"] is None
    assert data["models"] == "deploy/models"  # the shipped models of the world's (the paper's) sensor
    assert data["board_commands"] > 0 and data["board_watchdog_trips"] == 0 and data["link_outage_ticks"] == 0
    # the board reports the twin's own pose: the car's belief is the truth, to the millimetre encoding
    assert data["odometry_error_m"] < 0.01
    assert data["real_time_factor"] > 0.0 and data["sim_time_s"] > 0.0
    assert_ended_stopped(data)


def test_can_hil_run_reaches_the_goal_with_host_integrated_odometry():
    pytest.importorskip("can")
    from twin.hil import HilConfig, hil_run

    result = hil_run(world_from_dict(AROUND_THE_POST), planner="exact", config=HilConfig(bridge="can"))
    data = result.to_json()
    assert data["bridge"] == "can" and data["bridge_spec"].startswith("can:slcan:socket://127.0.0.1:")
    assert_went_round_the_post(data, result.run.trajectory)
    assert data["can_sequence_errors"] == 0 and data["board_watchdog_trips"] == 0
    assert sum(data["sources"].values()) == data["replans"] and data["sources"]["actor"] == 0  # no actors
    # dead reckoning from wheel speed and steering angle drifts, but not by much over 2 m
    assert data["odometry_error_m"] < 0.15
    assert_ended_stopped(data)


def test_a_lidar_gone_silent_stops_the_car():
    from twin.hil import HilConfig, hil_run

    world = world_from_dict({"name": "straight", "start": [0.0, 0.0, 0.0], "goal": [6.0, 0.0],
                             "goal_tolerance": 0.3, "time_limit": 30.0, "obstacles": []})
    stall = 1.0
    result = hil_run(world, planner="exact", config=HilConfig(max_time_s=3.5, lidar_stall_at_s=stall))
    data, traj = result.to_json(), result.run.trajectory
    assert data["outcome"] == "timeout" and not data["reached"]
    moved = traj[traj[:, 0] <= stall]
    assert moved[-1, 1] > 0.1  # it was driving before the scans stopped
    # the emulator pauses after its watchdog, the navigator stops after its scan timeout: the car
    # then stands still until the end of the run, on the twin's ground truth
    assert abs(data["end_speed_mps"]) < 0.01
    tail = traj[traj[:, 0] >= traj[-1, 0] - 0.8]
    assert np.ptp(tail[:, 1]) < 0.005 and np.ptp(tail[:, 2]) < 0.005
    assert traj[-1, 1] < 0.3 * (stall + 0.5 + 0.5) + 0.1  # no blind driving beyond the two timeouts
    assert_ended_stopped(data)


def test_bad_world_file_exits_2_naming_the_file(tmp_path, caplog):
    bad = tmp_path / "broken.json"
    bad.write_text(json.dumps({**AROUND_THE_POST, "goal": [1.0]}))
    assert main(["hil", str(bad), "--out", str(tmp_path / "out")]) == 2
    assert "broken.json" in caplog.text and "goal" in caplog.text
    assert not (tmp_path / "out").exists()
    assert main(["hil", str(tmp_path / "missing.json")]) == 2
    assert "missing.json" in caplog.text


@pytest.mark.parametrize("args,what", [(["--speed", "2"], "--speed"), (["--max-time", "0"], "--max-time")])
def test_bad_options_exit_2(tmp_path, caplog, args, what):
    world = tmp_path / "post.json"
    world.write_text(json.dumps(AROUND_THE_POST))
    assert main(["hil", str(world), "--out", str(tmp_path / "out"), *args]) == 2
    assert what in caplog.text


def test_a_diffdrive_world_is_refused(tmp_path, caplog):
    world = tmp_path / "dd.json"
    world.write_text(json.dumps({**AROUND_THE_POST, "vehicle": "diffdrive"}))
    assert main(["hil", str(world)]) == 2
    assert "JetRacer" in caplog.text


def test_hil_is_a_listed_command_with_its_own_help(capsys):
    assert main([]) == 2
    assert "hil" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_info:
        main(["hil", "--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    assert "--bridge" in text and "pseudo-terminal" in text and "ground truth" in text
