"""Foxglove's well-known message schemas, as JSON Schema, for the run logs (deploy/runlog.py).

Foxglove recognizes a channel by its schema name (`foxglove.FrameTransforms`, ...) and, with the
JSON message encoding, reads the message as the published definition describes it. These schemas
are built here from the published field definitions (names, types, required fields, enum values);
docs/logs.md lists which topics use which. Only what the logs use is defined, with every field
the definitions require (a SceneEntity, for one, must carry all its primitive lists, even empty).
"""
import math
from typing import Any, Dict, List, Optional, Sequence

Schema = Dict[str, Any]

NUMBER = {"type": "number"}
STRING = {"type": "string"}
BOOLEAN = {"type": "boolean"}
UINT = {"type": "integer", "minimum": 0}


def object_schema(title: Optional[str], properties: Dict[str, Schema], required: Optional[Sequence[str]] = None,
            description: str = "") -> Schema:
    schema: Schema = {"type": "object", "properties": properties,
                      "required": list(properties if required is None else required)}
    if title is not None:
        schema["title"] = title
    if description:
        schema["description"] = description
    return schema


def array_schema(items: Schema) -> Schema:
    return {"type": "array", "items": items}


def _enum(title: str, names: Sequence[str]) -> Schema:
    return {"title": title, "oneOf": [{"title": name, "const": value} for value, name in enumerate(names)]}


def _components(title: str, names: str) -> Schema:
    return object_schema(title, {name: NUMBER for name in names})


# the JSON encoding writes time and duration as {sec, nsec}; neither field is required
TIME = {"type": "object", "title": "time",
        "properties": {"sec": UINT, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}}
DURATION = {"type": "object", "title": "duration",
            "properties": {"sec": {"type": "integer"},
                           "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}}
VECTOR3 = _components("foxglove.Vector3", "xyz")
POINT3 = _components("foxglove.Point3", "xyz")
QUATERNION = _components("foxglove.Quaternion", "xyzw")
COLOR = _components("foxglove.Color", "rgba")
POSE = object_schema("foxglove.Pose", {"position": VECTOR3, "orientation": QUATERNION})
KEY_VALUE_PAIR = object_schema("foxglove.KeyValuePair", {"key": STRING, "value": STRING})
NUMERIC_TYPE = _enum("foxglove.NumericType",
                     ("UNKNOWN", "UINT8", "INT8", "UINT16", "INT16", "UINT32", "INT32", "FLOAT32", "FLOAT64"))
FLOAT32, FLOAT64 = 7, 8
LINE_TYPE = _enum("foxglove.LineType", ("LINE_STRIP", "LINE_LOOP", "LINE_LIST"))
LINE_STRIP, LINE_LIST = 0, 2
PACKED_ELEMENT_FIELD = object_schema("foxglove.PackedElementField",
                                     {"name": STRING, "offset": UINT, "type": NUMERIC_TYPE})

FRAME_TRANSFORM = object_schema("foxglove.FrameTransform", {
    "timestamp": TIME, "parent_frame_id": STRING, "child_frame_id": STRING,
    "translation": VECTOR3, "rotation": QUATERNION}, description="The child frame's pose in the parent frame")
FRAME_TRANSFORMS = object_schema("foxglove.FrameTransforms", {"transforms": array_schema(FRAME_TRANSFORM)})

POINT_CLOUD = object_schema("foxglove.PointCloud", {
    "timestamp": TIME, "frame_id": STRING, "pose": POSE, "point_stride": UINT,
    "fields": array_schema(PACKED_ELEMENT_FIELD), "data": {"type": "string", "contentEncoding": "base64"}})

POSES_IN_FRAME = object_schema("foxglove.PosesInFrame",
                               {"timestamp": TIME, "frame_id": STRING, "poses": array_schema(POSE)})

_PRIMITIVES = {
    "arrows": object_schema("foxglove.ArrowPrimitive", {
        "pose": POSE, "shaft_length": NUMBER, "shaft_diameter": NUMBER, "head_length": NUMBER,
        "head_diameter": NUMBER, "color": COLOR}),
    "cubes": object_schema("foxglove.CubePrimitive", {"pose": POSE, "size": VECTOR3, "color": COLOR}),
    "spheres": object_schema("foxglove.SpherePrimitive", {"pose": POSE, "size": VECTOR3, "color": COLOR}),
    "cylinders": object_schema("foxglove.CylinderPrimitive", {
        "pose": POSE, "size": VECTOR3, "bottom_scale": NUMBER, "top_scale": NUMBER, "color": COLOR}),
    "lines": object_schema("foxglove.LinePrimitive", {
        "type": LINE_TYPE, "pose": POSE, "thickness": NUMBER, "scale_invariant": BOOLEAN,
        "points": array_schema(POINT3), "color": COLOR, "colors": array_schema(COLOR), "indices": array_schema(UINT)}),
    "triangles": object_schema("foxglove.TriangleListPrimitive", {
        "pose": POSE, "points": array_schema(POINT3), "color": COLOR, "colors": array_schema(COLOR),
        "indices": array_schema(UINT)}),
    "texts": object_schema("foxglove.TextPrimitive", {
        "pose": POSE, "billboard": BOOLEAN, "font_size": NUMBER, "scale_invariant": BOOLEAN, "color": COLOR,
        "text": STRING}),
    "models": object_schema("foxglove.ModelPrimitive", {
        "pose": POSE, "scale": VECTOR3, "color": COLOR, "override_color": BOOLEAN, "url": STRING,
        "media_type": STRING, "data": {"type": "string", "contentEncoding": "base64"}}),
}
SCENE_ENTITY = object_schema("foxglove.SceneEntity", dict({
    "timestamp": TIME, "frame_id": STRING, "id": STRING, "lifetime": DURATION, "frame_locked": BOOLEAN,
    "metadata": array_schema(KEY_VALUE_PAIR)}, **{name: array_schema(item) for name, item in _PRIMITIVES.items()}))
SCENE_ENTITY_DELETION = object_schema("foxglove.SceneEntityDeletion", {
    "timestamp": TIME, "type": _enum("foxglove.SceneEntityDeletionType", ("MATCHING_ID", "ALL")), "id": STRING})
SCENE_UPDATE = object_schema("foxglove.SceneUpdate", {
    "deletions": array_schema(SCENE_ENTITY_DELETION), "entities": array_schema(SCENE_ENTITY)})

WELL_KNOWN = {s["title"]: s for s in (FRAME_TRANSFORMS, POINT_CLOUD, POSES_IN_FRAME, SCENE_UPDATE)}


# -- messages -----------------------------------------------------------------------------------

def time_of(ns: int) -> Dict[str, int]:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def yaw_quaternion(yaw: float) -> Dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2.0), "w": math.cos(yaw / 2.0)}


def pose2d(x: float, y: float, yaw: float = 0.0, z: float = 0.0) -> Dict[str, Any]:
    return {"position": {"x": float(x), "y": float(y), "z": float(z)}, "orientation": yaw_quaternion(float(yaw))}


def color(r: float, g: float, b: float, a: float = 1.0) -> Dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def scene_entity(stamp_ns: int, frame_id: str, entity_id: str, frame_locked: bool = False,
                 **primitives: List[Dict[str, Any]]) -> Dict[str, Any]:
    """A SceneEntity that lives until replaced by one with the same id (lifetime zero)."""
    unknown = set(primitives) - set(_PRIMITIVES)
    if unknown:
        raise ValueError(f"not a SceneEntity primitive list: {sorted(unknown)}")
    entity = {"timestamp": time_of(stamp_ns), "frame_id": frame_id, "id": entity_id,
              "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": frame_locked, "metadata": []}
    entity.update({name: list(primitives.get(name, ())) for name in _PRIMITIVES})
    return entity


def line(points, rgba, thickness: float = 0.02, kind: int = LINE_STRIP, pose=None) -> Dict[str, Any]:
    """A LinePrimitive through xy points (z = 0), thickness in metres."""
    return {"type": kind, "pose": pose or pose2d(0.0, 0.0), "thickness": thickness, "scale_invariant": False,
            "points": [{"x": round(float(x), 4), "y": round(float(y), 4), "z": 0.0} for x, y in points],
            "color": rgba, "colors": [], "indices": []}
