"""World data model: frozen dataclasses, parsing and validation, planar geometry. No pybullet.

The file format (JSON, or YAML with the same keys; documented in docs/worlds.md):

    {"name": "wall", "start": [x, y, yaw], "goal": [x, y], "goal_tolerance": 0.5, "time_limit": 120.0,
     "obstacles": [{"type": "circle", "center": [x, y], "radius": r},
                   {"type": "box", "center": [x, y], "size": [sx, sy], "yaw": 0.0},
                   {"type": "polygon", "points": [[x, y], ...]}],
     "sensor": {"fov_deg": 120, "range_m": 0.8}, "vehicle": "jetracer"}

A ROS map_server map (YAML + PGM/PNG) is a world too: `load_map_world(yaml, start, goal)`.
Every error in a file raises `WorldError` (an `InputError`, so the CLI exits with status 2) whose
message names the file and the field, e.g. ``w.json: obstacles[2].radius: must be > 0, got -1``.
"""
import json
import logging
import math
import os
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from smartbsp.errors import InputError
from smartbsp.grid import MIN_RINGS, MIN_SECTORS
from smartbsp.validate import MAX_COORDINATE_M
from smartbsp.vehicle import VEHICLES as _VEHICLE_PARAMS

log = logging.getLogger(__name__)

VEHICLES = tuple(_VEHICLE_PARAMS)  # the names a world file may give
# Limits (docs/worlds.md, "Limits"): a file beyond them is refused at load, naming the field, so
# that loading, checking and running a world stay bounded in time and memory.
MAX_FILE_BYTES = 8 << 20  # a world file or map YAML
MAX_OBSTACLES = 2000
MAX_POLYGON_POINTS = 256  # the simple-polygon check is quadratic, ear clipping cubic, in the points
MAX_TIME_LIMIT_S = 86400.0
MAX_MAP_SIDE = 4000  # pixels per side of a map_server image
MAX_MAP_BOXES = 20000  # boxes after merging a map's occupied cells
Point = Tuple[float, float]


class WorldError(InputError):
    """A world file (or dict) is malformed. The message names the file and the field."""

    def __init__(self, source: str, field: str, problem: str):
        self.source, self.field, self.problem = source, field, problem
        super().__init__(f"{source}: {field}: {problem}")


# ---------------------------------------------------------------------------------------------
# Data model


@dataclass(frozen=True)
class Circle:
    center: Point
    radius: float

    def to_dict(self) -> Dict[str, Any]:
        return {"type": "circle", "center": list(self.center), "radius": self.radius}


@dataclass(frozen=True)
class Box:
    center: Point
    size: Point  # full extent along the box's own x and y
    yaw: float = 0.0

    def outline(self) -> np.ndarray:
        """Corners [4, 2], counter-clockwise."""
        hx, hy = self.size[0] / 2.0, self.size[1] / 2.0
        local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        rot = np.array([[c, -s], [s, c]])
        return local @ rot.T + np.asarray(self.center, dtype=np.float64)

    def to_dict(self) -> Dict[str, Any]:
        return {"type": "box", "center": list(self.center), "size": list(self.size), "yaw": self.yaw}


@dataclass(frozen=True)
class Polygon:
    points: Tuple[Point, ...]  # simple polygon, any orientation, convex or not

    def outline(self) -> np.ndarray:
        return np.asarray(self.points, dtype=np.float64)

    def to_dict(self) -> Dict[str, Any]:
        return {"type": "polygon", "points": [list(p) for p in self.points]}


Obstacle = Union[Circle, Box, Polygon]


@dataclass(frozen=True)
class SensorOverride:
    fov_deg: Optional[float] = None
    range_m: Optional[float] = None
    sectors: Optional[int] = None  # the planner's grid size (default the paper's 5 x 5)
    rings: Optional[int] = None

    def to_dict(self) -> Dict[str, Any]:
        return {k: v for k, v in (("fov_deg", self.fov_deg), ("range_m", self.range_m), ("sectors", self.sectors),
                                  ("rings", self.rings)) if v is not None}


@dataclass(frozen=True)
class World:
    name: str
    start: Tuple[float, float, float]  # x, y, yaw (rad)
    goal: Point
    goal_tolerance: float = 0.5
    time_limit: float = 120.0
    obstacles: Tuple[Obstacle, ...] = ()
    sensor: Optional[SensorOverride] = None
    vehicle: Optional[str] = None

    def to_dict(self) -> Dict[str, Any]:
        d = {"name": self.name, "start": list(self.start), "goal": list(self.goal),
             "goal_tolerance": self.goal_tolerance, "time_limit": self.time_limit,
             "obstacles": [o.to_dict() for o in self.obstacles]}
        if self.sensor is not None:
            d["sensor"] = self.sensor.to_dict()
        if self.vehicle is not None:
            d["vehicle"] = self.vehicle
        return d

    def bounds(self, margin: float = 0.0) -> Tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) around start, goal and every obstacle, plus `margin`."""
        pts = [np.asarray(self.start[:2]), np.asarray(self.goal)]
        for o in self.obstacles:
            if isinstance(o, Circle):
                c = np.asarray(o.center)
                pts += [c - o.radius, c + o.radius]
            else:
                pts += list(o.outline())
        arr = np.asarray(pts, dtype=np.float64)
        lo, hi = arr.min(axis=0) - margin, arr.max(axis=0) + margin
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


# ---------------------------------------------------------------------------------------------
# Parsing and validation


class _Fields:
    """Typed getters that raise WorldError naming the file and the field."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, field: str, problem: str):
        raise WorldError(self.source, field, problem)

    def number(self, value: Any, field: str, limit: float = MAX_COORDINATE_M) -> float:
        """A finite number with |value| <= `limit` (default: the coordinate limit)."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(field, f"expected a number, got {_describe(value)}")
        try:
            x = float(value)
        except OverflowError:
            x = math.inf
        if not math.isfinite(x):
            self.fail(field, f"expected a finite number, got {value!r}")
        if abs(x) > limit:
            self.fail(field, f"must be within +-{limit:g}, got {value!r}")
        return x

    def positive(self, value: Any, field: str, limit: float = MAX_COORDINATE_M) -> float:
        x = self.number(value, field, limit)
        if x <= 0.0:
            self.fail(field, f"must be > 0, got {value!r}")
        return x

    def vector(self, value: Any, field: str, n: int) -> Tuple[float, ...]:
        if not isinstance(value, (list, tuple)):
            self.fail(field, f"expected a list of {n} numbers, got {_describe(value)}")
        if len(value) != n:
            self.fail(field, f"expected {n} numbers, got {len(value)}")
        return tuple(self.number(v, f"{field}[{i}]") for i, v in enumerate(value))

    def mapping(self, value: Any, field: str) -> Dict[str, Any]:
        if not isinstance(value, dict):
            self.fail(field, f"expected an object, got {_describe(value)}")
        return value

    def require(self, d: Dict[str, Any], key: str, prefix: str = "") -> Any:
        if key not in d:
            self.fail(prefix + key, "missing required field")
        return d[key]


def _describe(value: Any) -> str:
    if value is None:
        return "null"
    return f"{type(value).__name__} {value!r}" if not isinstance(value, (dict, list)) else type(value).__name__


_TOP_KEYS = {"name", "start", "goal", "goal_tolerance", "time_limit", "obstacles", "sensor", "vehicle",
             "description"}


def world_from_dict(data: Any, source: str = "<world>") -> World:
    """Validate a parsed world file and build a World; `source` names the file in error messages."""
    f = _Fields(source)
    d = f.mapping(data, "(top level)")
    for key in sorted(set(d) - _TOP_KEYS):
        log.warning("%s: unknown field %r ignored", source, key)
    name = d.get("name", os.path.splitext(os.path.basename(source))[0])
    if not isinstance(name, str):
        f.fail("name", f"expected a string, got {_describe(name)}")
    start = f.vector(f.require(d, "start"), "start", 3)
    goal = f.vector(f.require(d, "goal"), "goal", 2)
    tol = f.positive(d.get("goal_tolerance", 0.5), "goal_tolerance")
    limit = f.positive(d.get("time_limit", 120.0), "time_limit", MAX_TIME_LIMIT_S)
    raw_obs = d.get("obstacles", [])
    if not isinstance(raw_obs, list):
        f.fail("obstacles", f"expected a list, got {_describe(raw_obs)}")
    if len(raw_obs) > MAX_OBSTACLES:
        f.fail("obstacles", f"{len(raw_obs)} obstacles; at most {MAX_OBSTACLES} (docs/worlds.md, Limits)")
    obstacles = tuple(_obstacle(f, o, f"obstacles[{i}]") for i, o in enumerate(raw_obs))
    sensor = None
    if d.get("sensor") is not None:
        s = f.mapping(d["sensor"], "sensor")
        for key in sorted(set(s) - {"fov_deg", "range_m", "sectors", "rings"}):
            f.fail("sensor." + key, "unknown field (expected fov_deg, range_m, sectors, rings)")
        fov = f.positive(s["fov_deg"], "sensor.fov_deg") if "fov_deg" in s else None
        if fov is not None and fov > 360.0:
            f.fail("sensor.fov_deg", "must be <= 360, got {!r}".format(s["fov_deg"]))
        rng = f.positive(s["range_m"], "sensor.range_m") if "range_m" in s else None
        size = {}
        for key, least in (("sectors", MIN_SECTORS), ("rings", MIN_RINGS)):
            value = s.get(key)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < least):
                f.fail("sensor." + key, f"expected an integer >= {least}, got {_describe(value)}")
            size[key] = value
        sensor = SensorOverride(fov_deg=fov, range_m=rng, **size)
    vehicle = d.get("vehicle")
    if vehicle is not None and vehicle not in VEHICLES:
        f.fail("vehicle", "expected one of {}, got {}".format("|".join(VEHICLES), _describe(vehicle)))
    world = World(name=name, start=start, goal=goal, goal_tolerance=tol, time_limit=limit,
                  obstacles=obstacles, sensor=sensor, vehicle=vehicle)
    check_start_and_goal(world, source)
    return world


def check_start_and_goal(world: World, source: str, what: str = "obstacles[{}]") -> None:
    """Refuse a world whose start or goal point lies inside an obstacle (it could only end in a
    collision at 0 s, or run to its time limit), naming the obstacle (`what`, formatted with its
    index)."""
    for field, point in (("start", world.start[:2]), ("goal", world.goal)):
        for i, o in enumerate(world.obstacles):
            if isinstance(o, Circle):
                inside = math.hypot(point[0] - o.center[0], point[1] - o.center[1]) <= o.radius
            else:
                inside = bool(points_in_polygon(np.asarray([point]), o.outline())[0])
            if inside:
                kind = type(o).__name__.lower()
                raise WorldError(source, field, f"[{point[0]:g}, {point[1]:g}] is inside {what.format(i)} ({kind})")


def _obstacle(f: _Fields, raw: Any, field: str) -> Obstacle:
    o = f.mapping(raw, field)
    kind = f.require(o, "type", field + ".")
    if kind == "circle":
        return Circle(center=f.vector(f.require(o, "center", field + "."), field + ".center", 2),
                      radius=f.positive(f.require(o, "radius", field + "."), field + ".radius"))
    if kind == "box":
        size = f.vector(f.require(o, "size", field + "."), field + ".size", 2)
        for i, v in enumerate(size):
            if v <= 0.0:
                f.fail(f"{field}.size[{i}]", f"must be > 0, got {v!r}")
        return Box(center=f.vector(f.require(o, "center", field + "."), field + ".center", 2), size=size,
                   yaw=f.number(o.get("yaw", 0.0), field + ".yaw"))
    if kind == "polygon":
        pts = f.require(o, "points", field + ".")
        if not isinstance(pts, list):
            f.fail(field + ".points", f"expected a list of [x, y], got {_describe(pts)}")
        if len(pts) < 3:
            f.fail(field + ".points", f"a polygon needs at least 3 points, got {len(pts)}")
        if len(pts) > MAX_POLYGON_POINTS:
            f.fail(field + ".points", f"{len(pts)} points; at most {MAX_POLYGON_POINTS} (docs/worlds.md, Limits)")
        points = tuple(f.vector(p, f"{field}.points[{i}]", 2) for i, p in enumerate(pts))
        arr = np.asarray(points)
        if abs(signed_area(arr)) < 1e-9:
            f.fail(field + ".points", "polygon has zero area")
        if not is_simple_polygon(arr):
            f.fail(field + ".points", "polygon edges cross each other (not a simple polygon)")
        return Polygon(points=points)
    f.fail(field + ".type", f"expected circle|box|polygon, got {_describe(kind)}")
    raise AssertionError("unreachable")


def read_text_file(source: str, limit: int = MAX_FILE_BYTES) -> str:
    """A text file a user gave: WorldError naming it if it cannot be read, is not a regular file,
    is larger than `limit` bytes, or is not UTF-8 text (binary)."""
    try:
        if not os.path.isfile(source):
            problem = "cannot read: " + ("not a regular file" if os.path.exists(source) else "no such file")
            raise WorldError(source, "(file)", problem)
        size = os.path.getsize(source)
        if size > limit:
            raise WorldError(source, "(file)", f"{size} bytes; at most {limit} (docs/worlds.md, Limits)")
        with open(source, "rb") as fh:
            data = fh.read(limit + 1)
    except OSError as exc:
        raise WorldError(source, "(file)", f"cannot read: {exc.strerror or exc}") from None
    if b"\0" in data:
        raise WorldError(source, "(file)", "binary data (a NUL byte), not a text file")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise WorldError(source, "(file)", f"not UTF-8 text (byte {exc.start})") from None


def parse_yaml(text: str, source: str) -> Any:
    """`yaml.safe_load` with every failure (syntax, nesting too deep) as a WorldError."""
    try:
        import yaml
    except ImportError as exc:  # pragma: no cover - pyyaml is in the twin extra
        raise WorldError(source, "(file)", "YAML files need pyyaml (pip install smartbsp[twin])") from exc
    # libyaml's loader, where built: 1000x faster on hostile input, and it refuses nesting deeper
    # than 1000 at once (the pure-Python one recurses for 12 s before its RecursionError)
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    try:
        return yaml.load(text, Loader=loader)  # noqa: S506 - a safe loader
    except yaml.YAMLError as exc:
        raise WorldError(source, "(file)", f"invalid YAML: {exc}") from None
    except RecursionError:
        raise WorldError(source, "(file)", "nested too deeply") from None


def load_world(path: Union[str, "os.PathLike[str]"]) -> World:
    """Read a world file (.json, or .yaml/.yml with the same keys)."""
    source = os.fspath(path)
    text = read_text_file(source)
    if source.lower().endswith((".yaml", ".yml")):
        data = parse_yaml(text, source)
    else:
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise WorldError(source, "(file)", f"invalid JSON: {exc}") from None
        except RecursionError:
            raise WorldError(source, "(file)", "nested too deeply") from None
    try:
        return world_from_dict(data, source)
    except RecursionError:  # a YAML alias cycle or a list nested inside a field
        raise WorldError(source, "(file)", "nested too deeply") from None


def save_world(world: World, path: Union[str, "os.PathLike[str]"]) -> None:
    with open(os.fspath(path), "w", encoding="utf-8") as fh:
        json.dump(world.to_dict(), fh, indent=1)
        fh.write("\n")


# ---------------------------------------------------------------------------------------------
# ROS map_server maps


def load_map_world(yaml_path: Union[str, "os.PathLike[str]"], start: Sequence[float], goal: Sequence[float],
                   goal_tolerance: float = 0.5, time_limit: float = 120.0, name: Optional[str] = None,
                   unknown_is_occupied: bool = False) -> World:
    """A ROS map_server map (YAML + PGM/PNG) as a World of axis-aligned boxes (merged occupied cells).

    Follows map_server's trinary interpretation: p = (255 - v) / 255 (or v / 255 with negate: 1);
    p > occupied_thresh is occupied, p < free_thresh free, anything else unknown (free unless
    `unknown_is_occupied`). Start (x, y, yaw) and goal (x, y) are in the map's world frame.
    """
    source = os.fspath(yaml_path)
    f = _Fields(source)
    start = f.vector(start, "start (--start)", 3)
    goal = f.vector(goal, "goal (--goal)", 2)
    goal_tolerance = f.positive(goal_tolerance, "goal tolerance (--goal-tolerance)")
    time_limit = f.positive(time_limit, "time limit (--time-limit)", MAX_TIME_LIMIT_S)
    meta = f.mapping(parse_yaml(read_text_file(source), source), "(top level)")
    image = f.require(meta, "image")
    if not isinstance(image, str):
        f.fail("image", f"expected a file name, got {_describe(image)}")
    res = f.positive(f.require(meta, "resolution"), "resolution")
    origin = f.vector(f.require(meta, "origin"), "origin", 3)
    negate = meta.get("negate", 0)
    if negate not in (0, 1, True, False):
        f.fail("negate", f"expected 0 or 1, got {_describe(negate)}")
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
    for r0, r1, c0, c1 in _merge_cells(occupied[::-1], image_path, source):  # row 0 flipped: y = origin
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


def _merge_cells(occ: np.ndarray, path: str = "<map>", source: str = "<map>") -> List[Tuple[int, int, int, int]]:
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


# ---------------------------------------------------------------------------------------------
# Planar geometry (numpy)


def signed_area(points: np.ndarray) -> float:
    """Shoelace area, > 0 for counter-clockwise."""
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _segments_cross(a0, a1, b0, b1) -> np.ndarray:
    """Proper or touching intersection of segment sets a [A,2]x2 and b [B,2]x2 -> bool [A, B]."""
    def orient(p, q, r):
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])

    A0, A1 = a0[:, None, :], a1[:, None, :]
    B0, B1 = b0[None, :, :], b1[None, :, :]
    d1, d2 = orient(A0, A1, B0), orient(A0, A1, B1)
    d3, d4 = orient(B0, B1, A0), orient(B0, B1, A1)
    return (d1 * d2 <= 0) & (d3 * d4 <= 0) & ~((d1 == 0) & (d2 == 0) & (d3 == 0) & (d4 == 0))


def is_simple_polygon(points: np.ndarray) -> bool:
    """No two non-adjacent edges intersect."""
    n = len(points)
    a0, a1 = points, np.roll(points, -1, axis=0)
    cross = _segments_cross(a0, a1, a0, a1)
    idx = np.arange(n)
    adjacent = (np.abs(idx[:, None] - idx[None, :]) <= 1) | (np.abs(idx[:, None] - idx[None, :]) == n - 1)
    return not bool(np.any(cross & ~adjacent))


def triangulate(points: Sequence[Sequence[float]]) -> List[Tuple[int, int, int]]:
    """Ear-clipping triangulation of a simple polygon (any orientation) -> index triples (CCW)."""
    pts = np.asarray(points, dtype=np.float64)
    idx = list(range(len(pts)))
    if signed_area(pts) < 0:
        idx.reverse()
    tris: List[Tuple[int, int, int]] = []

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    guard = 0
    while len(idx) > 3:
        guard += 1
        if guard > 10 * len(pts) ** 2:
            raise ValueError("ear clipping failed: polygon is not simple")
        n = len(idx)
        for k in range(n):
            i0, i1, i2 = idx[k - 1], idx[k], idx[(k + 1) % n]
            a, b, c = pts[i0], pts[i1], pts[i2]
            if cross(a, b, c) <= 1e-12:
                continue  # reflex or degenerate corner
            inside = False
            for j in idx:
                if j in (i0, i1, i2):
                    continue
                p = pts[j]
                if cross(a, b, p) >= 0 and cross(b, c, p) >= 0 and cross(c, a, p) >= 0:
                    inside = True
                    break
            if not inside:
                tris.append((i0, i1, i2))
                del idx[k]
                break
        else:
            raise ValueError("ear clipping found no ear: polygon is not simple")
    tris.append((idx[0], idx[1], idx[2]))
    return tris


def points_in_polygon(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd test, bool [N]."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    a, b = poly, np.roll(poly, -1, axis=0)
    px, py = p[:, 0:1], p[:, 1:2]
    straddle = (a[None, :, 1] > py) != (b[None, :, 1] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = a[None, :, 0] + (py - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / (b[None, :, 1] - a[None, :, 1])
    return (np.sum(straddle & (px < x_at), axis=1) % 2) == 1


def point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances [N, E] from points [N,2] to segments a[E,2]-b[E,2]."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)[:, None, :]
    ab = (b - a)[None, :, :]
    ap = p - a[None, :, :]
    denom = np.maximum(np.sum(ab * ab, axis=-1), 1e-18)
    t = np.clip(np.sum(ap * ab, axis=-1) / denom, 0.0, 1.0)
    d = ap - t[..., None] * ab
    return np.hypot(d[..., 0], d[..., 1])


class WorldGeometry:
    """Obstacle geometry of a World packed into arrays, for distances and clearance (no pybullet)."""

    def __init__(self, world: World):
        circles = [o for o in world.obstacles if isinstance(o, Circle)]
        self.circle_centers = np.array([c.center for c in circles], dtype=np.float64).reshape(-1, 2)
        self.circle_radii = np.array([c.radius for c in circles], dtype=np.float64)
        self.polygons = [o.outline() for o in world.obstacles if not isinstance(o, Circle)]
        if self.polygons:
            self.edge_a = np.concatenate(self.polygons)
            self.edge_b = np.concatenate([np.roll(p, -1, axis=0) for p in self.polygons])
        else:
            self.edge_a = self.edge_b = np.zeros((0, 2))

    def inside_any(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        out = np.zeros(len(p), dtype=bool)
        if len(self.circle_radii):
            d = np.hypot(*(p[:, None, :] - self.circle_centers[None]).transpose(2, 0, 1))
            out |= np.any(d <= self.circle_radii[None], axis=1)
        for poly in self.polygons:
            out |= points_in_polygon(p, poly)
        return out

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance [N] from each point to the nearest obstacle surface; 0 inside an obstacle."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        best = np.full(len(p), np.inf)
        if len(self.circle_radii):
            d = np.hypot(*(p[:, None, :] - self.circle_centers[None]).transpose(2, 0, 1)) - self.circle_radii[None]
            best = np.minimum(best, d.min(axis=1))
        if len(self.edge_a):
            best = np.minimum(best, point_segment_distance(p, self.edge_a, self.edge_b).min(axis=1))
        best[self.inside_any(p)] = 0.0
        return np.maximum(best, 0.0)

    def polygon_clearance(self, shape: np.ndarray) -> float:
        """Distance from a simple polygon (e.g. the car's footprint [4,2]) to the nearest obstacle;
        0 when they touch or overlap; inf in an empty world."""
        shape = np.asarray(shape, dtype=np.float64)
        sa, sb = shape, np.roll(shape, -1, axis=0)
        best = np.inf
        if len(self.circle_radii):
            d = point_segment_distance(self.circle_centers, sa, sb).min(axis=1) - self.circle_radii
            d[points_in_polygon(self.circle_centers, shape)] = 0.0
            best = min(best, float(np.maximum(d, 0.0).min()))
        if len(self.edge_a):
            if (np.any(_segments_cross(sa, sb, self.edge_a, self.edge_b))
                    or np.any(points_in_polygon(self.edge_a, shape))
                    or any(np.any(points_in_polygon(shape, poly)) for poly in self.polygons)):
                return 0.0
            d1 = point_segment_distance(shape, self.edge_a, self.edge_b).min()
            d2 = point_segment_distance(self.edge_a, sa, sb).min()
            best = min(best, float(d1), float(d2))
        return best


def footprint(pose: Sequence[float], length: float, width: float, center_x: float = 0.0) -> np.ndarray:
    """World corners [4, 2] (CCW) of a rectangular body whose centre is `center_x` ahead of the pose."""
    x, y, yaw = pose[0], pose[1], pose[2]
    hx, hy = length / 2.0, width / 2.0
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]]) + np.array([center_x, 0.0])
    c, s = math.cos(yaw), math.sin(yaw)
    return local @ np.array([[c, s], [-s, c]]) + np.array([x, y])


def free_path_exists(world: World, clearance_m: float, resolution_m: float = 0.05,
                     margin_m: float = 2.0) -> bool:
    """Whether start and goal are connected through cells at least `clearance_m` from any obstacle
    (an 8-connected grid flood fill over the world's bounds plus `margin_m`)."""
    xmin, ymin, xmax, ymax = world.bounds(margin_m)
    xs = np.arange(xmin, xmax + resolution_m, resolution_m)
    ys = np.arange(ymin, ymax + resolution_m, resolution_m)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    geom = WorldGeometry(world)
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    free = np.empty(len(pts), dtype=bool)
    for i in range(0, len(pts), 4096):  # bounded memory for big worlds
        free[i:i + 4096] = geom.distance(pts[i:i + 4096]) >= clearance_m
    return _start_and_goal_connected(free.reshape(gx.shape), world, (xmin, ymin), resolution_m)


def footprint_path_exists(world: World, clearance_m: float, resolution_m: float = 0.05,
                          margin_m: float = 1.0) -> bool:
    """Whether start and goal are connected on an occupancy grid of the world (cells whose centre
    lies inside an obstacle) inflated by `clearance_m`: free cells are at least clearance_m +
    resolution_m from every occupied cell centre (the extra cell keeps it conservative), found by
    a Euclidean distance transform and an 8-connected labelling. Much faster than
    `free_path_exists` on worlds of many obstacles; used by the generators of docs/worlds.md."""
    from scipy import ndimage

    xmin, ymin, xmax, ymax = world.bounds(margin_m)
    xs = np.arange(xmin, xmax + resolution_m, resolution_m)
    ys = np.arange(ymin, ymax + resolution_m, resolution_m)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    occupied = np.zeros(gx.shape, dtype=bool)
    for o in world.obstacles:  # each obstacle tests only the cells of its bounding box
        lo, hi = (np.asarray(o.center) - o.radius, np.asarray(o.center) + o.radius) if isinstance(o, Circle) \
            else (o.outline().min(axis=0), o.outline().max(axis=0))
        i0, j0 = np.maximum(np.floor((lo - (xmin, ymin)) / resolution_m).astype(int), 0)
        i1, j1 = np.minimum(np.ceil((hi - (xmin, ymin)) / resolution_m).astype(int) + 1, gx.shape)
        sub = np.stack([gx[i0:i1, j0:j1].ravel(), gy[i0:i1, j0:j1].ravel()], axis=1)
        if isinstance(o, Circle):
            inside = np.hypot(sub[:, 0] - o.center[0], sub[:, 1] - o.center[1]) <= o.radius
        else:
            inside = points_in_polygon(sub, o.outline())
        occupied[i0:i1, j0:j1] |= inside.reshape(i1 - i0, j1 - j0)
    free = ndimage.distance_transform_edt(~occupied, sampling=resolution_m) >= clearance_m + resolution_m
    return _start_and_goal_connected(free, world, (xmin, ymin), resolution_m)


def _start_and_goal_connected(free: np.ndarray, world: World, origin, resolution_m: float) -> bool:
    """Whether the world's start and goal lie in one 8-connected region of free grid cells."""
    from scipy import ndimage

    def cell(p):
        return (int(round((p[0] - origin[0]) / resolution_m)), int(round((p[1] - origin[1]) / resolution_m)))

    s, g = cell(world.start), cell(world.goal)
    if not free[s] or not free[g]:
        return False
    labels, _ = ndimage.label(free, structure=np.ones((3, 3), dtype=int))
    return bool(labels[s] == labels[g])
