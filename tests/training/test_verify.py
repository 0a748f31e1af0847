"""Parity of exported models with their checkpoints, on a small sample; a tampered model fails."""
import json
import shutil

import numpy as np
import pytest
import torch

from smartbsp.cli import main
from training import parity
from training.checkpoints import save_actors
from training.export import export
from training.networks import Actor


def _checkpoints(folder, seed, variant="paper"):
    torch.manual_seed(seed)
    return save_actors(folder, [Actor(variant) for _ in range(5)], {"grid": {"fov_deg": 100, "range_m": 3.0}})


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    root = tmp_path_factory.mktemp("verify")
    ck = _checkpoints(root / "ck", 21, "linear")
    return ck, export(ck, root / "models")


def test_parity_on_small_sample(pair, tmp_path):
    ck, models = pair
    out = tmp_path / "parity.json"
    args = ["verify", str(models), "--checkpoints", str(ck), "--samples", "300", "--planner-samples", "40",
            "--json", str(out)]
    assert main(args) == 0
    doc = json.loads(out.read_text())
    assert doc["ok"] is True
    assert [s["name"] for s in doc["sets"]] == ["authors", "mixed", "density:0.2", "edge cases"]
    for s in doc["sets"]:
        for g in s["graphs"].values():
            assert g["max_abs_diff"] <= 1e-5 and g["argmax_mismatch_grids"] == 0
        assert s["planner_plans"] == 5 * min(40, s["grids"]) and s["planner_mismatches"] == 0


def test_exhaustive_prefix(pair):
    ck, models = pair
    assert main(["verify", str(models), "--checkpoints", str(ck), "--samples", "0", "--exhaustive",
                 "--limit", "5000", "--batch", "2048"]) == 0


def test_tampered_model_fails(pair, tmp_path):
    ck, models = pair
    other = export(_checkpoints(tmp_path / "ck2", 22, "linear"), tmp_path / "other")  # valid files, other weights
    assert main(["verify", str(other), "--checkpoints", str(ck), "--samples", "50", "--planner-samples", "5"]) == 1
    broken = shutil.copytree(models, tmp_path / "broken")
    (broken / "actor_2.onnx").write_bytes((broken / "actor_2.onnx").read_bytes()[:-4])
    assert main(["verify", str(broken), "--checkpoints", str(ck), "--samples", "50"]) == 2  # hash: invalid input


def test_binary_grids_and_edge_cases():
    assert parity.binary_grids(0, 1)[0].min() == 1.0
    assert parity.binary_grids(parity.N_BINARY - 1, parity.N_BINARY)[0].max() == 0.0
    g = parity.binary_grids(1 << 7, (1 << 7) + 1)[0]  # bit 7 = row 1, column 2
    assert np.argwhere(g == 0).tolist() == [[1, 2]]
    assert parity.grid_text(g) == "...../..#../...../...../....."
    edges = parity.edge_grids()
    assert len(edges) == 52 and len({e.tobytes() for e in edges}) == 52


def test_disagreement_reports_margins():
    ref = np.full((1, 5, 5, 5), 0.2, np.float32)
    got = ref.copy()
    ref[0, 3, :, 2] = [0.1, 0.3, 0.2, 0.2, 0.2]
    got[0, 3, :, 2] = [0.1, 0.29, 0.31, 0.15, 0.15]
    grids = np.ones((1, 5, 5), np.float32)
    (d,) = parity.disagreements("merged", grids, ref, got)
    assert (d.actor, d.column, d.torch_row, d.onnx_row, d.tie) == (3, 2, 1, 2, False)
    assert d.torch_margin == pytest.approx(0.1) and d.onnx_margin == pytest.approx(0.02)
    figures, found = parity.graph_figures(grids, ref, got)
    assert figures.argmax_mismatch_grids == 1 and figures.path_mismatch_grids == 1 and not figures.ok(1e-5)
    assert found == [d]


def test_tie_is_reported_but_does_not_fail():
    ref = np.full((1, 5, 5, 5), 0.2, np.float32)
    got = ref.copy()
    got[0, 1, 3, 4] += 2e-8  # one ulp-ish above the tied rows: argmax moves from row 0 to row 3
    grids = np.ones((1, 5, 5), np.float32)
    figures, (d,) = parity.graph_figures(grids, ref, got)
    assert (d.torch_row, d.onnx_row, d.tie, d.torch_margin) == (0, 3, True, 0.0)
    assert (figures.argmax_mismatch_grids, figures.tie_grids, figures.path_mismatch_grids) == (0, 1, 0)
    assert figures.ok(1e-5)
