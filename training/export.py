"""Export a checkpoints folder to a models folder: one ONNX file per actor, merged.onnx, manifest.json.

`export(checkpoints, out) -> Path`:
1. load the trained actors (`training.checkpoints.load_actors`, hashes checked);
2. build each actor's graph with `onnx.helper` from its weights (`training.onnx_graph`), write it
   atomically (temporary file, then rename);
3. re-open each file from disk and check it against the contract: `onnx.checker` (full check, with
   shape inference), opset 13, IR version 7, single file, input `grid` [N,1,S,R] and output
   `probs` [N,S,R] (the grid the actors were trained for: [N,1,5,5] and [N,5,5] on the paper's)
   with a dynamic batch dimension;
4. build the merged graph of all actors from the weights read back from those files, write and check it;
5. run torch and onnxruntime on the load-time check grids plus 1,000 random ones, a quick check that
   catches a wrong graph (which differs by 1e-2 or more): fail above 1e-4. `smartbsp verify` is the
   full parity check, at 1e-5;
6. write manifest.json last, so a folder with a manifest is always complete;
7. load the folder with the runtime's own checks (`deploy.actors.load_actors`).

All of it happens in a temporary folder beside `out`, which replaces `out` only once verified:
a failed export (or re-export) leaves the old folder as it was, loadable. An existing `out` is
replaced only if it is a models folder (it has a manifest.json) or empty.
"""
import hashlib
import json
import logging
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import onnx
import torch

from deploy.models_contract import FORMAT, INPUT_NAME, IR_VERSION, MANIFEST, MERGED, OPSET, OUTPUT_NAME
from smartbsp.errors import InputError
from smartbsp.files import write_bytes_atomic
from smartbsp.grid import GridSpec

from . import onnx_graph
from .checkpoints import META, grid_spec, load_actors, sha256_of

log = logging.getLogger("smartbsp.export")

QUICK_TOL = 1e-4  # a wrong graph, not float32 rounding (verify judges 1e-5)
QUICK_SAMPLES = 1000


class ExportError(RuntimeError):
    """An exported file does not follow the contract (a bug in the export, not bad input)."""


def actor_file(k: int) -> str:
    return f"actor_{k}.onnx"


def _dims(value_info) -> list:
    return [d.dim_param or "?" if not d.HasField("dim_value") else d.dim_value
            for d in value_info.type.tensor_type.shape.dim]


def check_file(path: Path, out_item_shape, grid_shape=(5, 5)) -> onnx.ModelProto:
    """Re-open an exported file and check it against the contract for a grid of `grid_shape`
    (sectors, rings); returns the model."""
    model = onnx.load(str(path), load_external_data=False)
    try:
        onnx.checker.check_model(model, full_check=True)
    except onnx.checker.ValidationError as exc:
        raise ExportError(f"{path}: onnx.checker: {exc}") from None
    problems = []
    if model.ir_version != IR_VERSION:
        problems.append(f"IR version {model.ir_version}, not {IR_VERSION}")
    opsets = {(o.domain or "ai.onnx"): o.version for o in model.opset_import}
    if opsets != {"ai.onnx": OPSET}:
        problems.append(f"opsets {opsets}, not ai.onnx {OPSET} only")
    if any(t.data_location == onnx.TensorProto.EXTERNAL or len(t.external_data) for t in model.graph.initializer):
        problems.append("external data")
    ios = (("input", model.graph.input, INPUT_NAME, [1, *grid_shape]),
           ("output", model.graph.output, OUTPUT_NAME, list(out_item_shape)))
    for kind, args, name, item in ios:
        if len(args) != 1 or args[0].name != name:
            problems.append(f"{kind}s {[a.name for a in args]}, not [{name!r}]")
            continue
        if args[0].type.tensor_type.elem_type != onnx.TensorProto.FLOAT:
            problems.append(f"{kind} {name!r} is not float32")
        dims = _dims(args[0])
        if dims[1:] != item or not isinstance(dims[0], str):
            problems.append(f"{kind} {name!r} has shape {dims}, not [N, {', '.join(map(str, item))}]")
    if problems:
        raise ExportError(f"{path}: " + "; ".join(problems))
    return model


def _write_model(path: Path, model: onnx.ModelProto) -> str:
    data = model.SerializeToString()
    write_bytes_atomic(path, data)
    return hashlib.sha256(data).hexdigest()


def _quick_parity(actors, folder: Path, spec: GridSpec):
    """(max abs difference torch vs onnxruntime, files and merged, number of grids) on fixed and random grids."""
    import onnxruntime as ort

    from deploy.actors import check_grids

    rng = np.random.default_rng(0)
    grids = np.concatenate([check_grids(spec), (rng.random((QUICK_SAMPLES,) + spec.shape) >= 0.25).astype(np.float32)])
    x = grids.reshape((-1, 1) + spec.shape)
    with torch.no_grad():
        xt = torch.from_numpy(x)
        ref = torch.stack([a(xt) for a in actors], dim=1).numpy()
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1

    def run(name):
        session = ort.InferenceSession(str(folder / name), sess_options=opts, providers=["CPUExecutionProvider"])
        return session.run(None, {INPUT_NAME: x})[0]

    files = np.stack([run(actor_file(k)) for k in range(len(actors))], axis=1)
    diff = max(float(np.abs(files - ref).max()), float(np.abs(run(MERGED) - ref).max()))
    if not diff <= QUICK_TOL:
        raise ExportError(f"{folder}: onnxruntime differs from torch by {diff:.2e} (> {QUICK_TOL:g})")
    return diff, len(grids)


def check_target(out: Path) -> None:
    """`out` may be written: absent, an empty folder, or a models folder (with a manifest.json) that
    the export replaces; anything else (a file, a folder of other things) is refused."""
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / MANIFEST).is_file():
        raise InputError(f"--out {out}: a folder that is not a models folder (no {MANIFEST}); "
                         "refusing to replace it: give a new or empty folder")


def export(checkpoints, out) -> Path:
    """Write the models folder `out` from the checkpoints folder `checkpoints`; returns `out`.
    Built and verified in a temporary folder beside `out`, then swapped in."""
    checkpoints, out = Path(checkpoints), Path(out)
    actors, meta = load_actors(checkpoints)
    if not meta.get("complete", True):
        log.warning("%s: checkpoint.json says training is not complete; exporting the last checkpoint",
                    checkpoints)
    spec = grid_spec(meta, checkpoints / META)  # the geometry the actors were trained for
    check_target(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.export-"))
    try:
        umask = os.umask(0)
        os.umask(umask)
        tmp.chmod(0o777 & ~umask)  # mkdtemp's 0700 is not a models folder's mode
        _write_models(checkpoints, actors, meta, spec, tmp)
        from deploy.actors import load_actors as load_models

        load_models(tmp, spec)  # the runtime's own checks, before anything is replaced
        _swap_in(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _swap_in(new: Path, out: Path) -> None:
    """Replace `out` by the folder `new` (two renames; the old folder is put back if the second fails)."""
    if not out.exists():
        os.rename(new, out)
        return
    old = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old-"))
    os.rmdir(old)
    os.rename(out, old)
    try:
        os.rename(new, out)
    except BaseException:
        os.rename(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)


def _write_models(checkpoints: Path, actors, meta: dict, spec, out: Path) -> None:
    """The files of a models folder, written to `out` and checked (steps 2-6 above)."""
    entries, weights = [], []
    for k, actor in enumerate(actors):
        path = out / actor_file(k)
        digest = _write_model(path, onnx_graph.actor_model(onnx_graph.actor_weights(actor), f"smartbsp_actor_{k}",
                                                           spec.shape))
        model = check_file(path, list(spec.shape), spec.shape)
        weights.append(onnx_graph.weights_from_model(model))
        source = sorted(meta["actors"], key=lambda a: a["target_sector"])[k]
        entries.append({"target_sector": k, "path": actor_file(k), "sha256": digest,
                        "source": {"path": source["path"], "sha256": sha256_of(checkpoints / source["path"])}})
    merged_digest = _write_model(out / MERGED, onnx_graph.merged_model(weights, grid_shape=spec.shape))
    check_file(out / MERGED, [len(actors), *spec.shape], spec.shape)
    diff, n_checked = _quick_parity(actors, out, spec)
    log.info("%d actor files and %s written and checked (opset %d, IR %d); torch vs onnxruntime %.1e",
             len(actors), MERGED, OPSET, IR_VERSION, diff)
    skip = {"format", "actors", "variant", "channels", "layers", "grid", "cost", "metrics"}
    manifest = {
        "format": FORMAT,
        "grid": spec.to_dict(),
        "actors": entries,
        "merged": {"path": MERGED, "sha256": merged_digest, "output": "probs [N, actor, row, column]",
                   "built_from": [e["path"] for e in entries]},
        "onnx": {"opset": OPSET, "ir_version": IR_VERSION,
                 "input": "grid float32 [N,1,{},{}]".format(*spec.shape),
                 "output": "probs float32 [N,{},{}]".format(*spec.shape),
                 "builder": onnx_graph.PRODUCER, "onnx": onnx.__version__, "torch": torch.__version__},
        "variant": meta.get("variant"),
        "channels": meta.get("channels"),
        "layers": meta.get("layers", 2),
        "cost": meta.get("cost"),
        "metrics": meta.get("metrics"),
        "training": {key: value for key, value in meta.items() if key not in skip},
        "source": {"checkpoints": str(checkpoints), "checkpoint_json_sha256": sha256_of(checkpoints / META),
                   "actors": [e["source"] for e in entries]},
        "export_check": {"max_abs_diff_torch_onnxruntime": diff, "grids": n_checked},
    }
    write_bytes_atomic(out / MANIFEST, (json.dumps(manifest, indent=2) + "\n").encode())
