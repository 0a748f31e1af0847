"""The onnxruntime actor runtime: contract checks with clear errors, merged graph, no torch/scipy/onnx."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from deploy import onnx_wire
from deploy.actors import (
    DEFAULT_MODELS,
    SHIPPED_MODELS,
    InputError,
    ModelsError,
    check_grids,
    load_actors,
    models_grid,
    shipped_models_for,
)
from smartbsp.grid import GridSpec

SPEC = GridSpec()
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """A models folder exported from five random-init actors (seeded)."""
    torch = pytest.importorskip("torch")
    from training.checkpoints import save_actors
    from training.export import export
    from training.networks import Actor

    root = tmp_path_factory.mktemp("actors")
    torch.manual_seed(3)
    save_actors(root / "ck", [Actor("paper") for _ in range(5)], {"grid": SPEC.to_dict()})
    return export(root / "ck", root / "models")


@pytest.fixture
def folder(models, tmp_path):
    """A private copy of `models` to break."""
    return Path(shutil.copytree(models, tmp_path / "models"))


def _manifest(folder):
    return json.loads((folder / "manifest.json").read_text())


def _write_manifest(folder, doc):
    (folder / "manifest.json").write_text(json.dumps(doc))


def _replace_file(folder, name, data):
    """Overwrite a listed file and update its hash, so the check under test is the one that fires."""
    import hashlib

    (folder / name).write_bytes(data)
    doc = _manifest(folder)
    for entry in doc["actors"] + [doc["merged"]]:
        if entry["path"] == name:
            entry["sha256"] = hashlib.sha256(data).hexdigest()
    _write_manifest(folder, doc)


def _error(folder, spec=SPEC):
    with pytest.raises(ModelsError) as info:
        load_actors(folder, spec)
    assert isinstance(info.value, InputError)
    return str(info.value)


def _onnx_model(folder, name):
    onnx = pytest.importorskip("onnx")
    return onnx, onnx.load(str(folder / name))


def test_loads_and_merged_equals_files(models):
    actors = load_actors(models, SPEC)
    assert actors.merged_source == "merged.onnx"
    assert actors.session_providers == ["CPUExecutionProvider"]
    grids = np.concatenate([check_grids(), (np.random.default_rng(5).random((500, 5, 5)) > 0.3).astype(np.float32)])
    merged, files = actors.probs(grids), actors.probs_per_file(grids)
    assert merged.shape == (len(grids), 5, 5, 5) and merged.dtype == np.float32
    np.testing.assert_allclose(merged, files, atol=1e-6, rtol=0)
    np.testing.assert_allclose(merged.sum(axis=2), 1.0, atol=1e-5)
    np.testing.assert_array_equal(actors.probs(grids[:, None]), merged)  # [N,1,5,5] input too
    with pytest.raises(ValueError, match="grids must be"):
        actors.probs(np.ones((3, 4, 5), np.float32))


def test_composed_graph_without_merged_is_bit_identical(folder):
    doc = _manifest(folder)
    del doc["merged"]
    _write_manifest(folder, doc)
    (folder / "merged.onnx").unlink()
    actors = load_actors(folder, SPEC)
    assert actors.merged_source == "composed"
    grids = (np.random.default_rng(6).random((300, 5, 5)) > 0.4).astype(np.float32)
    np.testing.assert_array_equal(actors.probs(grids), actors.probs_per_file(grids))


def test_wrong_hash(folder):
    data = bytearray((folder / "actor_1.onnx").read_bytes())
    data[-1] ^= 1
    (folder / "actor_1.onnx").write_bytes(bytes(data))
    msg = _error(folder)
    assert str(folder / "actor_1.onnx") in msg and "sha256" in msg


def test_missing_file(folder):
    (folder / "actor_3.onnx").unlink()
    msg = _error(folder)
    assert str(folder / "actor_3.onnx") in msg and "missing" in msg


def test_truncated_file(folder):
    data = (folder / "actor_0.onnx").read_bytes()
    _replace_file(folder, "actor_0.onnx", data[: len(data) // 2])
    msg = _error(folder)
    assert str(folder / "actor_0.onnx") in msg and "not a valid ONNX file" in msg


def test_wrong_opset(folder):
    onnx, model = _onnx_model(folder, "actor_2.onnx")
    model.opset_import[0].version = 12
    _replace_file(folder, "actor_2.onnx", model.SerializeToString())
    msg = _error(folder)
    assert str(folder / "actor_2.onnx") in msg and "opset" in msg and "13" in msg


def test_wrong_ir_version(folder):
    onnx, model = _onnx_model(folder, "actor_4.onnx")
    model.ir_version = 10
    _replace_file(folder, "actor_4.onnx", model.SerializeToString())
    msg = _error(folder)
    assert str(folder / "actor_4.onnx") in msg and "IR version 10" in msg


def test_wrong_output_shape(folder):
    onnx, model = _onnx_model(folder, "actor_1.onnx")
    shape = [i for i in model.graph.initializer if i.name == "shape"][0]
    shape.CopyFrom(onnx.numpy_helper.from_array(np.array([-1, 25], np.int64), "shape"))
    out = model.graph.output[0].type.tensor_type.shape
    del out.dim[1:]
    out.dim.add().dim_value = 25
    _replace_file(folder, "actor_1.onnx", model.SerializeToString())
    msg = _error(folder)
    assert str(folder / "actor_1.onnx") in msg and "shape" in msg and "[N, 5, 5]" in msg


def test_wrong_input_name(folder):
    onnx, model = _onnx_model(folder, "actor_0.onnx")
    model.graph.input[0].name = "x"
    for node in model.graph.node:
        node.input[:] = ["x" if i == "grid" else i for i in node.input]
    _replace_file(folder, "actor_0.onnx", model.SerializeToString())
    msg = _error(folder)
    assert str(folder / "actor_0.onnx") in msg and "'x'" in msg and "'grid'" in msg


def test_fixed_batch_dimension(folder):
    onnx, model = _onnx_model(folder, "actor_0.onnx")
    for vi in (model.graph.input[0], model.graph.output[0]):
        vi.type.tensor_type.shape.dim[0].dim_value = 1
    _replace_file(folder, "actor_0.onnx", model.SerializeToString())
    msg = _error(folder)
    assert str(folder / "actor_0.onnx") in msg and "batch dimension" in msg


def test_softmax_over_wrong_axis(folder):
    onnx, model = _onnx_model(folder, "actor_3.onnx")
    for node in model.graph.node:
        if node.op_type == "Softmax":
            node.attribute[0].i = 2
    _replace_file(folder, "actor_3.onnx", model.SerializeToString())
    msg = _error(folder)
    assert str(folder / "actor_3.onnx") in msg and "softmax over the 5 rows" in msg


def test_merged_graph_that_differs_from_files(folder, models):
    onnx = pytest.importorskip("onnx")
    model = onnx.load(str(folder / "merged.onnx"))
    bias = [i for i in model.graph.initializer if i.name == "conv2.folded_bias"][0]
    arr = onnx.numpy_helper.to_array(bias).copy()
    arr[2] += 0.5
    bias.CopyFrom(onnx.numpy_helper.from_array(arr, "conv2.folded_bias"))
    _replace_file(folder, "merged.onnx", model.SerializeToString())
    msg = _error(folder)
    assert str(folder / "merged.onnx") in msg and "differs from the 5 actor files" in msg


def test_wrong_grid_geometry(folder):
    msg = _error(folder, GridSpec(fov_deg=120.0, range_m=0.8))
    assert str(folder / "manifest.json") in msg and "configured sensor" in msg
    doc = _manifest(folder)
    doc["grid"] = {"fov": 100}
    _write_manifest(folder, doc)
    assert "field 'grid'" in _error(folder)


def test_shipped_models_for_picks_the_folder_trained_for_the_sensor(models, tmp_path):
    geometries = ((100.0, 3.0), (120.0, 0.8), (180.0, 0.8))
    folders = []
    for fov, rng in geometries:
        f = Path(shutil.copytree(models, tmp_path / f"fov{fov:g}"))
        _write_manifest(f, dict(_manifest(f), grid=GridSpec(fov, rng).to_dict()))
        folders.append(f)
    shipped = (tmp_path / "not_exported", *folders)  # a listed folder without a manifest is passed over
    for (fov, rng), f in zip(geometries, folders):
        assert shipped_models_for(GridSpec(fov_deg=fov, range_m=rng), shipped) == f
        assert models_grid(f) == GridSpec(fov, rng)
    with pytest.raises(ModelsError) as err:
        shipped_models_for(GridSpec(fov_deg=90.0, range_m=2.0), shipped)
    msg = str(err.value)
    assert "fov 90 deg / range 2 m" in msg and "smartbsp train --out DIR --fov-deg 90 --range-m 2" in msg
    assert all(f"fov {fov:g} deg / range {rng:g} m / 5x5 ({f})" in msg for (fov, rng), f in zip(geometries, folders))


def test_each_shipped_models_folder_is_the_default_for_its_sensor():
    expected = {(100.0, 3.0, 5): DEFAULT_MODELS, (120.0, 0.8, 5): REPO / "deploy" / "models_fov120_r80cm",
                (180.0, 0.8, 5): REPO / "deploy" / "models_fov180_r80cm",
                (100.0, 3.0, 7): REPO / "deploy" / "models_7x7"}
    assert sorted(SHIPPED_MODELS) == sorted(expected.values())
    for (fov, rng, size), folder in expected.items():
        spec = GridSpec(fov_deg=fov, range_m=rng, sectors=size, rings=size)
        assert models_grid(folder) == spec and shipped_models_for(spec) == folder
        assert load_actors(shipped_models_for(spec), spec).folder == folder
    with pytest.raises(ModelsError, match="smartbsp train --out DIR --fov-deg 360 --range-m 12"):
        shipped_models_for(GridSpec(fov_deg=360.0, range_m=12.0))


def test_shipped_models_folders_go_into_the_wheel():
    """A non-editable install (the Jetson image's `pip install .`) takes data folders as namespace
    packages: a folder whose name is not a Python identifier (a dot, a dash) is left out."""
    for folder in SHIPPED_MODELS:
        parts = folder.relative_to(REPO).parts
        assert all(part.isidentifier() for part in parts), folder


def test_bad_manifest_json(folder):
    (folder / "manifest.json").write_text('{"format": "smartbsp.models/1", "actors": [')
    msg = _error(folder)
    assert str(folder / "manifest.json") in msg and "not valid JSON" in msg


def test_manifest_fields(folder):
    doc = _manifest(folder)
    _write_manifest(folder, dict(doc, format="smartbsp.models/0"))
    assert "'format'" in _error(folder)
    _write_manifest(folder, dict(doc, actors=doc["actors"][:4]))
    assert "target sectors 0..4" in _error(folder)
    _write_manifest(folder, dict(doc, actors=[dict(a, path="../x.onnx") if a["target_sector"] == 0 else a
                                              for a in doc["actors"]]))
    assert "plain name" in _error(folder)
    (folder / "manifest.json").unlink()
    assert "not found" in _error(folder)
    assert "not a directory" in _error(folder / "nothing")


def test_unknown_provider(models):
    with pytest.raises(InputError, match="TensorrtExecutionProvider"):
        load_actors(models, SPEC, providers=["TensorrtExecutionProvider"])


def test_wire_reads_opset_and_ir(models):
    info = onnx_wire.read_model((models / "actor_0.onnx").read_bytes())
    assert (info.ir_version, info.opsets, info.external_data) == (7, {"": 13}, False)
    with pytest.raises(onnx_wire.WireError):
        onnx_wire.read_model(b"\x08")
    assert onnx_wire._varint(300) == b"\xac\x02"
    assert list(onnx_wire.fields(onnx_wire.encode([(1, onnx_wire.VARINT, -1)]))) == [(1, 0, (1 << 64) - 1)]


def test_shipped_models_run_without_torch_scipy_onnx():
    if not (DEFAULT_MODELS / "manifest.json").is_file():
        pytest.skip("deploy/models has not been exported yet")
    code = (
        "import sys, numpy as np, deploy.actors as da\n"
        "from smartbsp.grid import GridSpec\n"
        "a = da.load_actors(da.DEFAULT_MODELS, GridSpec())\n"
        "p = a.probs(np.ones((2, 5, 5), np.float32))\n"
        "assert p.shape == (2, 5, 5, 5), p.shape\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'scipy', 'onnx'))\n"
        "assert not bad, bad\n"
        "print('ok', a.merged_source)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(REPO))
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("ok merged.onnx")


def test_bench_smoke(models, tmp_path):
    from deploy import cmd_bench
    from smartbsp.cli import main

    scans = cmd_bench.make_scans(20, seed=1)
    assert scans.shape == (20, 360) and np.isnan(scans).any() and (np.nan_to_num(scans, nan=9.0) > 0.1).all()
    out = tmp_path / "bench.json"
    assert main(["bench", "--models", str(models), "--cycles", "30", "--scans", "10", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert [r["name"] for r in doc["results"]] == ["onnxruntime 5x5", "exact 5x5 (625 paths)", "onnxruntime actors 5x5"]
    assert all(r["p50_us"] > 0 and r["cycles"] == 30 for r in doc["results"])
    assert sum(doc["results"][0]["sources"].values()) == 30
    # without --models: the shipped models of the sensor, on scenes scaled to its range
    assert main(["bench", "--fov-deg", "120", "--range-m", "0.8", "--cycles", "30", "--scans", "10",
                 "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert [Path(m).name for m in doc["models"]] == ["models_fov120_r80cm"]
    assert doc["results"][0]["sources"].get("direct", 0) < 30  # obstacles within the 0.8 m grid
    near = cmd_bench.make_scans(20, seed=1, scale=0.8 / 3.0)
    np.testing.assert_allclose(near, scans * (0.8 / 3.0))


def test_folder_from_another_exporter_runs_composed(tmp_path):
    """A contract folder from elsewhere (here torch's legacy exporter, no merged.onnx) loads and is composed."""
    import hashlib

    from legacy_export import legacy_onnx

    torch = pytest.importorskip("torch")
    from training.networks import Actor

    torch.manual_seed(4)
    actors = [Actor("paper").eval() for _ in range(5)]
    entries = []
    for k, actor in enumerate(actors):
        data = legacy_onnx(actor, batch_dim="batch")
        (tmp_path / f"a{k}.onnx").write_bytes(data)
        entries.append({"target_sector": k, "path": f"a{k}.onnx", "sha256": hashlib.sha256(data).hexdigest()})
    (tmp_path / "manifest.json").write_text(json.dumps({"format": "smartbsp.models/1", "grid": SPEC.to_dict(),
                                                        "actors": entries}))
    runtime = load_actors(tmp_path, SPEC)
    assert runtime.merged_source == "composed"
    grids = check_grids()
    with torch.no_grad():
        want = torch.stack([a(torch.from_numpy(grids[:, None])) for a in actors], dim=1).numpy()
    np.testing.assert_allclose(runtime.probs(grids), want, atol=1e-6, rtol=0)
    np.testing.assert_array_equal(runtime.probs(grids), runtime.probs_per_file(grids))
