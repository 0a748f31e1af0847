"""ROS map_server maps (YAML + PGM/PNG) as twin Worlds of boxes (merged occupied cells). No pybullet.

    world = load_map_world("map.yaml", start=(0.5, 0.5, 0.0), goal=(4.0, 2.0))

Errors raise twin.world.WorldError naming the file and the field, as for world files; the map
limits (MAX_MAP_SIDE, MAX_MAP_BOXES) are twin.world's, with the others (docs/worlds.md, "Limits").
"""
import logging
import math
import os
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from smartbsp.validate import MAX_COORDINATE_M
from twin.world import (
    MAX_MAP_BOXES,
    MAX_MAP_SIDE,
    MAX_TIME_LIMIT_S,
    Box,
    Fields,
    World,
    WorldError,
    check_start_and_goal,
    describe,
    parse_yaml,
    read_text_file,
)

log = logging.getLogger(__name__)


def load_map_world(yaml_path: Union[str, "os.PathLike[str]"], start: Sequence[float], goal: Sequence[float],
                   goal_tolerance: float = 0.5, time_limit: float = 120.0, name: Optional[str] = None,
                   unknown_is_occupied: bool = False) -> World:
    """A ROS map_server map (YAML + PGM/PNG) as a World of axis-aligned boxes (merged occupied cells).

    Follows map_server's trinary interpretation: p = (255 - v) / 255 (or v / 255 with negate: 1);
    p > occupied_thresh is occupied, p < free_thresh free, anything else unknown (free unless
    `unknown_is_occupied`). Start (x, y, yaw) and goal (x, y) are in the map's world frame.
    """
    source = os.fspath(yaml_path)
    f = Fields(source)
    start = f.vector(start, "start (--start)", 3)
    goal = f.vector(goal, "goal (--goal)", 2)
    goal_tolerance = f.positive(goal_tolerance, "goal tolerance (--goal-tolerance)")
    time_limit = f.positive(time_limit, "time limit (--time-limit)", MAX_TIME_LIMIT_S)
    meta = f.mapping(parse_yaml(read_text_file(source), source), "(top level)")
    image = f.require(meta, "image")
    if not isinstance(image, str):
        f.fail("image", f"expected a file name, got {describe(image)}")
    res = f.positive(f.require(meta, "resolution"), "resolution")
    origin = f.vector(f.require(meta, "origin"), "origin", 3)
    negate = meta.get("negate", 0)
    if negate not in (0, 1, True, False):
        f.fail("negate", f"expected 0 or 1, got {describe(negate)}")
    occ_t = f.number(meta.get("occupied_thresh", 0.65), "occupied_thresh", 1.0)
    free_t = f.number(meta.get("free_thresh", 0.196), "free_thresh", 1.0)
    if not 0.0 <= free_t <= occ_t:
        f.fail("free_thresh", f"must be in [0, occupied_thresh {occ_t:g}], got {free_t:g}")
    image_path = image if os.path.isabs(image) else os.path.join(os.path.dirname(source), image)
    pixels = _read_gray_image(image_path, source)
    rows, cols = pixels.shape
    if max(rows, cols) * res > 2 * MAX_COORDINATE_M:
        f.fail("resolution", f"{cols} x {rows} pixels of {res:g} m exceed the +-{MAX_COORDINATE_M:g} m world "
                             "(docs/worlds.md, Limits)")
    p = pixels / 255.0 if negate else (255.0 - pixels) / 255.0
    occupied = p > occ_t
    if unknown_is_occupied:
        occupied |= p >= free_t
    boxes = []
    c, s = math.cos(origin[2]), math.sin(origin[2])
    height = occupied.shape[0]
    for r0, r1, c0, c1 in merge_cells(occupied[::-1], image_path, source):  # row 0 flipped: y = origin
        lx, ly = (c0 + c1) / 2.0 * res, (r0 + r1) / 2.0 * res
        boxes.append(Box(center=(origin[0] + c * lx - s * ly, origin[1] + s * lx + c * ly),
                         size=((c1 - c0) * res, (r1 - r0) * res), yaw=origin[2]))
    log.debug("%s: %d occupied cells of %d rows merged into %d boxes", source, int(occupied.sum()), height,
              len(boxes))
    w = World(name=name or os.path.splitext(os.path.basename(source))[0], start=start, goal=goal,
              goal_tolerance=goal_tolerance, time_limit=time_limit, obstacles=tuple(boxes))
    check_start_and_goal(w, source, "an occupied map cell (box {})")
    return w


def _read_gray_image(path: str, source: str) -> np.ndarray:
    """8-bit grey image [rows, cols] as float; PGM (P2/P5) natively, anything else via Pillow."""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise WorldError(source, "image", f"cannot read {path}: {exc.strerror}") from exc
    if data[:2] in (b"P5", b"P2"):
        return _parse_pgm(data, path, source)
    try:
        import io

        from PIL import Image
    except ImportError as exc:  # pragma: no cover
        raise WorldError(source, "image", "non-PGM maps need Pillow (pip install smartbsp[twin])") from exc
    try:
        img = Image.open(io.BytesIO(data))
        _check_map_size(img.size[0], img.size[1], path, source)
        if img.mode in ("RGBA", "LA"):
            img = img.convert("LA").getchannel(0)
        return np.asarray(img.convert("L"), dtype=np.float64)
    except WorldError:
        raise
    except Exception as exc:  # Pillow raises many types for bad files
        raise WorldError(source, "image", f"cannot decode {path}: {exc}") from None


def _parse_pgm(data: bytes, path: str, source: str) -> np.ndarray:
    tokens: List[bytes] = []
    pos = 2
    while len(tokens) < 3:
        while pos < len(data) and data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b"#":
            while pos < len(data) and data[pos:pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < len(data) and not data[pos:pos + 1].isspace():
            pos += 1
        if start == pos:
            raise WorldError(source, "image", f"truncated PGM header in {path}")
        tokens.append(data[start:pos])
    try:
        width, height, maxval = (int(t) for t in tokens)
    except ValueError:
        raise WorldError(source, "image", f"bad PGM header in {path}: {b' '.join(tokens)!r}") from None
    if not 1 <= maxval <= 65535:
        raise WorldError(source, "image", f"PGM {path}: maxval must be in 1-65535, got {maxval}")
    _check_map_size(width, height, path, source)
    if data[:2] == b"P5":
        pos += 1  # the single whitespace after maxval
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
        n = width * height
        arr = np.frombuffer(data, dtype=dtype, count=n, offset=pos) if len(data) - pos >= n * dtype.itemsize \
            else None
    else:
        values = data[pos:].split()
        arr = None
        if len(values) >= width * height:
            try:
                arr = np.array([int(v) for v in values[: width * height]])
            except ValueError:
                bad = next(v for v in values[: width * height] if not v.isdigit())
                raise WorldError(source, "image", f"PGM {path}: pixel {bad!r} is not a non-negative integer") from None
    if arr is None:
        raise WorldError(source, "image", f"PGM {path} has fewer pixels than {width}x{height}")
    if arr.max() > maxval:
        raise WorldError(source, "image", f"PGM {path}: pixel {int(arr.max())} above maxval {maxval}")
    return arr.reshape(height, width).astype(np.float64) * (255.0 / maxval)


def _check_map_size(width: int, height: int, path: str, source: str) -> None:
    if not (1 <= width <= MAX_MAP_SIDE and 1 <= height <= MAX_MAP_SIDE):
        raise WorldError(source, "image", f"{path}: {width} x {height} pixels; each side must be 1 to "
                                          f"{MAX_MAP_SIDE} (docs/worlds.md, Limits)")


def merge_cells(occ: np.ndarray, path: str = "<map>", source: str = "<map>") -> List[Tuple[int, int, int, int]]:
    """Cover occupied cells by rectangles (row0, row1, col0, col1), half-open: runs per row, then
    runs with the same columns in consecutive rows are stacked. Stops with a WorldError once more
    than MAX_MAP_BOXES are needed (a checkerboard would need one per cell)."""
    rects: List[Tuple[int, int, int, int]] = []
    open_runs: Dict[Tuple[int, int], int] = {}  # (c0, c1) -> first row
    for r in range(occ.shape[0] + 1):
        runs = set()
        if r < occ.shape[0]:
            row = np.concatenate([[False], occ[r], [False]]).astype(np.int8)
            edges = np.flatnonzero(np.diff(row))
            runs = {(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])}
        for key in list(open_runs):
            if key not in runs:
                rects.append((open_runs.pop(key), r, key[0], key[1]))
        for key in runs:
            open_runs.setdefault(key, r)
        if len(rects) + len(open_runs) > MAX_MAP_BOXES:
            raise WorldError(source, "image", f"{path}: the occupied cells need more than {MAX_MAP_BOXES} boxes "
                                              "(docs/worlds.md, Limits)")
    return rects
