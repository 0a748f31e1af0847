"""Checkpoint folders of trained actors: `actor_K.pt` state dicts plus `checkpoint.json`.

checkpoint.json: {"format": "smartbsp.checkpoints/1", "variant", "channels", "layers", "grid", "cost",
"actors": [{"target_sector": K, "path": "actor_K.pt", "sha256": ...}], ...extra keys (config,
versions, metrics)}. Files are written to a temporary name and renamed, so an interrupted run
never leaves half a file; loading uses `torch.load(weights_only=True)`.
"""
import hashlib
import json
from pathlib import Path

import numpy as np
import torch

from smartbsp.errors import InputError
from smartbsp.files import write_bytes_atomic
from smartbsp.grid import RINGS, SECTORS, GridSpec

from .networks import Actor

FORMAT = "smartbsp.checkpoints/1"
META = "checkpoint.json"


def sha256_of(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def atomic_torch_save(obj, path) -> None:
    import io

    buf = io.BytesIO()
    torch.save(obj, buf)
    write_bytes_atomic(path, buf.getvalue())


def save_actors(folder, actors, meta: dict) -> Path:
    """Write the five actors and checkpoint.json (with `meta` merged in) to `folder`."""
    folder = Path(folder)
    entries = []
    for k, actor in enumerate(actors):
        name = f"actor_{k}.pt"
        atomic_torch_save(actor.state_dict(), folder / name)
        entries.append({"target_sector": k, "path": name, "sha256": sha256_of(folder / name)})
    doc = dict(meta)
    doc.update({"format": FORMAT, "variant": actors[0].variant, "channels": actors[0].channels,
                "layers": actors[0].layers, "actors": entries})
    write_bytes_atomic(folder / META, (json.dumps(doc, indent=2) + "\n").encode())
    return folder


def read_meta(folder) -> dict:
    path = Path(folder) / META
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{path}: not found (is {folder} a checkpoints folder from `smartbsp train`?)") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc})") from None
    if doc.get("format") != FORMAT:
        raise InputError(f"{path}: field 'format' is {doc.get('format')!r}, expected {FORMAT!r}")
    actors = doc.get("actors")
    if not isinstance(actors, list) or sorted(a.get("target_sector") for a in actors) != list(range(SECTORS)):
        raise InputError(f"{path}: field 'actors' must list target sectors 0..{SECTORS - 1} once each")
    return doc


def grid_spec(meta: dict, where="checkpoint.json") -> GridSpec:
    """The grid geometry the actors of `meta` were trained for (a file written before the field
    existed: the paper's 100 deg / 3 m, the only geometry training had then)."""
    grid = meta.get("grid") or GridSpec().to_dict()
    try:
        spec = GridSpec.from_dict(grid)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{where}: field 'grid' is not a grid geometry ({exc})") from None
    if (int(grid.get("sectors", SECTORS)), int(grid.get("rings", RINGS))) != (SECTORS, RINGS):
        raise InputError(f"{where}: grid {grid} is not {SECTORS} sectors x {RINGS} rings")
    return spec


def load_actors(folder):
    """(actors sorted by target sector, meta) from a checkpoints folder; hashes are checked."""
    folder = Path(folder)
    meta = read_meta(folder)
    actors = []
    for entry in sorted(meta["actors"], key=lambda a: a["target_sector"]):
        path = folder / entry["path"]
        if not path.is_file():
            raise InputError(f"{path}: missing (listed in {folder / META})")
        if "sha256" in entry and sha256_of(path) != entry["sha256"]:
            raise InputError(f"{path}: sha256 does not match {folder / META}")
        actor = Actor(meta.get("variant", "paper"), int(meta.get("channels", 20)), int(meta.get("layers", 2)))
        try:
            actor.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
        except Exception as exc:  # a truncated or foreign file: name it
            raise InputError(f"{path}: not a loadable actor state dict ({exc})") from None
        actors.append(actor.eval())
    return actors, meta


def load_policy(folder):
    """probs_fn(grids [N,5,5] numpy) -> probs [N, 5 actors, 5, 5] numpy, for evaluation."""
    actors, _ = load_actors(folder)

    @torch.no_grad()
    def probs(grids: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(np.ascontiguousarray(grids, dtype=np.float32)).reshape(-1, 1, 5, 5)
        return torch.stack([a(x) for a in actors], dim=1).numpy()

    return probs
