"""Serial motor bridge for the Waveshare JetRacer ROS board (0xAA 0x55 protocol, 115200 8N1).

Opens any pyserial URL: a device (``/dev/ttyACM0``), ``loop://``, ``socket://127.0.0.1:PORT``,
``rfc2217://...``. The board's status frames become :class:`~deploy.bridge.base.Odometry`.
"""
import collections
import dataclasses
import logging
import math
import queue
import time
from typing import Callable, Optional, Tuple

from smartbsp.vehicle import VehicleParams

from .base import BridgeDisconnectedError, BridgeParams, MotorBridge, Odometry
from .calibration import BoardCalibration
from .jetracer_protocol import (
    TYPE_STATUS,
    BoardParams,
    BoardStatus,
    FrameDecoder,
    SteeringCoefficients,
    decode_status,
    encode_coefficients,
    encode_params,
    encode_velocity,
)

log = logging.getLogger(__name__)

BAUDRATE = 115200


class StatusOdometry:
    """Turns the board's status frames into :class:`Odometry`.

    Pose is the board's own (x, y, yaw). Speeds are the sum of the body-frame increments d_x and
    d_yaw over the frames received in the last ``window_s`` divided by the host time they span (the
    published ROS driver divides each increment by the host time since the previous frame, which
    breaks when the USB stack delivers several frames at once). The first frame gives v = 0.

    The board's pose restarts from zero when the board resets (a brown-out, its reset button) and
    wraps at the int16 millimetre range (32.767 m). Either shows as a jump no car can make between
    two frames (``max_jump_m`` plus ``max_speed_mps`` times the time between them): the pose is
    then rebased (``resets`` counts them), so the host's pose stays continuous and the goal stays
    where it was, instead of the car setting off towards it again from a pose that is not its own.
    """

    def __init__(self, window_s: float = 0.1, max_speed_mps: float = 0.36, max_jump_m: float = 0.05,
                 max_yaw_rate_radps: float = 6.0):
        self.window_s = window_s
        self.max_speed_mps, self.max_jump_m, self.max_yaw_rate_radps = max_speed_mps, max_jump_m, max_yaw_rate_radps
        self._hist = collections.deque()  # type: Deque[Tuple[float, float, float]]
        self._v = 0.0
        self._w = 0.0
        self.resets = 0
        self._offset = (0.0, 0.0, 0.0)  # the host's pose of the board's odometry origin
        self._last = None  # type: Optional[Tuple[float, float, float, float, Odometry]]  # t, board pose, host

    def reset(self) -> None:
        """A new link: forget the speeds (the board's pose, and the rebasing, carry on)."""
        self._hist.clear()
        self._v = self._w = 0.0

    def _host_pose(self, bx: float, by: float, byaw: float) -> Tuple[float, float, float]:
        ox, oy, oyaw = self._offset
        c, s = math.cos(oyaw), math.sin(oyaw)
        return ox + c * bx - s * by, oy + s * bx + c * by, math.atan2(math.sin(oyaw + byaw), math.cos(oyaw + byaw))

    def _jumped(self, status: BoardStatus, t: float) -> bool:
        if self._last is None:
            return False
        lt, lx, ly, lyaw, _ = self._last
        dt = max(0.0, t - lt)
        dyaw = abs(math.atan2(math.sin(status.yaw - lyaw), math.cos(status.yaw - lyaw)))
        return (math.hypot(status.x - lx, status.y - ly) > self.max_jump_m + self.max_speed_mps * dt
                or dyaw > 0.5 + self.max_yaw_rate_radps * dt)

    def update(self, status: BoardStatus, t: float) -> Odometry:
        hist = self._hist
        hist.append((t, status.d_x, status.d_yaw))
        while len(hist) > 2 and t - hist[1][0] >= self.window_s:
            hist.popleft()
        span = t - hist[0][0]
        if len(hist) >= 2 and span > 1e-4:
            self._v = sum(h[1] for h in list(hist)[1:]) / span
            self._w = sum(h[2] for h in list(hist)[1:]) / span
        if self._jumped(status, t):
            host = self._last[4]  # the board starts again from where the host last knew the car was
            oyaw = host.yaw - status.yaw
            c, s = math.cos(oyaw), math.sin(oyaw)
            self._offset = (host.x - (c * status.x - s * status.y), host.y - (s * status.x + c * status.y), oyaw)
            self.resets += 1
            log.warning("motor board odometry jumped from (%.2f, %.2f) to (%.2f, %.2f) m: the board reset (or its "
                        "int16 range wrapped); pose rebased", self._last[1], self._last[2], status.x, status.y)
        x, y, yaw = self._host_pose(status.x, status.y, status.yaw)
        odometry = Odometry(x, y, yaw, self._v, self._w, t)
        self._last = (t, status.x, status.y, status.yaw, odometry)
        return odometry


class SerialBridge(MotorBridge):
    """Bridge to the JetRacer board over a serial port or pyserial URL.

    ``send_command(speed, steer)`` becomes a 0x11 frame (vx = speed, vy = 0, yaw rate from the
    bicycle model), resent every 20 ms. At every (re)connect, before any velocity frame, the
    ``calibration`` (the car's, default the published driver's) goes out as a 0x12 parameters
    frame then a 0x13 coefficients frame, as the vendor's driver sends them at start.
    ``set_params`` and ``set_steering_coefficients`` change it and queue the frame now.
    """

    def __init__(
        self,
        url: str,
        vehicle: Optional[VehicleParams] = None,
        params: Optional[BridgeParams] = None,
        calibration: Optional[BoardCalibration] = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        super().__init__(vehicle=vehicle, params=params, clock=clock)
        self.url = url
        self.name = "serial " + url
        self.decoder = FrameDecoder()
        self.statuses = 0
        self.unexpected_frames = 0
        self._ser = None
        # a jump: beyond 1.2 times the top speed the bridge lets the car drive at (wheel slip, a push)
        self._odom = StatusOdometry(self.params.odometry_window_s, max_speed_mps=1.2 * self.vehicle.max_speed_mps)
        self.counters["board_resets"] = 0
        self._latest_status = None  # type: Optional[BoardStatus]
        self._extra = queue.Queue()  # type: queue.Queue
        self.calibration = calibration or BoardCalibration()
        self.calibration.frames()  # ValueError naming the field now, not in the I/O thread

    @property
    def latest_status(self) -> Optional[BoardStatus]:
        """Last raw status frame (gyro, accelerometer, wheel speeds...)."""
        return self._latest_status

    def set_params(self, board_params: BoardParams) -> None:
        """Send PID gains, linear correction and servo bias (0x12); validated now, sent soon."""
        frame = encode_params(board_params)
        self.calibration = dataclasses.replace(self.calibration, params=board_params)
        self._extra.put(frame)

    def set_steering_coefficients(self, coefficients: SteeringCoefficients) -> None:
        """Send the steering calibration (0x13); validated now, sent soon."""
        frame = encode_coefficients(coefficients)
        self.calibration = dataclasses.replace(self.calibration, coefficients=coefficients)
        self._extra.put(frame)

    # -- backend
    def _open_link(self) -> None:
        import serial

        self._ser = serial.serial_for_url(
            self.url, baudrate=BAUDRATE, bytesize=8, parity="N", stopbits=1,
            timeout=min(0.005, self.params.command_period_s / 4), write_timeout=0.5,
        )
        self.decoder.reset()

    def _on_link_up(self) -> None:
        # configuration the board may have lost with its power goes again on every (re)connect
        self._write(self.calibration.frames())

    def _close_link(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            ser.close()

    def _odometry_reset(self) -> None:
        self._odom.reset()

    def _write(self, data: bytes) -> None:
        import serial

        ser = self._ser
        if ser is None:
            raise BridgeDisconnectedError(f"{self.name}: port is closed")
        try:
            ser.write(data)
        except (serial.SerialException, OSError) as exc:
            raise BridgeDisconnectedError(f"{self.name}: write failed: {exc}") from exc

    def _write_command(self, speed: float, steer: float, yaw_rate: float) -> None:
        self._write(encode_velocity(speed, 0.0, yaw_rate))

    def _on_tick(self, now: float) -> None:
        while True:
            try:
                frame = self._extra.get_nowait()
            except queue.Empty:
                return
            self._write(frame)

    def _read(self, timeout: float) -> None:
        import serial

        ser = self._ser
        if ser is None:
            raise BridgeDisconnectedError(f"{self.name}: port is closed")
        try:  # the port's own timeout (set at open, <= 5 ms) bounds this read
            data = ser.read(max(1, ser.in_waiting))
            if data and ser.in_waiting:
                data += ser.read(ser.in_waiting)
        except (serial.SerialException, OSError) as exc:
            raise BridgeDisconnectedError(f"{self.name}: read failed: {exc}") from exc
        if not data:
            return
        now = self._clock()
        for frame in self.decoder.feed(data):
            if frame.type != TYPE_STATUS:
                self.unexpected_frames += 1  # e.g. our own frames on loop://
                continue
            status = decode_status(frame.payload)
            self._latest_status = status
            self.statuses += 1
            resets = self._odom.resets
            self._on_odometry(self._odom.update(status, now))
            if self._odom.resets != resets:
                self.counters["board_resets"] += 1
                self._on_link_up()  # a reset board lost its calibration: send it again
