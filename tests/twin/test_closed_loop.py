"""Closed loop: the deploy runtime driving the twin, through the API and the CLI.

Each shipped world runs at most once across this file (session fixtures); long worlds are not
capped, short ones are chosen where a test only needs "a run".
"""
import json
import logging
import math
import os
import re

import numpy as np
import pytest

from smartbsp.cli import main
from smartbsp.lidar import LidarParams, lidar_for_vehicle
from smartbsp.vehicle import JETRACER
from twin.closed_loop import ClosedLoopConfig, run_closed_loop
from twin.generators import shipped_world_path
from twin.geometry import WorldGeometry, body_rectangle
from twin.metrics import footprint_clearances, mean_abs_curvature, path_length
from twin.outcome import RESULT_KEYS
from twin.world import Box, load_world, world_from_dict

pytest.importorskip("pybullet")


# The shipped models folder trained for each generator's sensor (deploy.actors.SHIPPED_MODELS).
MODELS_FOR = {"car_test1": "models_fov120_r80cm", "car_test2": "models_fov180_r80cm", "scenario1": "models",
              "scenario2": "models"}


def test_every_world_defaults_to_the_models_of_its_sensor():
    """Without --models, the twin (twin run, sweep) and the car (drive, hil) load the shipped folder
    whose manifest grid is the world's sensor; a sensor no folder was trained for is refused by name."""
    from deploy.actors import DEFAULT_MODELS, ModelsError
    from deploy.stack import build_planner, load_actors_once
    from smartbsp.vehicle import JETRACER
    from twin.closed_loop import planner_spec

    for name, folder in MODELS_FOR.items():
        spec = planner_spec(load_world(shipped_world_path(name, 0)))
        assert load_actors_once(None, spec).folder == DEFAULT_MODELS.parent / folder, name
        assert build_planner("smartbsp", spec, JETRACER).actors.folder == DEFAULT_MODELS.parent / folder, name
    odd = planner_spec(world_from_dict({"start": [0, 0, 0], "goal": [3, 0], "sensor": {"fov_deg": 90}}))
    with pytest.raises(ModelsError, match="fov 90 deg / range 3 m"):
        load_actors_once(None, odd)
    with pytest.raises(ModelsError, match="configured sensor"):  # an explicit folder is checked, as before
        load_actors_once(str(DEFAULT_MODELS), planner_spec(load_world(shipped_world_path("car_test1", 0))))


# -- one of each generator (docs/twin.md: the other shipped seeds run in the sweep, not in CI) ---------
# car_test1_seed0 runs through the CLI below (test_cli_run_*), so it is not repeated here.
SHIPPED = [("car_test2", 0), ("scenario1", 0), ("scenario2", 0)]


@pytest.fixture(scope="session")
def shipped_runs():
    worlds = {key: load_world(shipped_world_path(*key)) for key in SHIPPED}
    return {key: run_closed_loop(w) for key, w in worlds.items()}  # smartbsp, the models of the world's sensor


@pytest.mark.parametrize("name,seed", SHIPPED)
def test_shipped_world_is_reached_without_collision(shipped_runs, name, seed):
    r = shipped_runs[(name, seed)]
    assert r.planner == "smartbsp" and r.models == "deploy/" + MODELS_FOR[name]
    assert r.outcome == "reached", (r.outcome, r.final_distance_m, r.sources)
    assert not r.collided and r.min_clearance_m > 0.0
    assert r.final_distance_m <= r.world_data.goal_tolerance
    assert r.replans > 0 and r.path_length_m >= math.dist(r.world_data.start[:2], r.world_data.goal) - 0.5


@pytest.fixture(scope="session")
def cli_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "ct1"
    path = shipped_world_path("car_test1", 0)
    status = main(["twin", "run", path, "--out", str(out)])  # no --planner, no --models
    return status, out


def test_cli_run_exits_0_on_a_reached_run(cli_run):
    status, out = cli_run
    assert status == 0
    data = json.loads((out / "result.json").read_text())
    assert data["outcome"] == "reached"
    assert (data["planner"], data["models"]) == ("smartbsp", "deploy/models_fov120_r80cm")


def test_result_json_has_every_design_key_with_its_type_and_a_png(cli_run):
    _, out = cli_run
    data = json.loads((out / "result.json").read_text())
    for key in RESULT_KEYS:
        assert key in data, key
    assert isinstance(data["reached"], bool) and isinstance(data["collided"], bool)
    assert (data["outcome"], data["reached"], data["collided"]) == ("reached", True, False)  # car_test1_seed0
    for key in ("sim_time_s", "path_length_m", "min_clearance_m", "mean_abs_curvature", "real_time_factor"):
        assert isinstance(data[key], float) and data[key] >= 0.0, key
    for key in ("replans", "fallbacks", "safety_stops", "blocked"):
        assert isinstance(data[key], int) and not isinstance(data[key], bool), key
    assert set(data["plan_latency_ms"]) == {"p50", "p99"}
    assert 0.0 < data["plan_latency_ms"]["p50"] <= data["plan_latency_ms"]["p99"]
    assert (out / "path.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in os.listdir(out) if p.startswith(".tmp-")]  # atomic writes leave nothing behind


@pytest.mark.parametrize("data,field", [
    ({"start": [0, 0, 0], "goal": [3, 0], "obstacles": [{"type": "circle", "center": [1, 1], "radius": -1}]},
     "obstacles[0].radius"),
    ({"start": [0, 0], "goal": [3, 0]}, "start"),
    ({"start": [0, 0, 0], "goal": [3, 0], "sensor": {"fov_deg": "wide"}}, "sensor.fov_deg"),
])
def test_cli_rejects_bad_world_files_naming_file_and_field(tmp_path, caplog, data, field):
    path = tmp_path / "bad_world.json"
    path.write_text(json.dumps(data))
    with caplog.at_level(logging.ERROR):
        status = main(["twin", "run", str(path), "--planner", "exact", "--out", str(tmp_path / "out")])
    assert status == 2
    assert re.search(re.escape(str(path)) + r": " + re.escape(field) + r": ", caplog.text), caplog.text
    assert not (tmp_path / "out").exists()


def test_cli_rejects_invalid_json_and_missing_files(tmp_path, caplog):
    bad = tmp_path / "broken.json"
    bad.write_text("{not json")
    with caplog.at_level(logging.ERROR):
        assert main(["twin", "run", str(bad), "--planner", "exact"]) == 2
        assert main(["twin", "run", str(tmp_path / "missing.json"), "--planner", "exact"]) == 2
        assert main(["twin", "run", "nosuchgenerator:3", "--planner", "exact"]) == 2
    assert "broken.json: (file): invalid JSON" in caplog.text and "missing.json" in caplog.text


def test_world_with_no_way_through_ends_stuck_never_in_collision():
    # the goal sealed in a closed box of walls 1.5 m ahead
    walls = [Box((3.0, 1.0), (2.2, 0.1)), Box((3.0, -1.0), (2.2, 0.1)), Box((1.9, 0.0), (0.1, 2.1)),
             Box((4.1, 0.0), (0.1, 2.1))]
    world = world_from_dict({"name": "sealed", "start": [0, 0, 0], "goal": [3.0, 0.0], "goal_tolerance": 0.3,
                             "time_limit": 120.0, "obstacles": [w.to_dict() for w in walls]})
    r = run_closed_loop(world, "exact")
    # no way in: the planner finds no free path (blocked), the car never touches a wall, drives round
    # the box looking for a way (new ground is progress; where the route turns back to the side still
    # unseen, the car turns round by its arcs over ground it covered, 6-7 s here), and once it is back on
    # ground it covered the stuck rule (the default 10 s without progress) ends the run before the
    # 120 s limit
    assert r.outcome == "stuck" and not r.collided and r.blocked > 0 and r.sim_time_s < 120.0
    assert r.min_clearance_m > 0.0
    xy = r.trajectory[:, 1:3]
    assert xy[:, 0].max() > 4.2 and xy[:, 1].min() < -1.1 and xy[:, 1].max() > 1.1  # beyond three walls


def test_same_seed_gives_the_same_result_numbers():
    lidar = lidar_for_vehicle(JETRACER, LidarParams(range_noise_std_m=0.01, dropout_prob=0.02))
    cfg = ClosedLoopConfig(lidar=lidar, max_sim_time_s=6.0)
    world = load_world(shipped_world_path("car_test2", 1))
    runs = [run_closed_loop(world, "exact", seed=7, config=cfg).to_json() for _ in range(2)]
    for r in runs:
        for key in ("wall_time_s", "real_time_factor", "plan_latency_ms"):
            r.pop(key)
    assert runs[0] == runs[1]


# -- metrics (pure functions) ----------------------------------------------------------------------------


def test_curvature_of_a_circle_is_one_over_r_and_of_a_line_zero():
    t = np.linspace(0.0, 1.5 * math.pi, 4000)
    for radius in (0.25, 1.0, 3.0):
        circle = radius * np.stack([np.cos(t), np.sin(t)], axis=1)
        assert mean_abs_curvature(circle) == pytest.approx(1.0 / radius, rel=1e-3)
        assert path_length(circle) == pytest.approx(1.5 * math.pi * radius, rel=1e-5)
    line = np.stack([np.linspace(0, 5, 300), np.linspace(0, 2, 300)], axis=1)
    standing = np.repeat(line[:1], 50, axis=0)  # standing still adds no curvature
    assert mean_abs_curvature(np.concatenate([standing, line])) == pytest.approx(0.0, abs=1e-9)


def test_batched_footprint_clearance_matches_the_polygon_clearance():
    world = load_world(shipped_world_path("car_test2", 0))  # a non-convex polygon
    world = world_from_dict({**world.to_dict(), "obstacles": world.to_dict()["obstacles"]
                             + [{"type": "circle", "center": [0.5, 0.6], "radius": 0.2}]})
    geom = WorldGeometry(world)
    rng = np.random.default_rng(0)
    xmin, ymin, xmax, ymax = world.bounds(0.3)
    poses = np.c_[rng.uniform(xmin, xmax, 400), rng.uniform(ymin, ymax, 400), rng.uniform(-math.pi, math.pi, 400)]
    fast = footprint_clearances(geom, poses, JETRACER.length_m, JETRACER.width_m, JETRACER.body_center_x_m)
    slow = [geom.polygon_clearance(body_rectangle(p, JETRACER.length_m, JETRACER.width_m, JETRACER.body_center_x_m))
            for p in poses]
    np.testing.assert_allclose(fast, slow, atol=1e-9)
    assert (fast == 0).sum() > 10 and (fast > 0).sum() > 10
