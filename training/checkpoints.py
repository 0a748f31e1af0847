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
from smartbsp.grid import GridSpec

from .networks import ACTOR_VARIANTS, Actor

FORMAT = "smartbsp.checkpoints/1"
META = "checkpoint.json"
MAX_CHANNELS = 1024  # an actor's hidden width and depth beyond which checkpoint.json is refused
MAX_LAYERS = 64


def sha256_of(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def atomic_torch_save(obj, path) -> None:
    import io

    buf = io.BytesIO()
    torch.save(obj, buf)
    write_bytes_atomic(path, buf.getvalue())


def save_actors(folder, actors, meta: dict) -> Path:
    """Write the actors and checkpoint.json (with `meta` merged in) to `folder`."""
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
    """checkpoint.json of `folder`, checked: InputError naming the file and the field at fault."""
    path = Path(folder) / META
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{path}: not found (is {folder} a checkpoints folder from `smartbsp train`?)") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not valid JSON ({exc})") from None
    except RecursionError:
        raise InputError(f"{path}: not valid JSON (nested too deeply)") from None
    except OSError as exc:  # a folder of that name, no permission, ...
        raise InputError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if not isinstance(doc, dict):
        raise InputError(f"{path}: must hold a JSON object, found {type(doc).__name__}")
    if doc.get("format") != FORMAT:
        raise InputError(f"{path}: field 'format' is {doc.get('format')!r}, expected {FORMAT!r}")
    sectors = grid_spec(doc, path).sectors
    actors = doc.get("actors")
    listed = [a.get("target_sector") if isinstance(a, dict) else None for a in actors] \
        if isinstance(actors, list) else None
    if listed is None or not all(type(k) is int for k in listed) or sorted(listed) != list(range(sectors)):
        raise InputError(f"{path}: field 'actors' must list target sectors 0..{sectors - 1} once each "
                         f"(one per sector of its {sectors}-sector grid)")
    for entry in actors:
        rel = entry.get("path")
        where = f"{path}: actors[target_sector {entry['target_sector']}]"
        if not isinstance(rel, str) or not rel or Path(rel).is_absolute() or ".." in Path(rel).parts:
            raise InputError(f"{where}.path must be a file name inside the folder, got {rel!r}")
        if "sha256" in entry and not isinstance(entry["sha256"], str):
            raise InputError(f"{where}.sha256 must be a string, got {entry['sha256']!r}")
    if doc.get("variant", "paper") not in ACTOR_VARIANTS:
        raise InputError(f"{path}: field 'variant' must be one of {', '.join(ACTOR_VARIANTS)}, "
                         f"got {doc.get('variant')!r}")
    for key, default, lo, hi in (("channels", 20, 1, MAX_CHANNELS), ("layers", 2, 2, MAX_LAYERS)):
        value = doc.get(key, default)
        if type(value) is not int or not lo <= value <= hi:
            raise InputError(f"{path}: field {key!r} must be an integer in [{lo}, {hi}], got {value!r}")
    return doc


def grid_spec(meta: dict, where="checkpoint.json") -> GridSpec:
    """The grid geometry the actors of `meta` were trained for (a file written before the field
    existed: the paper's 100 deg / 3 m, 5 x 5, the only geometry training had then)."""
    grid = meta.get("grid") or GridSpec().to_dict()
    try:
        return GridSpec.from_dict(grid)
    except (AttributeError, KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{where}: field 'grid' is not a grid geometry ({exc})") from None


def load_actors(folder):
    """(actors sorted by target sector, meta) from a checkpoints folder; hashes are checked."""
    folder = Path(folder)
    meta = read_meta(folder)
    actors = []
    for entry in sorted(meta["actors"], key=lambda a: a["target_sector"]):
        path = folder / entry["path"]
        if not path.is_file():
            raise InputError(f"{path}: missing (listed in {folder / META})")
        if folder.resolve() not in path.resolve().parents:
            raise InputError(f"{path}: a link to {path.resolve()}, outside the checkpoints folder; "
                             "the files must be inside it")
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
    """probs_fn(grids [N,S,R] numpy) -> probs [N, S actors, S, R] numpy, for evaluation."""
    actors, meta = load_actors(folder)
    shape = grid_spec(meta).shape

    @torch.no_grad()
    def probs(grids: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(np.ascontiguousarray(grids, dtype=np.float32)).reshape((-1, 1) + shape)
        return torch.stack([a(x) for a in actors], dim=1).numpy()

    return probs
