import json
import subprocess
import sys

from smartbsp.cli import main


def test_evaluate_exact_writes_json(tmp_path):
    out = tmp_path / "exact.json"
    rc = main(["evaluate", "--planner", "exact", "--dataset", "authors", "--dataset", "density:0.3",
               "--samples", "300", "--seed", "2", "--json", str(out)])
    assert rc == 0
    doc = json.loads(out.read_text())
    authors = doc["datasets"]["authors"]
    assert doc["planner"] == "exact" and authors["grids"] == 300
    assert [a["target_sector"] for a in authors["actors"]] == [0, 1, 2, 3, 4]
    assert all(a["success_rate"] == 1.0 and a["mean_cost_gap"] == 0.0 for a in authors["actors"])
    dense = doc["datasets"]["density:0.3"]
    assert dense["feasible_fraction"] < 1.0
    assert all(a["success_rate"] == dense["feasible_fraction"] for a in dense["actors"])


def test_bad_input_exits_2(tmp_path, caplog):
    assert main(["evaluate", "--planner", "exact", "--dataset", "density:2", "--samples", "5"]) == 2
    assert "density" in caplog.text


def test_help_lists_only_installed_commands():
    res = subprocess.run([sys.executable, "-m", "smartbsp.cli", "--help"], capture_output=True, text=True)
    assert res.returncode == 0 and "evaluate" in res.stdout
    assert main([]) == 2
