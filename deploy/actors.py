"""The actors under onnxruntime: load a models folder, check it against the contract, run all at once.

A models folder (docs/onnx.md) holds `manifest.json` and one ONNX file per actor (one per sector of
its grid, S in all): input `grid` float32 [N,1,S,R], output `probs` float32 [N,S,R] ([N,1,5,5] and
[N,5,5] on the paper's grid; the manifest's `grid` says which), dynamic batch, opset 13, IR version
7, no external data. `load_actors` checks all of it (manifest format, grid geometry and size
against the configured sensor's grid, one actor per target sector, every file's sha256, opset, IR
version, names, shapes, and that each column of `probs` is a softmax over the rows) and raises
`ModelsError`, naming the file, on the first thing that is wrong.

Actors are trained for one grid geometry (the sensor's field of view and range, and the grid's
sectors and rings). One models folder per geometry is shipped (`SHIPPED_MODELS`: the paper's
100 deg / 3 m, 5 x 5 in deploy/models, the real-car tests' 120 and 180 deg / 0.8 m beside it, and
the paper's sensor on a 7 x 7 grid in deploy/models_7x7); `shipped_models_for(spec)` is the one
whose manifest grid is the configured sensor's grid, what every command uses when `--models` is
not given.

The planner needs all actors every cycle, so they run as one graph in one onnxruntime call:
grid [N,1,S,R] -> probs [N, S actors, S rows, R columns]. `smartbsp export` ships that graph as
`merged.onnx` (an extra manifest key, `merged`); for a folder without it the five files are
composed into one graph here, byte by byte (`deploy.onnx_wire`, no `onnx` package needed). Either
way the merged graph is checked against the five files on fixed grids at load time.

Run-time imports: onnxruntime, numpy and the standard library only (Python 3.8, numpy 1.19,
onnxruntime 1.10 or later); no torch, no scipy, no onnx.
"""
import hashlib
import json
import logging
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import onnxruntime as ort

from smartbsp.errors import InputError
from smartbsp.grid import GridSpec
from smartbsp.paths import probs_to_choices

from . import onnx_wire
from .models_contract import FORMAT, INPUT_NAME, IR_VERSION, MANIFEST, OPSET, OUTPUT_NAME

log = logging.getLogger("smartbsp.deploy.actors")

DEFAULT_MODELS = Path(__file__).resolve().parent / "models"  # the paper's grid, 100 deg / 3.0 m
# every shipped models folder, one per sensor geometry (`shipped_models_for` picks by manifest grid)
SHIPPED_MODELS = (
    DEFAULT_MODELS,
    DEFAULT_MODELS.parent / "models_fov120_r80cm",  # the paper's real-car test 1: 120 deg / 0.8 m
    DEFAULT_MODELS.parent / "models_fov180_r80cm",  # the paper's real-car test 2: 180 deg / 0.8 m
    DEFAULT_MODELS.parent / "models_7x7",  # the paper's sensor, 100 deg / 3.0 m, on a finer 7 x 7 grid
)
DEFAULT_PROVIDERS = ("CPUExecutionProvider",)
CHECK_TOL = 1e-5  # merged graph against the five files, and softmax column sums, at load time

Provider = Union[str, Tuple[str, Dict[str, str]]]


class ModelsError(InputError):
    """A models folder that does not follow the contract; the message starts with the offending file."""


def check_grids(spec: GridSpec = GridSpec()) -> np.ndarray:
    """The fixed grids [N,S,R] checked at load: all free, all occupied, each single occupied and single
    free cell, and 64 seeded random grids."""
    shape = spec.shape
    eye = np.eye(spec.cells, dtype=np.float32).reshape((-1,) + shape)
    rng = np.random.default_rng(20240613)
    random = (rng.random((64,) + shape) >= 0.3).astype(np.float32)
    return np.concatenate([np.ones((1,) + shape, np.float32), np.zeros((1,) + shape, np.float32),
                           1.0 - eye, eye, random])


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _session_options(threads: int) -> "ort.SessionOptions":
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return opts


def check_providers(providers: Sequence[Provider]) -> List[Provider]:
    available = ort.get_available_providers()
    out = []
    for p in providers:
        name = p[0] if isinstance(p, (tuple, list)) else p
        if name not in available:
            raise InputError(f"onnxruntime provider {name!r} is not available here (available: {', '.join(available)})")
        out.append(tuple(p) if isinstance(p, (tuple, list)) else p)
    return out


def _dims_text(shape) -> str:
    return "[" + ", ".join(str(d) for d in shape) + "]"


def _check_io(path: Path, session, item_in: Sequence[int], item_out: Sequence[int]) -> None:
    """Names, element types and shapes of the one input and the one output, batch dimension dynamic."""
    for kind, args, name, item in (("input", session.get_inputs(), INPUT_NAME, item_in),
                                   ("output", session.get_outputs(), OUTPUT_NAME, item_out)):
        if len(args) != 1:
            names = ", ".join(a.name for a in args)
            raise ModelsError(f"{path}: has {len(args)} {kind}s ({names}); the contract has one, {name!r}")
        arg = args[0]
        want = f"{name!r} float32 [N, {', '.join(str(d) for d in item)}]"
        if arg.name != name:
            raise ModelsError(f"{path}: {kind} is named {arg.name!r}; the contract's {kind} is {want}")
        if arg.type != "tensor(float)":
            raise ModelsError(f"{path}: {kind} {name!r} has type {arg.type}; the contract's {kind} is {want}")
        shape = list(arg.shape)
        if len(shape) != 1 + len(item) or [int(d) if isinstance(d, int) else d for d in shape[1:]] != list(item):
            raise ModelsError(f"{path}: {kind} {name!r} has shape {_dims_text(shape)}; the contract's {kind} is {want}")
        if isinstance(shape[0], int):
            raise ModelsError(f"{path}: {kind} {name!r} has a fixed batch dimension {shape[0]}; "
                              f"the contract's batch dimension is dynamic ({want})")


class OnnxActors:
    """The actors of a models folder under onnxruntime (see `load_actors`); `spec` their grid."""

    def __init__(self, folder: Path, manifest: dict, merged, merged_source: str, files: Sequence,
                 providers: Sequence[Provider]):
        self.folder = folder
        self.manifest = manifest
        self.spec = GridSpec.from_dict(manifest["grid"])
        self.merged_source = merged_source  # "merged.onnx" (shipped) or "composed" (built at load)
        self.providers = tuple(providers)
        self._merged = merged
        self._files = tuple(files)
        self._out = [merged.get_outputs()[0].name]
        # one grid per planning cycle: bound buffers spare onnxruntime converting the input and
        # allocating the output on every call (about 4 us of a 28 us call, docs/benchmarks.md)
        self._one_grid = np.empty((1, 1) + self.spec.shape, dtype=np.float32)
        self._one_probs = np.empty((1, self.spec.sectors) + self.spec.shape, dtype=np.float32)
        self._binding = merged.io_binding()
        self._binding.bind_input(INPUT_NAME, "cpu", 0, np.float32, self._one_grid.shape, self._one_grid.ctypes.data)
        self._binding.bind_output(self._out[0], "cpu", 0, np.float32, self._one_probs.shape,
                                  self._one_probs.ctypes.data)

    @property
    def session_providers(self) -> List[str]:
        """The providers onnxruntime actually uses for the merged graph, in priority order."""
        return self._merged.get_providers()

    def _as_input(self, grids) -> np.ndarray:
        x = np.asarray(grids, dtype=np.float32)
        shape = self.spec.shape
        if x.ndim < 2 or x.shape[-2:] != shape or (x.ndim == 4 and x.shape[1] != 1) or x.ndim > 4:
            raise ValueError("grids must be [N,{0},{1}] or [N,1,{0},{1}], got shape {2}".format(*shape, x.shape))
        return np.ascontiguousarray(x.reshape((-1, 1) + shape))

    def probs(self, grids) -> np.ndarray:
        """probs float32 [N, S actors, S rows, R columns] of grids [N,S,R] or [N,1,S,R]: one onnxruntime call."""
        x = self._as_input(grids)
        if len(x) != 1:
            return self._merged.run(self._out, {INPUT_NAME: x})[0]
        self._one_grid[...] = x
        self._merged.run_with_iobinding(self._binding)
        return self._one_probs.copy()

    def probs_per_file(self, grids) -> np.ndarray:
        """The same from the actor files run one by one (CPU), for verification."""
        x = self._as_input(grids)
        return np.stack([s.run([OUTPUT_NAME], {INPUT_NAME: x})[0] for s in self._files], axis=1)


def _read_manifest(folder: Path, spec: Optional[GridSpec]) -> dict:
    """The checked manifest of `folder`; its grid must be `spec` (None: any grid geometry)."""
    path = folder / MANIFEST
    if not folder.is_dir():
        raise ModelsError(f"{folder}: not a directory (expected a models folder with {MANIFEST})")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ModelsError(f"{path}: not found (is {folder} a models folder from `smartbsp export`?)") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ModelsError(f"{path}: not valid JSON ({exc})") from None
    except RecursionError:
        raise ModelsError(f"{path}: not valid JSON (nested too deeply)") from None
    except OSError as exc:  # a folder named manifest.json, no permission, ...
        raise ModelsError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if not isinstance(doc, dict):
        raise ModelsError(f"{path}: must hold a JSON object, found {type(doc).__name__}")
    if doc.get("format") != FORMAT:
        raise ModelsError(f"{path}: field 'format' is {doc.get('format')!r}, expected {FORMAT!r}")
    grid = doc.get("grid")
    example = (spec or GridSpec()).to_dict()
    try:
        matches = (spec or GridSpec.from_dict(grid)).matches(grid)
    except (KeyError, TypeError, ValueError, AttributeError):
        raise ModelsError(f"{path}: field 'grid' must be like {json.dumps(example)}, found {grid!r}") from None
    if not matches:
        raise ModelsError(f"{path}: models were trained for grid {json.dumps(grid)}, but the configured sensor "
                          f"gives {json.dumps(spec.to_dict())}")
    count = GridSpec.from_dict(grid).sectors
    actors = doc.get("actors")
    listed = actors if isinstance(actors, list) else []
    sectors = [a.get("target_sector") if isinstance(a, dict) else None for a in listed]
    if not all(type(k) is int for k in sectors) or sorted(sectors) != list(range(count)):
        raise ModelsError(f"{path}: field 'actors' must list target sectors 0..{count - 1} once each "
                          f"(one per sector of its grid)")
    for entry in actors:
        for key in ("path", "sha256"):
            if not isinstance(entry.get(key), str):
                raise ModelsError(f"{path}: actor {entry['target_sector']} has no string field {key!r}")
    merged = doc.get("merged")
    if merged is not None and not (isinstance(merged, dict) and isinstance(merged.get("path"), str)
                                   and isinstance(merged.get("sha256"), str)):
        raise ModelsError(f"{path}: field 'merged' must be {{\"path\": ..., \"sha256\": ...}}, found {merged!r}")
    return doc


def models_grid(models_dir) -> GridSpec:
    """The grid geometry a models folder was trained for (its manifest's `grid`); ModelsError if the
    manifest is missing or not the contract's."""
    folder = Path(models_dir)
    return GridSpec.from_dict(_read_manifest(folder, None)["grid"])


def _geometry_text(spec: GridSpec) -> str:
    return f"fov {spec.fov_deg:g} deg / range {spec.range_m:g} m / {spec.sectors}x{spec.rings}"


def shipped_models_for(spec: GridSpec, shipped: Sequence[Path] = SHIPPED_MODELS) -> Path:
    """The shipped models folder whose manifest grid is `spec` (the default for every command that
    takes `--models`); ModelsError naming the geometries that are shipped, and how to train one, when
    none is. Folders of `shipped` without a readable manifest are passed over."""
    found = []
    for folder in shipped:
        try:
            grid = models_grid(folder)
        except ModelsError:
            continue
        if spec.matches(grid.to_dict()):
            return Path(folder)
        found.append(f"{_geometry_text(grid)} ({folder})")
    have = "; ".join(found) if found else "none (no manifest.json in " + ", ".join(str(f) for f in shipped) + ")"
    raise ModelsError(f"no shipped models for the configured sensor's grid, {_geometry_text(spec)}. Shipped: {have}. "
                      f"Train and export actors for it (smartbsp train --out DIR --fov-deg {spec.fov_deg:g} "
                      f"--range-m {spec.range_m:g} --sectors {spec.sectors} --rings {spec.rings}; smartbsp export DIR "
                      f"--out MODELS, docs/training.md) and pass --models MODELS, or use --planner exact")


def _read_onnx(folder: Path, entry: dict, what: str) -> Tuple[Path, bytes]:
    """The bytes of a listed ONNX file, after the hash, wire-format, IR and opset checks."""
    rel = Path(entry["path"])
    path = folder / rel
    if rel.is_absolute() or ".." in rel.parts:
        raise ModelsError(f"{folder / MANIFEST}: {what} path {entry['path']!r} must be a plain name inside the folder")
    if folder.resolve() not in path.resolve().parents:
        raise ModelsError(f"{path}: a link to {path.resolve()}, outside the models folder ({what}); "
                          "the files must be inside it")
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ModelsError(f"{path}: missing ({what}, listed in {folder / MANIFEST})") from None
    except OSError as exc:
        raise ModelsError(f"{path}: cannot be read ({exc})") from None
    digest = _sha256(data)
    if digest != entry["sha256"].lower():
        raise ModelsError(f"{path}: sha256 is {digest}, but {MANIFEST} lists {entry['sha256']} "
                          f"(file changed or truncated after export)")
    try:
        info = onnx_wire.read_model(data)
    except onnx_wire.WireError as exc:
        raise ModelsError(f"{path}: not a valid ONNX file ({exc})") from None
    if info.ir_version != IR_VERSION:
        raise ModelsError(f"{path}: IR version {info.ir_version}; the contract needs IR version {IR_VERSION} "
                          f"(onnxruntime 1.10 and TensorRT 8.2 on the Jetson)")
    if info.opsets.get("") != OPSET or len(info.opsets) != 1:
        found = ", ".join(f"{d or 'ai.onnx'} {v}" for d, v in sorted(info.opsets.items())) or "none"
        raise ModelsError(f"{path}: opset imports {found}; the contract needs opset {OPSET} of the default "
                          f"ONNX domain only (TensorRT 8.2 parses up to 13)")
    if info.external_data:
        raise ModelsError(f"{path}: keeps tensors in external data files; the contract needs a single file")
    return path, data


def _session(path: Path, data: bytes, opts, providers):
    try:
        return ort.InferenceSession(data, sess_options=opts, providers=list(providers))
    except Exception as exc:  # onnxruntime raises its own exception types, by version
        raise ModelsError(f"{path}: onnxruntime cannot load it ({str(exc).strip()})") from None


def _check_softmax(path: Path, probs: np.ndarray, axis: int) -> None:
    if not np.all(np.isfinite(probs)):
        raise ModelsError(f"{path}: output {OUTPUT_NAME!r} is not finite on the check grids")
    err = float(np.max(np.abs(probs.sum(axis=axis) - 1.0)))
    if err > CHECK_TOL:
        raise ModelsError(f"{path}: columns of {OUTPUT_NAME!r} do not sum to 1 over the rows "
                          f"(off by {err:.2e}); the contract's output is a softmax over the {probs.shape[axis]} rows")


def _check_merged(path: Path, merged: np.ndarray, files: np.ndarray) -> float:
    """The merged graph against the five files on the check grids: max abs diff and argmax (ties exempt)."""
    diff = float(np.max(np.abs(merged - files)))
    if diff > CHECK_TOL:
        raise ModelsError(f"{path}: differs from the {files.shape[1]} actor files by {diff:.2e} (> {CHECK_TOL:g}) "
                          f"on the check grids")
    a_files, a_merged = probs_to_choices(files), probs_to_choices(merged)
    if np.any(a_files != a_merged):
        p = np.moveaxis(files[..., 1:], -2, -1)  # [..., column, row]
        margin = (np.take_along_axis(p, a_files[..., None], -1) - np.take_along_axis(p, a_merged[..., None], -1))
        worst = float(margin.max())
        if worst > CHECK_TOL:
            raise ModelsError(f"{path}: picks other rows than the {files.shape[1]} actor files on the check grids "
                              f"(probability margin up to {worst:.2e})")
    return diff


def load_actors(models_dir=DEFAULT_MODELS, spec: GridSpec = GridSpec(), providers: Optional[Sequence[Provider]] = None,
                threads: int = 1) -> OnnxActors:
    """Load and check a models folder; the merged graph runs on `providers` (default CPU) with `threads`.

    Raises ModelsError (an InputError: exit status 2 on the command line) naming the file at fault.
    The per-actor files always run on the CPU provider, for the checks and `probs_per_file`. `spec`
    None accepts a folder of any grid (what `smartbsp verify` and `bench --models` check).
    """
    folder = Path(models_dir)
    providers = check_providers(DEFAULT_PROVIDERS if providers is None else providers)
    if threads < 1:
        raise InputError(f"threads must be >= 1, got {threads}")
    manifest = _read_manifest(folder, spec)
    grid = GridSpec.from_dict(manifest["grid"])
    input_shape, actor_shape = (1,) + grid.shape, grid.shape
    merged_shape = (grid.sectors,) + grid.shape  # actor, row, column
    cpu_opts = _session_options(threads)
    grids = check_grids(grid)
    x = grids.reshape((-1,) + input_shape)
    files, file_bytes, file_probs = [], [], []
    for entry in sorted(manifest["actors"], key=lambda a: a["target_sector"]):
        path, data = _read_onnx(folder, entry, f"actor {entry['target_sector']}")
        session = _session(path, data, cpu_opts, DEFAULT_PROVIDERS)
        _check_io(path, session, input_shape, actor_shape)
        probs = session.run([OUTPUT_NAME], {INPUT_NAME: x})[0]
        _check_softmax(path, probs, axis=1)
        files.append(session)
        file_bytes.append(data)
        file_probs.append(probs)
    opts = _session_options(threads)
    if manifest.get("merged") is not None:
        path, data = _read_onnx(folder, manifest["merged"], "merged graph")
        source = manifest["merged"]["path"]
    else:
        path = folder / "(actor files, composed at load)"
        try:
            data = onnx_wire.compose(file_bytes, INPUT_NAME, input_shape, OUTPUT_NAME, actor_shape)
        except onnx_wire.WireError as exc:
            raise ModelsError(f"{folder}: the actor files cannot be composed into one graph ({exc})") from None
        source = "composed"
    merged = _session(path, data, opts, providers)
    _check_io(path, merged, input_shape, merged_shape)
    diff = _check_merged(path, merged.run([OUTPUT_NAME], {INPUT_NAME: x})[0], np.stack(file_probs, axis=1))
    log.debug("%s: merged graph (%s) equals the actor files to %.1e on %d check grids; providers %s",
              folder, source, diff, len(grids), merged.get_providers())
    return OnnxActors(folder, manifest, merged, source, files, providers)
