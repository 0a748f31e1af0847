"""Training for another sensor geometry: its grid reaches the cost table, checkpoint.json, the
exported manifest, `smartbsp evaluate` and `smartbsp verify`."""
import json

import pytest

import training.train as train_module
from deploy.actors import ModelsError, load_actors
from smartbsp.cli import main
from smartbsp.grid import GridSpec
from training.config import TrainConfig, preset
from training.train import train

SENSOR = GridSpec(fov_deg=120.0, range_m=0.8)  # the paper's real-car test 1
GRID = {"fov_deg": 120.0, "range_m": 0.8, "sectors": 5, "rings": 5}


def test_train_export_evaluate_verify_for_a_120_deg_08_m_sensor(tmp_path, monkeypatch):
    used = []
    real = train_module.paths_for

    def recording(spec, *args, **kwargs):
        used.append(spec)
        return real(spec, *args, **kwargs)

    monkeypatch.setattr(train_module, "paths_for", recording)
    ck, models = tmp_path / "ck", tmp_path / "models"
    assert main(["train", "--out", str(ck), "--preset", "paper", "--grids", "20", "--epochs", "1",
                 "--fov-deg", "120", "--range-m", "0.8", "--no-progress", "--eval-grids", "20"]) == 0
    assert len(used) == 2 and all(spec == SENSOR for spec in used)  # the cost table and the held-out metrics
    meta = json.loads((ck / "checkpoint.json").read_text())
    assert meta["grid"] == GRID
    assert TrainConfig.from_dict(meta["config"]).spec == SENSOR
    assert main(["export", str(ck), "--out", str(models)]) == 0
    assert json.loads((models / "manifest.json").read_text())["grid"] == GRID
    assert load_actors(models, SENSOR).folder == models
    with pytest.raises(ModelsError, match="configured sensor"):
        load_actors(models, GridSpec())
    for flag, folder in (("--models", models), ("--checkpoints", ck)):  # evaluated in the trained geometry
        out = tmp_path / (flag[2:] + ".json")
        assert main(["evaluate", flag, str(folder), "--samples", "30", "--json", str(out)]) == 0
        assert json.loads(out.read_text())["grid"] == GRID
        assert main(["evaluate", flag, str(folder), "--samples", "30", "--fov-deg", "100"]) == 2  # contradicts it
    exact = tmp_path / "exact.json"
    assert main(["evaluate", "--planner", "exact", "--fov-deg", "120", "--range-m", "0.8", "--samples", "30",
                 "--json", str(exact)]) == 0
    assert json.loads(exact.read_text())["grid"] == GRID
    assert main(["verify", str(models), "--checkpoints", str(ck), "--dataset", "authors", "--samples", "30",
                 "--planner-samples", "5"]) == 0


def test_geometry_fields_are_validated_and_old_configs_read_as_the_papers(tmp_path):
    assert TrainConfig(fov_deg=120, range_m=1).to_dict()["fov_deg"] == 120.0  # one config, one JSON
    assert TrainConfig().spec == GridSpec() and preset("default").spec == GridSpec()
    for bad in ({"fov_deg": 0.0}, {"fov_deg": 400.0}, {"range_m": -1.0}, {"range_m": "far"}):
        with pytest.raises(ValueError):
            TrainConfig(**bad)
    assert main(["train", "--out", str(tmp_path / "bad"), "--fov-deg", "0", "--no-progress"]) == 2
    # a finished run written before the geometry fields existed is still this config's run
    cfg = TrainConfig(grids=10, epochs=1)
    out = train(cfg, tmp_path / "old", eval_grids=0)
    doc = json.loads((out / "checkpoint.json").read_text())
    del doc["config"]["fov_deg"], doc["config"]["range_m"]
    (out / "checkpoint.json").write_text(json.dumps(doc))
    stamp = (out / "actor_0.pt").stat().st_mtime_ns
    assert train(cfg, out, eval_grids=0) == out and (out / "actor_0.pt").stat().st_mtime_ns == stamp
