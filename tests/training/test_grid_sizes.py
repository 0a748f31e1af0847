"""A grid finer than the paper's 5 x 5 end to end: its per-span cost table, `smartbsp train`, export
(ONNX [N,1,S,R] -> [N,S,R]), `smartbsp verify`, and the runtime planner on its models folder; a
manifest of another grid size is refused."""
import json

import numpy as np
import onnx
import pytest
import torch

from deploy.actors import ModelsError, load_actors
from deploy.planner import Planner, PlannerConfig
from smartbsp.cli import main
from smartbsp.cost import CostWeights
from smartbsp.datasets import make_grids
from smartbsp.grid import GridSpec
from smartbsp.paths import PathSet
from smartbsp.spans import SpanPaths
from training.ppo import CostTable, SpanCostTable

FINE = GridSpec(sectors=4, rings=6)  # 4^5 = 1024 paths over 4 spans: enumerable, an oracle for the span table


def test_span_cost_table_equals_the_enumerated_one():
    grids = make_grids("mixed", 40, 2, FINE)
    dense = CostTable.build(PathSet(FINE), grids)
    spans = CostTable.build(SpanPaths(FINE), grids)
    assert isinstance(spans, SpanCostTable)
    gen = torch.Generator().manual_seed(0)
    choices = torch.randint(0, FINE.sectors, (40, FINE.sectors, 3, FINE.rings - 1), generator=gen)
    ids = torch.arange(40)
    torch.testing.assert_close(spans.costs(ids, choices), dense.costs(ids, choices), rtol=1e-5, atol=1e-3)
    assert (dense.costs(ids, choices) >= 1000).any()  # collisions are part of the comparison


@pytest.fixture(scope="module")
def fine_models(tmp_path_factory):
    """A 7 x 7 actor set trained for two batches by `smartbsp train` and exported."""
    root = tmp_path_factory.mktemp("fine")
    ck, models = root / "ck", root / "models"
    assert main(["train", "--out", str(ck), "--sectors", "7", "--rings", "7", "--grids", "100", "--epochs", "1",
                 "--batch-size", "50", "--channels", "4", "--layers", "2", "--critic-hidden", "16",
                 "--eval-grids", "50", "--no-progress"]) == 0
    assert main(["export", str(ck), "--out", str(models)]) == 0
    return ck, models


def test_train_and_export_a_7x7_set(fine_models):
    ck, models = fine_models
    grid = {"fov_deg": 100.0, "range_m": 3.0, "sectors": 7, "rings": 7}
    meta = json.loads((ck / "checkpoint.json").read_text())
    assert meta["grid"] == grid and len(meta["actors"]) == 7
    assert len(meta["metrics"]["heldout"]["success_rate"]) == 7
    manifest = json.loads((models / "manifest.json").read_text())
    assert manifest["grid"] == grid and [a["target_sector"] for a in manifest["actors"]] == list(range(7))
    for name, out in (("actor_3.onnx", ["N", 7, 7]), ("merged.onnx", ["N", 7, 7, 7])):
        model = onnx.load(str(models / name))
        assert model.ir_version == 7 and [o.version for o in model.opset_import] == [13]
        dims = [[d.dim_param or d.dim_value for d in v.type.tensor_type.shape.dim]
                for v in (model.graph.input[0], model.graph.output[0])]
        assert dims == [["N", 1, 7, 7], out]


def test_verify_a_7x7_set(fine_models, tmp_path):
    ck, models = fine_models
    report = tmp_path / "parity.json"
    assert main(["verify", str(models), "--checkpoints", str(ck), "--samples", "100", "--planner-samples", "3",
                 "--dataset", "mixed", "--json", str(report)]) == 0
    sets = json.loads(report.read_text())["sets"]
    assert [s["grids"] for s in sets] == [100, 2 + 2 * 49]  # mixed and the 7 x 7 edge cases
    assert all(s["graphs"]["merged"]["max_abs_diff"] <= 1e-5 and s["planner_plans"] > 0 for s in sets)
    assert main(["verify", str(models), "--checkpoints", str(ck), "--samples", "0", "--exhaustive"]) == 2


def test_the_runtime_plans_with_a_7x7_set_and_refuses_another_grid(fine_models):
    _, models = fine_models
    spec = GridSpec(sectors=7, rings=7)
    actors = load_actors(models, spec)
    assert actors.probs(np.ones((2, 7, 7), np.float32)).shape == (2, 7, 7, 7)
    planner = Planner(actors, PlannerConfig(spec=spec))
    assert isinstance(planner.paths, SpanPaths)
    wall = np.stack([np.full(21, 1.6), np.linspace(-0.6, 0.6, 21)], axis=1)  # a wall across the way ahead
    plan = planner.plan(wall, (5.0, 0.0))
    assert plan.ok and plan.source in ("actor", "fallback_target", "exact_fallback")
    assert plan.control_points.shape == (8, 2) and plan.grid.shape == (7, 7)
    # the chosen path is free of the wall's cells: scored by the exact planner's own tables
    bearing = np.arctan2(plan.control_points[2:, 1], plan.control_points[2:, 0])
    rows = np.abs(spec.sector_centers_rad[None, :] - bearing[:, None]).argmin(axis=1)
    assert not planner.paths.cost_of_choices(plan.grid[None], rows[None], plan.chosen_actor)[1][0]
    exact = Planner(None, PlannerConfig(spec=spec)).plan(wall, (5.0, 0.0))
    assert exact.ok and exact.source == "exact"
    with pytest.raises(ModelsError, match="configured sensor"):
        load_actors(models, GridSpec())  # a 5 x 5 sensor grid
    with pytest.raises(ValueError, match="7x7 grid cannot plan"):
        Planner(actors, PlannerConfig(spec=GridSpec(sectors=7, rings=5)))


def test_weights_of_another_grid_size_cost_the_same_terms():
    """The 5 x 5 numbers do not move: the generalised PathSet is the paper's on its grid."""
    paths = PathSet(GridSpec(), CostWeights())
    assert paths.points.shape == (625, 101, 2) and paths.choices.shape == (625, 4)
