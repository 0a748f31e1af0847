"""`smartbsp replay` on a logged twin run: the run's own models reproduce every decision; the exact
planner and a models folder with two actors swapped decide otherwise in a counted number of cycles,
and only in cycles where the actors ran (a direct path does not depend on the models)."""
import json
import shutil

import pytest

from deploy.actors import DEFAULT_MODELS
from deploy.replay import replay, replay_planner
from deploy.runlog import read_log
from smartbsp.cli import main
from smartbsp.errors import InputError

pytest.importorskip("pybullet")

# a post on the straight line to the goal: the car has to go round it, the actors decide how
POST_WORLD = {"name": "replay_post", "start": [0.0, 0.0, 0.0], "goal": [2.4, 0.0], "goal_tolerance": 0.3,
              "time_limit": 25.0, "obstacles": [{"type": "circle", "center": [1.25, 0.12], "radius": 0.15}]}
MODEL_DEPENDENT = {"actor", "fallback_target", "exact_fallback"}


@pytest.fixture(scope="module")
def logged_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("replay")
    world = folder / "post.json"
    world.write_text(json.dumps(POST_WORLD))
    out = folder / "run"
    main(["twin", "run", str(world), "--out", str(out)])
    return out, json.loads((out / "result.json").read_text())


def test_twin_run_writes_its_log_beside_result_json(logged_run):
    out, result = logged_run
    contents = read_log(out / "run.mcap")
    assert contents.complete and contents.metadata["smartbsp.result"] == result
    assert len(contents.topic("/planner/cycle")) == result["replans"]


def test_replay_with_the_runs_own_models_reproduces_every_decision(logged_run):
    out, result = logged_run
    assert main(["replay", str(out / "run.mcap"), "--out", str(out / "same")]) == 0
    data = json.loads((out / "same" / "replay.json").read_text())
    assert data["cycles"] == result["replans"] >= 5 and data["log_complete"]
    assert data["differing_cycles"] == 0 and data["differences"] == []
    assert data["collisions_logged"] == data["collisions_replayed"] and data["mean_cost_delta"] == 0.0
    assert (out / "same" / "replay.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_replay_with_the_exact_planner_counts_where_it_decides_otherwise(logged_run):
    out, _ = logged_run
    assert main(["replay", str(out / "run.mcap"), "--planner", "exact", "--out", str(out / "exact")]) == 1
    data = json.loads((out / "exact" / "replay.json").read_text())
    logged = [m.data["source"] for m in read_log(out / "run.mcap").topic("/planner/cycle")]
    # every cycle the actors decided is now the exact planner's; the direct paths stay as they were
    assert data["by_field"]["source"] == sum(s in MODEL_DEPENDENT for s in logged) > 0
    assert data["differing_cycles"] == len(data["differences"]) > 0
    for d in data["differences"]:
        assert d["logged"]["source"] in MODEL_DEPENDENT and d["replayed"]["source"] == "exact"
        assert "grid" not in d["fields"] and "safety_stop" not in d["fields"]  # same points, same configuration
        if d["logged"]["source"] == "actor":  # the cheapest of the 625 paths: never dearer than the actors' choice
            assert d["replayed"]["cost"]["total"] <= d["logged"]["cost"]["total"] + 1e-9


def test_replay_with_two_actors_swapped_differs_in_a_counted_number_of_cycles(logged_run, tmp_path):
    out, _ = logged_run
    swapped = tmp_path / "swapped"
    shutil.copytree(DEFAULT_MODELS, swapped)
    manifest = json.loads((swapped / "manifest.json").read_text())
    by_sector = {a["target_sector"]: a for a in manifest["actors"]}
    # the actor that decided the most cycles of the run trades files with its neighbour
    cycles = read_log(out / "run.mcap").topic("/planner/cycle")
    ran = [m.data["target_sector"] for m in cycles if m.data["source"] == "actor"]
    a = max(set(ran), key=ran.count)
    b = a - 1 if a > 0 else a + 1
    for key in ("path", "sha256"):
        by_sector[a][key], by_sector[b][key] = by_sector[b][key], by_sector[a][key]
    manifest.pop("merged", None)  # composed from the five files at load
    (swapped / "manifest.json").write_text(json.dumps(manifest))
    report = replay(out / "run.mcap", models=str(swapped))
    assert report.planner == "smartbsp" and report.models == str(swapped)
    assert 0 < len(report.differing) <= sum(c.logged["source"] in MODEL_DEPENDENT for c in report.cycles)
    for c in report.cycles:
        if c.differs:
            assert c.logged["source"] in MODEL_DEPENDENT, c
        assert "grid" not in c.differs and "safety_stop" not in c.differs
    assert any("path" in c.differs for c in report.differing)


def test_replay_of_a_log_that_is_not_one_exits_2(tmp_path):
    bad = tmp_path / "run.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 10)
    assert main(["replay", str(bad)]) == 2
    assert main(["replay", str(tmp_path / "missing.mcap")]) == 2


def test_a_log_from_the_car_finds_the_shipped_models_by_their_files(logged_run):
    out, _ = logged_run
    contents = read_log(out / "run.mcap")
    logged = contents.metadata["smartbsp.planner"]["models"]
    logged["folder"] = "/opt/venv/lib/python3.8/site-packages/deploy/models"  # the car's install, not here
    _, kind, folder = replay_planner(contents)
    assert (kind, folder) == ("smartbsp", str(DEFAULT_MODELS))
    logged["sha256"] = logged["sha256"][::-1]  # files no shipped folder has
    with pytest.raises(InputError, match="--models DIR"):
        replay_planner(contents)
