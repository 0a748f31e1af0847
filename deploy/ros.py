"""ROS 1 plumbing shared by the planner node (`smartbsp ros`, deploy/ros_node.py) and the twin's
ROS simulator (`smartbsp twin ros`): finding rospy, the node's parameters, and the conversions
between ROS messages and the runtime's numbers. Everything here but `import_rospy` runs without ROS.

rospy comes from the ROS installation, not from pip: on a Jetson from /opt/ros/noetic (source its
setup.bash, as docker/jetson-ros.Dockerfile does), on Debian from its python3-rospy package in
/usr/lib/python3/dist-packages, which `import_rospy` appends to sys.path (after the virtualenv's own
packages, so numpy and onnxruntime stay the venv's) when the interpreter is the same Python version.
"""
import argparse
import glob
import math
import os
import sys
import sysconfig
from typing import Any, Callable, Dict, Optional, Sequence, Tuple

import numpy as np

from smartbsp.errors import InputError

DEBIAN_ROS_PATH = "/usr/lib/python3/dist-packages"
ROS_APT_PACKAGES = ("ros-core python3-rospy python3-rostopic python3-tf2-ros python3-sensor-msgs python3-nav-msgs "
                    "python3-geometry-msgs python3-visualization-msgs python3-diagnostic-msgs python3-rosgraph-msgs "
                    "python3-tf2-msgs")


def _debian_ros_matches(path: str = DEBIAN_ROS_PATH) -> bool:
    """Debian's rospy is there, and its compiled parts (tf2) were built for this Python version."""
    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    return os.path.isdir(os.path.join(path, "rospy")) and bool(glob.glob(os.path.join(path, "tf2_py", "*" + suffix)))


def import_rospy():
    """rospy, from the interpreter's own path or else from Debian's packages; InputError saying how
    to install ROS when neither has it."""
    try:
        import rospy
    except ImportError:
        if DEBIAN_ROS_PATH not in sys.path and _debian_ros_matches():
            sys.path.append(DEBIAN_ROS_PATH)
        try:
            import rospy
        except ImportError as exc:
            raise InputError(f"ROS 1 (rospy) is not installed for this Python {sys.version.split()[0]} ({exc}): "
                             f"on Debian `apt-get install {ROS_APT_PACKAGES}`; on the Jetson run "
                             "docker/jetson-ros.Dockerfile, or source /opt/ros/noetic/setup.bash") from None
    return rospy


def log_to_rosout() -> None:
    """After rospy.init_node (which gives the root logger a file handler only): the project's
    loggers also go where rospy.loginfo goes, the console and the /rosout topic."""
    import logging

    for name in ("smartbsp", "deploy", "twin"):
        ours = logging.getLogger(name)
        for handler in logging.getLogger("rosout").handlers:
            if handler not in ours.handlers:
                ours.addHandler(handler)


def ros_available() -> bool:
    """Whether `import_rospy` would find rospy and tf2_ros (without connecting to a master)."""
    try:
        import_rospy()
        import tf2_ros  # noqa: F401
    except (InputError, ImportError):
        return False
    return True


# ---------------------------------------------------------------------------------------------
# Parameters: the `smartbsp drive` flags that make sense without a bridge and a LiDAR port, under
# their argparse names and defaults (so the two commands cannot drift apart), plus the node's own.

DRIVE_FLAGS_NOT_PARAMETERS = ("help", "bridge", "lidar", "lidar_mount", "lidar_reconnect_timeout", "board_calibration")
NODE_PARAMETERS = {  # name: (default, type, help)
    "control_hz": (50.0, float, "control ticks per second (ROS time)"),
    "odom_timeout": (0.5, float, "seconds without odometry (ROS or wall time) that stop the car"),
    "scan_timeout": (0.5, float, "seconds without a scan (ROS or wall time) that stop the car"),
    "base_frame": ("", str, "the body frame scans are brought into (default: the odometry's child frame)"),
}


def drive_flags() -> Dict[str, argparse.Action]:
    """The `smartbsp drive` argparse actions that are also ROS parameters, by name."""
    from .cmd_drive import add_arguments

    parser = argparse.ArgumentParser(add_help=False)
    add_arguments(parser)
    return {a.dest: a for a in parser._actions if a.dest not in DRIVE_FLAGS_NOT_PARAMETERS}


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"parameter ~{name}: expected a number, got {value!r}")
    return float(value)


def _flag_value(name: str, action: argparse.Action, value: Any) -> Any:
    """A parameter's value checked as the CLI checks its flag (the action's type and choices)."""
    if isinstance(action.default, bool):  # a switch (--no-log): a boolean parameter
        if not isinstance(value, bool):
            raise InputError(f"parameter ~{name}: expected true or false, got {value!r}")
        return value
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise InputError(f"parameter ~{name}: expected a {'string' if action.type is None else 'number'}, "
                         f"got {value!r}")
    if action.type is not None:
        try:
            value = action.type(str(value))
        except (argparse.ArgumentTypeError, ValueError) as exc:
            raise InputError(f"parameter ~{name}: {exc}") from None
    elif not isinstance(value, str):
        raise InputError(f"parameter ~{name}: expected a string, got {value!r}")
    if action.choices is not None and value not in action.choices:
        raise InputError(f"parameter ~{name}: expected one of {', '.join(action.choices)}, got {value!r}")
    return value


def read_parameters(get: Callable[[str, Any], Any]) -> argparse.Namespace:
    """The node's settings from `get(name, default)` (rospy.get_param on "~name"), each checked as
    `smartbsp drive` checks its flag; InputError names the parameter at fault. `goal` is None or (x, y)."""
    values = {}
    for name, action in drive_flags().items():
        value = get(name, action.default)
        if name == "goal":
            if value is not None:
                if isinstance(value, str) or not isinstance(value, Sequence) or len(value) != 2:
                    raise InputError(f"parameter ~goal: expected [x, y] in metres, got {value!r}")
                value = tuple(_flag_value(name, action, v) for v in value)
        else:
            value = _flag_value(name, action, value)
        values[name] = value
    for name, (default, kind, _) in NODE_PARAMETERS.items():
        value = get(name, default)
        if kind is float:
            value = _number(name, value)
            if value <= 0:
                raise InputError(f"parameter ~{name}: must be > 0, got {value}")
        elif not isinstance(value, str):
            raise InputError(f"parameter ~{name}: expected a string, got {value!r}")
        values[name] = value
    return argparse.Namespace(**values)


# ---------------------------------------------------------------------------------------------
# Conversions (plain numbers; the callers fill and read the messages)

def yaw_of_quaternion(x: float, y: float, z: float, w: float) -> float:
    """The rotation about z of a quaternion (REP 103: counter-clockwise from x)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_of_yaw(yaw: float) -> Tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by `yaw` about z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def rotation_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """3x3 rotation of a unit quaternion."""
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def laser_to_body_points(ranges: Sequence[float], angle_min: float, angle_increment: float, range_min: float,
                         range_max: float, translation: Sequence[float], rotation: Sequence[float]) -> np.ndarray:
    """A LaserScan's returns as points [N, 2] in the body frame, given the laser frame's pose in it
    (translation x, y, z and quaternion x, y, z, w, as tf gives them). Ranges outside
    [range_min, range_max] or not finite are no returns (REP 117) and are dropped. The full 3-D
    rotation is applied, so a LiDAR mounted backwards (yaw pi) or upside down (roll pi) comes out right."""
    from smartbsp.grid import scan_to_points

    r = np.asarray(ranges, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(r) & (r >= range_min) & (r <= range_max)
    laser = scan_to_points(r, angle_min, angle_increment)[valid]
    body = laser @ rotation_matrix(*rotation)[:2, :2].T + np.asarray(translation[:2], dtype=np.float64)
    return body


def ranges_for_message(ranges: np.ndarray) -> list:
    """The twin's ranges (NaN: no return) as LaserScan ranges (+inf: no return, REP 117)."""
    r = np.asarray(ranges, dtype=np.float64)
    return np.where(np.isfinite(r), r, np.inf).tolist()


def grid_cell_outline(spec, row: int, col: int, arc_points: int = 5) -> np.ndarray:
    """[2 * arc_points, 2] the outline of grid cell (row, col) in the planning frame, inner arc then
    outer arc (for drawing; GridSpec's sectors and rings, docs/planner.md)."""
    a0, a1 = spec.sector_edges_rad[row], spec.sector_edges_rad[row + 1]
    r0, r1 = spec.ring_edges[col], spec.ring_edges[col + 1]
    angles = np.linspace(a0, a1, arc_points)
    inner = np.stack([r0 * np.cos(angles), r0 * np.sin(angles)], axis=1)
    outer = np.stack([r1 * np.cos(angles[::-1]), r1 * np.sin(angles[::-1])], axis=1)
    return np.concatenate([inner, outer])


def stale_for(now: float, last: Optional[float], timeout: float) -> bool:
    """Whether a stream last heard at `last` (None: never) is older than `timeout` at `now`."""
    return last is None or now - last > timeout
