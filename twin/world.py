"""World data model: frozen dataclasses, the world file's parsing and validation, its limits. No pybullet.

The file format (JSON, or YAML with the same keys; documented in docs/worlds.md):

    {"name": "wall", "start": [x, y, yaw], "goal": [x, y], "goal_tolerance": 0.5, "time_limit": 120.0,
     "obstacles": [{"type": "circle", "center": [x, y], "radius": r},
                   {"type": "box", "center": [x, y], "size": [sx, sy], "yaw": 0.0},
                   {"type": "polygon", "points": [[x, y], ...]}],
     "sensor": {"fov_deg": 120, "range_m": 0.8}, "vehicle": "jetracer"}

The other loaders build the same World: a ROS map_server map (YAML + PGM/PNG) in twin.map_server,
a Gazebo SDF world in twin.sdf. Geometry on a World (distances, clearance, solvability) is
twin.geometry's; the polygon algorithms it and the validation use are twin.polygon's.
Every error in a file raises `WorldError` (an `InputError`, so the CLI exits with status 2) whose
message names the file and the field, e.g. ``w.json: obstacles[2].radius: must be > 0, got -1``.
"""
import json
import logging
import math
import os
from dataclasses import dataclass
from typing import Any, Dict, Optional, Tuple, Union

import numpy as np

from smartbsp.errors import InputError
from smartbsp.grid import MIN_RINGS, MIN_SECTORS
from smartbsp.validate import MAX_COORDINATE_M
from smartbsp.vehicle import VEHICLES as _VEHICLE_PARAMS
from twin.polygon import is_simple_polygon, points_in_polygon, signed_area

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


class Fields:
    """Typed getters that raise WorldError naming the file and the field."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, field: str, problem: str):
        raise WorldError(self.source, field, problem)

    def number(self, value: Any, field: str, limit: float = MAX_COORDINATE_M) -> float:
        """A finite number with |value| <= `limit` (default: the coordinate limit)."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(field, f"expected a number, got {describe(value)}")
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
            self.fail(field, f"expected a list of {n} numbers, got {describe(value)}")
        if len(value) != n:
            self.fail(field, f"expected {n} numbers, got {len(value)}")
        return tuple(self.number(v, f"{field}[{i}]") for i, v in enumerate(value))

    def mapping(self, value: Any, field: str) -> Dict[str, Any]:
        if not isinstance(value, dict):
            self.fail(field, f"expected an object, got {describe(value)}")
        return value

    def require(self, d: Dict[str, Any], key: str, prefix: str = "") -> Any:
        if key not in d:
            self.fail(prefix + key, "missing required field")
        return d[key]


def describe(value: Any) -> str:
    if value is None:
        return "null"
    return f"{type(value).__name__} {value!r}" if not isinstance(value, (dict, list)) else type(value).__name__


_TOP_KEYS = {"name", "start", "goal", "goal_tolerance", "time_limit", "obstacles", "sensor", "vehicle",
             "description"}


def world_from_dict(data: Any, source: str = "<world>") -> World:
    """Validate a parsed world file and build a World; `source` names the file in error messages."""
    f = Fields(source)
    d = f.mapping(data, "(top level)")
    for key in sorted(set(d) - _TOP_KEYS):
        log.warning("%s: unknown field %r ignored", source, key)
    name = d.get("name", os.path.splitext(os.path.basename(source))[0])
    if not isinstance(name, str):
        f.fail("name", f"expected a string, got {describe(name)}")
    start = f.vector(f.require(d, "start"), "start", 3)
    goal = f.vector(f.require(d, "goal"), "goal", 2)
    tol = f.positive(d.get("goal_tolerance", 0.5), "goal_tolerance")
    limit = f.positive(d.get("time_limit", 120.0), "time_limit", MAX_TIME_LIMIT_S)
    raw_obs = d.get("obstacles", [])
    if not isinstance(raw_obs, list):
        f.fail("obstacles", f"expected a list, got {describe(raw_obs)}")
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
                f.fail("sensor." + key, f"expected an integer >= {least}, got {describe(value)}")
            size[key] = value
        sensor = SensorOverride(fov_deg=fov, range_m=rng, **size)
    vehicle = d.get("vehicle")
    if vehicle is not None and vehicle not in VEHICLES:
        f.fail("vehicle", "expected one of {}, got {}".format("|".join(VEHICLES), describe(vehicle)))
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


def _obstacle(f: Fields, raw: Any, field: str) -> Obstacle:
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
            f.fail(field + ".points", f"expected a list of [x, y], got {describe(pts)}")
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
    f.fail(field + ".type", f"expected circle|box|polygon, got {describe(kind)}")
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
