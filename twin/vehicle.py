"""The twin's vehicles in PyBullet: the JetRacer (rear-wheel drive, true Ackermann steering) and the
paper's differential-drive robot. The physics client is injected; nothing here is module-global.

Poses are the body frame (smartbsp/frames.py) projected on the ground: (x, y, yaw) of the rear-axle centre
(JetRacer) or the mid-axle point (diffdrive), so the bicycle model's L / tan(delta) is the radius
that `pose()` traces. Commands are clamped to the params' limits and rate-limited every physics
step by `apply(dt)`, which the owner calls before each `stepSimulation`.
"""
import functools
import logging
import math
from typing import Dict, Iterable, Optional, Sequence, Tuple, Union

import numpy as np

from smartbsp.vehicle import (
    JETRACER,
    PAPER_DIFFDRIVE,
    VEHICLES,
    DiffDriveParams,
    VehicleParams,
    ackermann_wheel_angles,
    clamp,
    diffdrive_wheel_speeds,
)
from twin.geometry import body_rectangle
from twin.urdf import asset_path, diffdrive_urdf, jetracer_urdf

log = logging.getLogger(__name__)

Pose = Tuple[float, float, float]


def joint_index_map(client, body_id: int) -> Dict[str, int]:
    """{joint name: joint index} from getJointInfo."""
    return {client.getJointInfo(body_id, j)[1].decode("utf-8"): j for j in range(client.getNumJoints(body_id))}


def require_joints(joints: Dict[str, int], names: Iterable[str], what: str) -> Tuple[int, ...]:
    """Indices of `names`, or KeyError naming every missing joint and the ones that exist."""
    names = tuple(names)
    missing = [n for n in names if n not in joints]
    if missing:
        raise KeyError("{}: missing joint(s) {}; the model has {}".format(what, ", ".join(missing),
                                                                       ", ".join(sorted(joints)) or "none"))
    return tuple(joints[n] for n in names)


def _approach(current: float, target: float, max_delta: float) -> float:
    return current + clamp(target - current, -max_delta, max_delta)


class BulletVehicle:
    """What every twin vehicle shares: loading, pose and velocity of the body frame, reset."""

    def __init__(self, client, urdf_path: str, pose: Sequence[float], params):
        self.client = client
        self.params = params
        self.urdf_path = urdf_path
        self.body_id = client.loadURDF(urdf_path, basePosition=[0.0, 0.0, params.wheel_radius_m])
        info = client.getDynamicsInfo(self.body_id, -1)
        self._com = tuple(float(v) for v in info[3])  # inertial origin in base_link's frame
        if any(abs(q) > 1e-9 for q in info[4][:3]):
            raise ValueError(f"{urdf_path}: base inertial frame must not be rotated")
        self.joints = joint_index_map(client, self.body_id)
        # bound once: a BulletClient makes a new partial on every attribute access (~1.7 us a call)
        self._base_pose = functools.partial(client.getBasePositionAndOrientation, self.body_id)
        self._motors = functools.partial(client.setJointMotorControlArray, self.body_id)
        self.set_pose(pose)

    # -- state -----------------------------------------------------------------------------------
    def set_pose(self, pose: Sequence[float]) -> None:
        """Teleport to (x, y, yaw) on the ground, at rest, with commands zeroed."""
        x, y, yaw = float(pose[0]), float(pose[1]), float(pose[2])
        c, s = math.cos(yaw), math.sin(yaw)
        lx, ly, lz = self._com
        com = [x + c * lx - s * ly, y + s * lx + c * ly, self.params.wheel_radius_m + lz]
        self.client.resetBasePositionAndOrientation(self.body_id, com, self.client.getQuaternionFromEuler([0, 0, yaw]))
        self.client.resetBaseVelocity(self.body_id, [0, 0, 0], [0, 0, 0])
        for j in self.joints.values():
            self.client.resetJointState(self.body_id, j, 0.0, 0.0)
        self._reset_commands()

    def _reset_commands(self) -> None:
        raise NotImplementedError

    def pose(self) -> Pose:
        """(x, y, yaw) of the body frame in the world."""
        pos, (qx, qy, qz, qw) = self._base_pose()
        # the first two rows of the rotation matrix, in plain floats (called several times a tick)
        r00, r01, r02 = 1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qz * qw), 2.0 * (qx * qz + qy * qw)
        r10, r11, r12 = 2.0 * (qx * qy + qz * qw), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qx * qw)
        lx, ly, lz = self._com
        return (pos[0] - (r00 * lx + r01 * ly + r02 * lz), pos[1] - (r10 * lx + r11 * ly + r12 * lz),
                math.atan2(r10, r00))

    def velocity(self) -> Tuple[float, float, float]:
        """(forward speed, lateral speed, yaw rate) of the body frame origin, in the body frame."""
        pos, orn = self.client.getBasePositionAndOrientation(self.body_id)
        lin, ang = self.client.getBaseVelocity(self.body_id)
        rot = np.asarray(self.client.getMatrixFromQuaternion(orn)).reshape(3, 3)
        v_origin = np.asarray(lin) + np.cross(np.asarray(ang), -(rot @ np.asarray(self._com)))
        v_body = rot.T @ v_origin
        return float(v_body[0]), float(v_body[1]), float(ang[2])

    def body_rectangle(self, pose: Optional[Sequence[float]] = None) -> np.ndarray:
        """World corners [4, 2] of the body rectangle (for clearance)."""
        p = self.pose() if pose is None else pose
        return body_rectangle(p, self.params.length_m, self.params.width_m, self.params.body_center_x_m)

    def apply(self, dt: float) -> None:
        """Advance the rate limits by dt and send the motor commands; call before each physics step."""
        raise NotImplementedError


class AckermannCar(BulletVehicle):
    """The JetRacer: rear-wheel drive with an ideal differential, Ackermann front steering.

    `command(speed, steer)` sets targets clamped to +-max_speed and +-max_steer; `apply(dt)` moves
    the applied speed by at most max_accel * dt and the applied steering by max_steer_rate * dt,
    then drives the rear wheels at (v / r) * (1 -+ track tan(delta) / 2L) (inner wheel slower) and
    sets each steering knuckle to its own Ackermann angle.
    """

    STEER_JOINTS = ("front_left_steer_joint", "front_right_steer_joint")
    DRIVE_JOINTS = ("rear_left_wheel_joint", "rear_right_wheel_joint")
    FREE_JOINTS = ("front_left_wheel_joint", "front_right_wheel_joint")
    DRIVE_TORQUE_NM = 0.3  # per wheel; traction, not the motor, limits the car
    STEER_TORQUE_NM = 2.0
    WHEEL_FRICTION = 1.0

    def __init__(self, client, params: VehicleParams = JETRACER, pose: Sequence[float] = (0.0, 0.0, 0.0),
                 urdf_path: Optional[str] = None):
        if urdf_path is None:
            urdf_path = asset_path("jetracer.urdf") if params == JETRACER else _generated(jetracer_urdf(params))
        self._steer_idx: Tuple[int, ...] = ()
        super().__init__(client, urdf_path, pose, params)
        self._steer_idx = require_joints(self.joints, self.STEER_JOINTS, urdf_path)
        self._drive_idx = require_joints(self.joints, self.DRIVE_JOINTS, urdf_path)
        self._free_idx = require_joints(self.joints, self.FREE_JOINTS, urdf_path)
        for j in self._free_idx:  # free-rolling: switch off PyBullet's default velocity motor
            client.setJointMotorControl2(self.body_id, j, client.VELOCITY_CONTROL, targetVelocity=0.0, force=0.0)
        for j in self._drive_idx + self._free_idx:
            client.changeDynamics(self.body_id, j, lateralFriction=self.WHEEL_FRICTION)
        self._reset_commands()
        self.apply(0.0)

    def _reset_commands(self) -> None:
        self.target_speed = self.target_steer = 0.0
        self.speed = self.steer = 0.0  # applied (rate-limited) values
        self._sent: Optional[Tuple[float, float]] = None

    def command(self, speed: float, steer: float) -> None:
        p = self.params
        self.target_speed = clamp(float(speed), -p.max_speed_mps, p.max_speed_mps)
        self.target_steer = clamp(float(steer), -p.max_steer_rad, p.max_steer_rad)

    def wheel_angle_commands(self) -> Tuple[float, float]:
        """(left, right) front wheel angles for the applied steering (smartbsp.vehicle geometry)."""
        return ackermann_wheel_angles(self.steer, self.params.wheelbase_m, self.params.track_m)

    def wheel_angles(self) -> Tuple[float, float]:
        """(left, right) measured steering joint angles."""
        a, b = (self.client.getJointState(self.body_id, j)[0] for j in self._steer_idx)
        return a, b

    def apply(self, dt: float) -> None:
        p = self.params
        self.speed = _approach(self.speed, self.target_speed, p.max_accel_mps2 * dt)
        self.steer = _approach(self.steer, self.target_steer, p.max_steer_rate_radps * dt)
        sent = (self.speed, self.steer)
        if sent == self._sent:
            return  # motors keep their last targets; skip two API calls per step at steady state
        self._sent = sent
        left, right = self.wheel_angle_commands()
        diff = p.track_m * math.tan(self.steer) / (2.0 * p.wheelbase_m)
        w = self.speed / p.wheel_radius_m
        c = self.client
        self._motors(list(self._steer_idx), c.POSITION_CONTROL, targetPositions=[left, right],
                     forces=[self.STEER_TORQUE_NM] * 2)
        self._motors(list(self._drive_idx), c.VELOCITY_CONTROL, targetVelocities=[w * (1.0 - diff), w * (1.0 + diff)],
                     forces=[self.DRIVE_TORQUE_NM] * 2)


class DiffDriveRobot(BulletVehicle):
    """The paper's simulated robot: `command(speed, yaw_rate)`, clamped and rate-limited."""

    WHEEL_JOINTS = ("left_wheel_joint", "right_wheel_joint")
    WHEEL_FRICTION = 1.0

    def __init__(self, client, params: DiffDriveParams = PAPER_DIFFDRIVE, pose: Sequence[float] = (0.0, 0.0, 0.0),
                 urdf_path: Optional[str] = None):
        if urdf_path is None:
            default = params == PAPER_DIFFDRIVE
            urdf_path = asset_path("diffdrive.urdf") if default else _generated(diffdrive_urdf(params))
        super().__init__(client, urdf_path, pose, params)
        self._wheel_idx = require_joints(self.joints, self.WHEEL_JOINTS, urdf_path)
        client.changeDynamics(self.body_id, -1, lateralFriction=0.0)  # chassis and ball casters slide
        for j in self._wheel_idx:
            client.changeDynamics(self.body_id, j, lateralFriction=self.WHEEL_FRICTION)
        self._reset_commands()
        self.apply(0.0)

    def _reset_commands(self) -> None:
        self.target_speed = self.target_yaw_rate = 0.0
        self.speed = self.yaw_rate = 0.0
        self._sent: Optional[Tuple[float, float]] = None

    def command(self, speed: float, yaw_rate: float) -> None:
        p = self.params
        self.target_speed = clamp(float(speed), -p.max_speed_mps, p.max_speed_mps)
        self.target_yaw_rate = clamp(float(yaw_rate), -p.max_yaw_rate_radps, p.max_yaw_rate_radps)

    def apply(self, dt: float) -> None:
        p = self.params
        self.speed = _approach(self.speed, self.target_speed, p.max_accel_mps2 * dt)
        self.yaw_rate = _approach(self.yaw_rate, self.target_yaw_rate, p.max_yaw_accel_radps2 * dt)
        sent = (self.speed, self.yaw_rate)
        if sent == self._sent:
            return
        self._sent = sent
        wl, wr = diffdrive_wheel_speeds(self.speed, self.yaw_rate, p.wheelbase_m, p.wheel_radius_m)
        c = self.client
        self._motors(list(self._wheel_idx), c.VELOCITY_CONTROL, targetVelocities=[wl, wr],
                     forces=[p.drive_torque_nm] * 2)


Vehicle = Union[AckermannCar, DiffDriveRobot]


def make_vehicle(client, vehicle: Union[str, VehicleParams, DiffDriveParams] = "jetracer",
                 pose: Sequence[float] = (0.0, 0.0, 0.0)) -> Vehicle:
    """A vehicle by name ("jetracer" | "diffdrive" | "jackal") or by params; ValueError for an unknown name."""
    if isinstance(vehicle, str):
        if vehicle not in VEHICLES:
            raise ValueError("unknown vehicle {!r} (expected {})".format(vehicle, " | ".join(VEHICLES)))
        vehicle = VEHICLES[vehicle]
    if isinstance(vehicle, VehicleParams):
        return AckermannCar(client, vehicle, pose)
    if isinstance(vehicle, DiffDriveParams):
        return DiffDriveRobot(client, vehicle, pose)
    raise TypeError(f"vehicle must be a name or VehicleParams/DiffDriveParams, got {vehicle!r}")


_GENERATED: Dict[str, str] = {}


def _generated(text: str) -> str:
    """Write a generated URDF for non-default params to a temporary file (cached per text)."""
    import tempfile

    path = _GENERATED.get(text)
    if path is None:
        fd, path = tempfile.mkstemp(suffix=".urdf", prefix="smartbsp_twin_")
        with open(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        _GENERATED[text] = path
    return path
