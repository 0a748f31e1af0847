"""Hardware in the loop: deploy.drive with the real bridge and LiDAR driver, over the car's wire
protocols, against the emulated boards and RPLIDAR played by the twin in real time.

Each run takes as long as the drive (a few seconds of wall clock); nothing here asserts a time."""
import json

import numpy as np
import pytest

from smartbsp.cli import main
from twin.outcome import RESULT_KEYS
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


def test_can_hil_run_reaches_the_goal_with_host_integrated_odometry(monkeypatch):
    """Also on a loaded machine: the physics thread here stalls 0.25 s every second, so the twin
    keeps falling behind real time and giving the lag up. The car integrates the board's wheel
    speed over its own clock; were that speed the twin's instantaneous one, the car's belief would
    run ahead of the twin by speed x the time lost (0.55 m here, and "stuck": the drive loop stops
    at its own idea of the goal, short of the true one). The emulated board reports what an
    encoder measures, the distance moved over the board's time, so the belief stays the truth."""
    pytest.importorskip("can")
    import time

    from twin.hil import HilConfig, hil_run
    from twin.sim import Twin

    ticks = [0]
    step_control = Twin.step_control

    def loaded(self):
        ticks[0] += 1
        if ticks[0] % 50 == 0:
            time.sleep(0.25)
        return step_control(self)

    monkeypatch.setattr(Twin, "step_control", loaded)
    result = hil_run(world_from_dict(AROUND_THE_POST), planner="exact", config=HilConfig(bridge="can"))
    data = result.to_json()
    assert data["lost_time_s"] > 1.0  # the stalls did cost real time
    assert data["bridge"] == "can" and data["bridge_spec"].startswith("can:slcan:socket://127.0.0.1:")
    assert_went_round_the_post(data, result.run.trajectory)
    assert data["can_sequence_errors"] == 0 and data["board_watchdog_trips"] == 0
    assert sum(data["sources"].values()) == data["replans"] and data["sources"]["actor"] == 0  # no actors
    # dead reckoning from wheel speed and steering angle drifts, but not by much over 2 m
    assert data["odometry_error_m"] < 0.15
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
