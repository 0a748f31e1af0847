"""Gazebo SDF worlds (`.world` / `.sdf`, SDF 1.4-1.9) as twin Worlds. No pybullet.

    world = load_sdf_world("world_0.world", start=(-2.25, 3.0, 1.57), goal=(-2.25, 13.0))

What is read: every `<model>` of the `<world>` (nested models too), its links and their
`<collision>` shapes. Poses are composed model -> (nested model ->) link -> collision as full 3-D
transforms (SDF's `x y z roll pitch yaw`, or `rotation_format="quat_xyzw"`, `degrees="true"`);
the obstacle is the shape's footprint on the ground, extruded by the twin like any other:

- `cylinder` (axis vertical) and `sphere` -> a circle; `box` -> a box (x, y, yaw). A box may be
  turned by any multiple of 90 deg in roll or pitch (it is still upright: the sides are permuted);
  any other roll or pitch would tilt the obstacle and is an error, as is a lying cylinder.
- skipped: `<plane>` collisions (the ground), lights, models with no collision.
- refused (WorldError naming the file and the model, CLI exit 2): `<include>`, `mesh`,
  `heightmap`, `polyline` or any other geometry, `<actor>`, `<population>`, models that are not
  `<static>`, poses relative to another frame. `skip_unsupported=True` skips such a model with a
  warning instead.
- a saved world's `<state>` (what Gazebo applies on load) overrides the poses of the models it lists.

Start, goal, tolerance and time limit are not part of an SDF world: the caller gives them (the
command line's --start/--goal, as for map_server maps). See docs/worlds.md.
"""
import logging
import math
import os
import xml.etree.ElementTree as ET
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from twin.world import Box, Circle, Obstacle, World, WorldError

log = logging.getLogger(__name__)

SDF_SUFFIXES = (".world", ".sdf")
_UPRIGHT_TOL = 1e-6  # |cos| of a tilt below this is "not tilted" (poses are printed to 6 digits)
_UNSUPPORTED_GEOMETRY_HINT = "supported: box, cylinder, sphere (and plane, skipped as ground)"


def is_sdf_path(path: str) -> bool:
    return path.lower().endswith(SDF_SUFFIXES)


class _Unsupported(Exception):
    """A model the twin cannot represent; refused, or skipped under skip_unsupported."""


def _pose_matrix(elem: Optional[ET.Element], where: str) -> np.ndarray:
    """4x4 transform of an SDF <pose> element (identity when absent)."""
    t = np.eye(4)
    if elem is None or not (elem.text or "").strip():
        return t
    relative = elem.get("relative_to") or elem.get("frame") or ""
    if relative:
        raise _Unsupported(f"{where}: pose relative_to/frame {relative!r} (only the parent frame is supported)")
    try:
        v = [float(x) for x in elem.text.split()]
    except ValueError:
        raise _Unsupported(f"{where}: pose {elem.text.strip()!r} is not numbers") from None
    fmt = elem.get("rotation_format", "euler_rpy")
    if fmt == "quat_xyzw":
        if len(v) != 7:
            raise _Unsupported(f"{where}: quat_xyzw pose needs 7 numbers, got {len(v)}")
        qx, qy, qz, qw = v[3:]
        n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        if n == 0:
            raise _Unsupported(f"{where}: zero quaternion")
        qx, qy, qz, qw = qx / n, qy / n, qz / n, qw / n
        rot = np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                        [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                        [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)]])
    else:
        if len(v) != 6:
            raise _Unsupported(f"{where}: pose needs 6 numbers (x y z roll pitch yaw), got {len(v)}")
        r, p, y = v[3:]
        if elem.get("degrees", "false").strip().lower() in ("true", "1"):
            r, p, y = (math.radians(a) for a in (r, p, y))
        # SDF's extrinsic roll (x), pitch (y), yaw (z): R = Rz(yaw) Ry(pitch) Rx(roll)
        cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
        rot = np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                        [-sp, cp * sr, cp * cr]])
    t[:3, :3] = rot
    t[:3, 3] = v[:3]
    return t


def _number(elem: Optional[ET.Element], tag: str, where: str) -> float:
    child = elem.find(tag) if elem is not None else None
    try:
        value = float(child.text)
    except (AttributeError, TypeError, ValueError):
        raise _Unsupported(f"{where}: <{tag}> missing or not a number") from None
    if not value > 0 or not math.isfinite(value):
        raise _Unsupported(f"{where}: <{tag}> must be > 0, got {child.text.strip()!r}")
    return value


def _shape(geometry: ET.Element, t: np.ndarray, where: str) -> Optional[Obstacle]:
    """The ground footprint of one collision geometry under world transform `t` (None: ground plane)."""
    kinds = [g for g in geometry if isinstance(g.tag, str) and g.tag != "empty"]
    if not kinds:
        return None
    g = kinds[0]
    rot, centre = t[:3, :3], (round(float(t[0, 3]), 6), round(float(t[1, 3]), 6))
    if g.tag == "plane":
        return None
    if g.tag == "sphere":
        return Circle(center=centre, radius=_number(g, "radius", where))
    if g.tag == "cylinder":
        if abs(abs(rot[2, 2]) - 1.0) > _UPRIGHT_TOL:
            raise _Unsupported(f"{where}: cylinder tilted by {_tilt_deg(rot[:, 2]):.3g} deg from vertical "
                               "(roll/pitch); the twin's obstacles stand upright")
        return Circle(center=centre, radius=_number(g, "radius", where))
    if g.tag == "box":
        size_text = (g.findtext("size") or "").split()
        try:
            size = [float(s) for s in size_text]
        except ValueError:
            size = []
        if len(size) != 3 or not all(s > 0 and math.isfinite(s) for s in size):
            raise _Unsupported(f"{where}: box <size> needs 3 numbers > 0, got {' '.join(size_text)!r}")
        # the local axis that points up (must be one of the three), the other two lie on the ground
        up = int(np.argmax(np.abs(rot[2])))
        if abs(abs(rot[2, up]) - 1.0) > _UPRIGHT_TOL:
            raise _Unsupported(f"{where}: box tilted by {_tilt_deg(rot[:, up]):.3g} deg from upright "
                               "(roll/pitch); the twin's obstacles stand upright")
        a, b = [i for i in range(3) if i != up]
        yaw = math.atan2(rot[1, a], rot[0, a])  # direction of local axis a on the ground
        return Box(center=centre, size=(size[a], size[b]), yaw=round(yaw, 9))
    raise _Unsupported(f"{where}: <{g.tag}> geometry ({_UNSUPPORTED_GEOMETRY_HINT})")


def _tilt_deg(axis: np.ndarray) -> float:
    return math.degrees(math.acos(min(1.0, abs(float(axis[2])))))


def _is_true(text: Optional[str]) -> bool:
    return (text or "").strip().lower() in ("1", "true")


def _model_obstacles(model: ET.Element, parent: np.ndarray, name: str, parent_static: bool,
                     state_poses: Dict[str, ET.Element]) -> List[Obstacle]:
    """Obstacles of one model (and its nested models); raises _Unsupported naming the model."""
    static = parent_static or _is_true(model.findtext("static"))
    pose = state_poses.get(name, model.find("pose"))
    t = parent @ _pose_matrix(pose, f"model {name!r}")
    if model.find("include") is not None:
        uri = model.find("include").findtext("uri", "").strip()
        raise _Unsupported(f"model {name!r}: <include> {uri!r} (included models are not resolved)")
    out: List[Obstacle] = []
    for link in model.findall("link"):
        lname = f"{name}::{link.get('name', '')}"
        collisions = link.findall("collision")
        if not collisions:
            continue
        tl = t @ _pose_matrix(link.find("pose"), f"link {lname!r}")
        shapes = []
        for col in collisions:
            cname = f"{lname}::{col.get('name', '')}"
            geometry = col.find("geometry")
            if geometry is None:
                raise _Unsupported(f"collision {cname!r}: no <geometry>")
            shapes.append((cname, geometry, tl @ _pose_matrix(col.find("pose"), f"collision {cname!r}")))
        solid = [s for s in shapes if s[1].find("plane") is None]
        if solid and not static:
            raise _Unsupported(f"model {name!r}: not <static> (a moving obstacle cannot be a fixed world)")
        out += [o for o in (_shape(g, tc, f"collision {c!r}") for c, g, tc in solid) if o is not None]
    for nested in model.findall("model"):
        out += _model_obstacles(nested, t, f"{name}::{nested.get('name', '')}", static, state_poses)
    return out


def load_sdf_world(path: Union[str, "os.PathLike[str]"], start: Sequence[float], goal: Sequence[float],
                   goal_tolerance: float = 0.5, time_limit: float = 120.0, name: Optional[str] = None,
                   skip_unsupported: bool = False) -> World:
    """A Gazebo SDF world file as a World of circles and boxes; start (x, y, yaw) and goal (x, y)
    from the caller. WorldError (naming the file and the model) for anything it cannot represent,
    unless `skip_unsupported`, which skips that model with a warning."""
    source = os.fspath(path)
    try:
        root = ET.parse(source).getroot()
    except OSError as exc:
        raise WorldError(source, "(file)", f"cannot read: {exc.strerror}") from exc
    except ET.ParseError as exc:
        raise WorldError(source, "(file)", f"invalid XML: {exc}") from exc
    if root.tag != "sdf":
        raise WorldError(source, "(top level)", f"expected an <sdf> root element, got <{root.tag}>")
    world_elem = root.find("world")
    if world_elem is None:
        raise WorldError(source, "<sdf>", "no <world> element (a model-only SDF file is not a world)")
    if len(start) != 3 or len(goal) != 2:
        raise WorldError(source, "start/goal", "start needs x, y, yaw and goal x, y")
    state_poses: Dict[str, ET.Element] = {}
    for state in world_elem.findall("state"):
        for m in state.findall("model"):
            if m.find("pose") is not None:
                state_poses[m.get("name", "")] = m.find("pose")
    obstacles: List[Obstacle] = []
    skipped: List[str] = []
    candidates: List[Tuple[str, ET.Element]] = [(m.get("name", "?"), m) for m in world_elem.findall("model")]
    for tag in ("include", "actor", "population"):
        candidates += [(e.get("name") or e.findtext("name") or e.findtext("uri") or tag, e)
                       for e in world_elem.findall(tag)]
    for model_name, elem in candidates:
        try:
            if elem.tag != "model":
                raise _Unsupported(f"<{elem.tag}> {model_name!r} is not supported (only static models)")
            obstacles += _model_obstacles(elem, np.eye(4), model_name, False, state_poses)
        except _Unsupported as exc:
            if not skip_unsupported:
                raise WorldError(source, f"model {model_name!r}",
                                 f"{exc} (--skip-unsupported skips such models)") from None
            log.warning("%s: skipped model %r: %s", source, model_name, exc)
            skipped.append(model_name)
    log.debug("%s: %d obstacles from %d models (%d skipped)", source, len(obstacles), len(candidates), len(skipped))
    return World(name=name or os.path.splitext(os.path.basename(source))[0],
                 start=tuple(float(v) for v in start), goal=tuple(float(v) for v in goal),
                 goal_tolerance=float(goal_tolerance), time_limit=float(time_limit), obstacles=tuple(obstacles))
