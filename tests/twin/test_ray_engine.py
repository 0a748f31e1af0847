"""`--engine ray`: the same seeds give the same result rows as the local engine, and either resumes."""
import json

import pytest

from smartbsp.cli import main

pytest.importorskip("pybullet")
pytest.importorskip("ray")

# what differs between two runs of the same seed: the clocks
TIMING_KEYS = {"wall_time_s", "real_time_factor", "plan_latency_ms"}


def _rows(out):
    rows = {}
    for path in sorted((out / "exact").glob("*/result.json")):
        data = json.loads(path.read_text())
        rows[path.parent.name] = {k: v for k, v in data.items() if k not in TIMING_KEYS}
    return rows


def test_ray_and_local_engines_give_the_same_rows_and_resume_each_other(tmp_path, caplog):
    base = ["twin", "sweep", "--generator", "car_test1", "--worlds", "2", "--seed", "3", "--planner", "exact",
            "--max-time", "2"]
    local, on_ray = tmp_path / "local", tmp_path / "ray"
    assert main(base + ["--out", str(local)]) == 0
    assert main(base + ["--engine", "ray", "--jobs", "1", "--out", str(on_ray)]) == 0
    rows = _rows(local)
    assert list(rows) == ["car_test1_seed3", "car_test1_seed4"] and _rows(on_ray) == rows
    # an interrupted Ray sweep (one run missing) finished by the local engine, and the other way round
    (on_ray / "exact" / "car_test1_seed4" / "result.json").unlink()
    assert main(base + ["--out", str(on_ray)]) == 0
    assert _rows(on_ray) == rows
    caplog.clear()
    with caplog.at_level("INFO"):
        assert main(base + ["--engine", "ray", "--out", str(local)]) == 0
    assert any("2 of 2 runs already finished" in r.getMessage() for r in caplog.records)
    assert main(base + ["--address", "auto", "--out", str(local)]) == 2  # --address needs --engine ray
