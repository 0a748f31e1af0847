"""checkpoint.json, train_state.pt and manifest.json a user hands the product, through the real
command line: each bad one exits with status 2 in one line naming the file and field; a failed
re-export leaves the old models folder loadable."""
import json
import os
import shutil
from pathlib import Path

import pytest
from cli_testing import assert_refused

from deploy.actors import load_actors as load_models
from smartbsp.cli import main
from smartbsp.grid import GridSpec

ROOT = Path(__file__).resolve().parents[2]
PRETRAINED = ROOT / "training" / "pretrained"
MODELS = ROOT / "deploy" / "models"


@pytest.fixture
def checkpoints(tmp_path):
    folder = tmp_path / "ck"
    shutil.copytree(PRETRAINED, folder)
    return folder


def edit_json(path, change):
    doc = json.loads(path.read_text())
    path.write_text(json.dumps(change(doc)))


CHECKPOINT_JSON = [
    ("top-level list", lambda d: [d], "must hold a JSON object, found list"),
    ("no format", lambda d: {k: x for k, x in d.items() if k != "format"}, "field 'format'"),
    ("no actors", lambda d: {k: x for k, x in d.items() if k != "actors"}, "field 'actors'"),
    ("actor not an object", lambda d: {**d, "actors": [1, 2, 3, 4, 5]}, "field 'actors'"),
    ("sector as string", lambda d: {**d, "actors": [{**a, "target_sector": str(a["target_sector"])}
                                                    for a in d["actors"]]}, "field 'actors'"),
    ("layers 0", lambda d: {**d, "layers": 0}, "field 'layers' must be an integer in [2, 64], got 0"),
    ("layers string", lambda d: {**d, "layers": "2"}, "field 'layers'"),
    ("channels huge", lambda d: {**d, "channels": 10**9}, "field 'channels'"),
    ("unknown variant", lambda d: {**d, "variant": "resnet"}, "field 'variant'"),
    ("absolute path", lambda d: {**d, "actors": [{**a, "path": "/etc/passwd"} for a in d["actors"]]},
     ".path must be a file name inside the folder, got '/etc/passwd'"),
    ("dotdot path", lambda d: {**d, "actors": [{**a, "path": "../x/" + a["path"]} for a in d["actors"]]},
     ".path must be a file name inside the folder"),
    ("fov as string", lambda d: {**d, "grid": {**d["grid"], "fov_deg": "100"}}, "field 'grid'"),
]


@pytest.mark.parametrize("change,fragment", [c[1:] for c in CHECKPOINT_JSON], ids=[c[0] for c in CHECKPOINT_JSON])
def test_a_bad_checkpoint_json_is_refused(checkpoints, caplog, capsys, change, fragment):
    edit_json(checkpoints / "checkpoint.json", change)
    assert_refused(caplog, capsys, ["evaluate", "--checkpoints", checkpoints, "--samples", "5"],
                   "checkpoint.json", fragment)


@pytest.mark.parametrize("data,fragment", [
    (b"\xff\xfe{}", "not valid JSON"), (b"[" * 100_000, "nested too deeply"), (b"\x00\x01garbage", "not valid JSON"),
])
def test_a_checkpoint_json_that_is_not_json(checkpoints, caplog, capsys, data, fragment):
    (checkpoints / "checkpoint.json").write_bytes(data)
    assert_refused(caplog, capsys, ["export", checkpoints, "--out", checkpoints.parent / "m"], "checkpoint.json",
                   fragment)
    assert not (checkpoints.parent / "m").exists()


def test_an_actor_file_linked_outside_the_folder_is_refused(checkpoints, tmp_path, caplog, capsys):
    outside = tmp_path / "elsewhere.pt"
    shutil.move(checkpoints / "actor_2.pt", outside)
    os.symlink(outside, checkpoints / "actor_2.pt")  # same bytes: the hash alone would pass it
    assert_refused(caplog, capsys, ["evaluate", "--checkpoints", checkpoints, "--samples", "5"], "actor_2.pt",
                   "outside the checkpoints folder")


@pytest.mark.parametrize("data", [b"garbage", b"PK\x03\x04" + bytes(100), b""])
def test_a_garbage_train_state_is_refused(tmp_path, caplog, capsys, data):
    out = tmp_path / "run"
    out.mkdir()
    (out / "train_state.pt").write_bytes(data)
    assert_refused(caplog, capsys, ["train", "--out", out, "--grids", "64", "--batch-size", "32", "--epochs", "1"],
                   "train_state.pt: not a resumable training state", "--restart")
    assert os.listdir(out) == ["train_state.pt"]


# ---------------------------------------------------------------------------------------------
# models folders


@pytest.fixture
def models(tmp_path):
    folder = tmp_path / "models"
    shutil.copytree(MODELS, folder)
    return folder


def test_a_manifest_that_is_a_folder(models, caplog, capsys):
    (models / "manifest.json").unlink()
    (models / "manifest.json").mkdir()
    assert_refused(caplog, capsys, ["evaluate", "--models", models, "--samples", "5"], "manifest.json",
                   "cannot be read")


@pytest.mark.parametrize("change,fragment", [
    (lambda d: {**d, "grid": {**d["grid"], "fov_deg": "100"}}, "field 'grid'"),
    (lambda d: {**d, "grid": {**d["grid"], "range_m": True}}, "field 'grid'"),
    (lambda d: [d], "must hold a JSON object"),
])
def test_a_bad_manifest_field(models, caplog, capsys, change, fragment):
    edit_json(models / "manifest.json", change)
    for argv in (["evaluate", "--models", models, "--samples", "5"],
                 ["bench", "--models", models, "--cycles", "1", "--scans", "1"],
                 ["twin", "run", "scenario1:0", "--models", models, "--max-time", "0.1"]):
        caplog.clear()
        assert_refused(caplog, capsys, argv, "manifest.json", fragment)


def test_a_models_file_linked_outside_the_folder_is_refused(models, tmp_path, caplog, capsys):
    outside = tmp_path / "elsewhere.onnx"
    shutil.move(models / "actor_3.onnx", outside)
    os.symlink(outside, models / "actor_3.onnx")
    assert_refused(caplog, capsys, ["evaluate", "--models", models, "--samples", "5"], "actor_3.onnx",
                   "outside the models folder")


# ---------------------------------------------------------------------------------------------
# export


def test_a_failed_re_export_leaves_the_old_folder_loadable(tmp_path, monkeypatch, caplog, capsys):
    import training.export

    out = tmp_path / "m"
    assert main(["export", str(PRETRAINED), "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    load_models(out, GridSpec())

    def broken(actors, folder, spec):
        raise training.export.ExportError(f"{folder}: onnxruntime differs from torch")

    monkeypatch.setattr(training.export, "_quick_parity", broken)
    caplog.clear()
    message = assert_refused(caplog, capsys, ["export", PRETRAINED, "--out", out], "smartbsp export failed",
                             "ExportError", status=1)
    assert "onnxruntime differs from torch" in message
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    load_models(out, GridSpec())
    assert sorted(os.listdir(tmp_path)) == ["m"]  # no temporary folder left behind


def test_export_never_replaces_a_folder_that_is_not_a_models_folder(tmp_path, caplog, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert_refused(caplog, capsys, ["export", PRETRAINED, "--out", out], "not a models folder")
    assert os.listdir(out) == ["notes.txt"]
