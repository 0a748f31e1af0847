"""An emulated Waveshare JetRacer motor board speaking the 0xAA 0x55 serial protocol.

It decodes the host's velocity, parameter and calibration frames, applies its own watchdog (no
velocity frame for ``watchdog_s``, 1 s like the real board's host driver, stops the wheels), and
every ``status_period_s`` sends a 45-byte status frame built by a state callback::

    state_fn(command: BoardCommand, now: float) -> BoardStatus

``command`` is the effective command (zero after a watchdog stop). :class:`KinematicBoardModel`
is a ready-made callback (a unicycle integrating vx and yaw rate); the twin passes its own.

It checks the host's parameters (0x12) and steering coefficients (0x13): values outside the
published driver's ranges (kp, ki, kd 0..2000, servo_bias -500..500, linear correction > 0) or
non-finite coefficients are refused (``config_rejects``, not applied); ``config_frames`` keeps
every such frame as received and ``velocity_before_config`` counts velocity frames that came
before both (the vendor's driver sends both before it drives).
"""
import collections
import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Callable, Optional

from deploy.bridge.calibration import check_board_params
from deploy.bridge.jetracer_protocol import (
    TYPE_COEFFICIENTS,
    TYPE_PARAMS,
    TYPE_VELOCITY,
    BoardStatus,
    FrameDecoder,
    decode_coefficients,
    decode_params,
    decode_velocity,
    encode_status,
)
from smartbsp.frames import wrap_angle

from .device import EmulatedDevice
from .links import ByteLink

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BoardCommand:
    """The velocity the board is executing: vx, vy (m/s), yaw rate (rad/s), and when it arrived."""

    vx: float = 0.0
    vy: float = 0.0
    yaw_rate: float = 0.0
    stamp: float = 0.0
    watchdog: bool = False  # True when zeroed by the board's watchdog


class KinematicBoardModel:
    """State callback: integrates the commanded vx and yaw rate exactly (unicycle), and reports
    pose, increments since the previous call, gyro z, and wheel speeds in mm/s as raw values."""

    def __init__(self, track_m: float = 0.145):
        self.track_m = track_m
        self.x = self.y = self.yaw = 0.0
        self._t = None  # type: Optional[float]

    def __call__(self, command: BoardCommand, now: float) -> BoardStatus:
        dt = 0.0 if self._t is None else max(0.0, now - self._t)
        self._t = now
        v, w = command.vx, command.yaw_rate
        dyaw = w * dt
        if abs(dyaw) > 1e-9:
            dx_body = v / w * math.sin(dyaw)
            dy_body = v / w * (1.0 - math.cos(dyaw))
        else:
            dx_body, dy_body = v * dt, 0.0
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        self.x += c * dx_body - s * dy_body
        self.y += s * dx_body + c * dy_body
        self.yaw = wrap_angle(self.yaw + dyaw)
        left = int(round((v - w * self.track_m / 2.0) * 1000.0))
        right = int(round((v + w * self.track_m / 2.0) * 1000.0))
        return BoardStatus(
            gyro=(0.0, 0.0, w),
            accel=(0.0, 0.0, 9.8),
            angles_deg=(0.0, 0.0, math.degrees(self.yaw)),
            x=self.x, y=self.y, yaw=self.yaw,
            d_x=dx_body, d_y=dy_body, d_yaw=dyaw,
            wheel_speed_left=left, wheel_speed_right=right,
            wheel_setpoint_left=left, wheel_setpoint_right=right,
        )


class EmulatedJetRacerBoard(EmulatedDevice):
    """The board's side of the serial line. ``start()`` (or ``with``) runs it in a thread.

    Test hooks: ``silent`` (stop sending status while still obeying commands), ``inject(bytes)``
    (garbage on the line), ``reset(boot_s)`` (the board reboots: wheels stopped at once, deaf and
    silent for ``boot_s``, then status again with the odometry restarted through ``on_reset``),
    ``link.unplug()/replug()`` (a port that disappears). Received frames are kept in
    ``velocity_log`` (bounded) with their arrival time."""

    device_name = "emulated JetRacer board"

    def __init__(
        self,
        link: ByteLink,
        state_fn: Optional[Callable[[BoardCommand, float], BoardStatus]] = None,
        watchdog_s: float = 1.0,
        status_period_s: float = 0.02,
        clock: Callable[[], float] = time.monotonic,
        log_size: int = 10000,
        on_reset: Optional[Callable[[], None]] = None,
    ):
        super().__init__()
        if not watchdog_s > 0 or not status_period_s > 0:
            raise ValueError("watchdog_s and status_period_s must be > 0")
        self.link = link
        self.state_fn = KinematicBoardModel() if state_fn is None else state_fn
        self.watchdog_s = watchdog_s
        self.status_period_s = status_period_s
        self._clock = clock
        self.decoder = FrameDecoder()
        self.silent = False
        self.params = None  # type: Optional[BoardParams]
        self.coefficients = None  # type: Optional[SteeringCoefficients]
        self.config_frames = []  # type: List[bytes]  # 0x12 / 0x13 frames as received
        self.config_rejects = 0
        self.velocity_before_config = 0
        self.velocity_log = collections.deque(maxlen=log_size)  # type: Deque[BoardCommand]
        self.watchdog_trips = 0
        self.status_sent = 0
        self._last = BoardCommand()
        self._tripped = True
        self._lock = threading.Lock()
        self._pending = bytearray()
        self.on_reset = on_reset
        self.resets = 0
        self._booting_until = -math.inf

    def reset(self, boot_s: float = 0.3) -> None:
        """Reboot now: the command and the decoder's state are lost (the wheels stop), nothing is
        read or sent for ``boot_s``, and the odometry restarts from zero (``on_reset``)."""
        self._last = BoardCommand()
        self._tripped = True
        self.decoder = FrameDecoder()
        self._booting_until = self._clock() + boot_s
        self.resets += 1
        if self.on_reset is not None:
            self.on_reset()
        log.info("emulated board: reset (booting for %.2f s)", boot_s)

    def _release(self) -> None:
        self.link.close()

    @property
    def url(self) -> str:
        """What the host opens."""
        return self.link.url

    @property
    def command(self) -> BoardCommand:
        """The command in force now (zero once the watchdog has tripped)."""
        now = self._clock()
        last = self._last
        if self._tripped or now - last.stamp > self.watchdog_s:
            return BoardCommand(0.0, 0.0, 0.0, last.stamp, watchdog=True)
        return last

    def inject(self, data: bytes) -> None:
        """Queue raw bytes (garbage, a hand-made frame) to go out before the next status."""
        with self._lock:
            self._pending.extend(data)

    def _handle(self, frame, now: float) -> None:
        if frame.type == TYPE_VELOCITY:
            v = decode_velocity(frame.payload)
            cmd = BoardCommand(v.vx, v.vy, v.yaw_rate, now)
            self._last = cmd
            if self._tripped:
                log.debug("emulated board: commands resumed")
            self._tripped = False
            self.velocity_log.append(cmd)
            if self.params is None or self.coefficients is None:
                self.velocity_before_config += 1
        elif frame.type in (TYPE_PARAMS, TYPE_COEFFICIENTS):
            self.config_frames.append(frame.raw)
            try:
                if frame.type == TYPE_PARAMS:
                    params = decode_params(frame.payload)
                    check_board_params(params)
                    self.params = params
                else:
                    coefficients = decode_coefficients(frame.payload)
                    for name in "abcd":
                        if not math.isfinite(getattr(coefficients, name)):
                            raise ValueError(f"steering coefficient {name} is not finite")
                    self.coefficients = coefficients
            except ValueError as exc:
                self.config_rejects += 1
                log.warning("emulated board: refused frame %s: %s", frame.raw.hex(" "), exc)

    def _run(self) -> None:
        next_status = self._clock()
        try:
            while not self._stop.is_set():
                now = self._clock()
                data = self.link.read(4096, max(0.0, min(next_status - now, 0.01)))
                now = self._clock()
                booting = now < self._booting_until
                if data and not booting:
                    for frame in self.decoder.feed(data):
                        self._handle(frame, now)
                if not self._tripped and now - self._last.stamp > self.watchdog_s:
                    self._tripped = True
                    self.watchdog_trips += 1
                    log.info("emulated board: no velocity for %.2f s: wheels stopped", self.watchdog_s)
                if now >= next_status:
                    next_status += self.status_period_s
                    if next_status < now:
                        next_status = now + self.status_period_s
                    status = self.state_fn(self.command, now)
                    with self._lock:
                        out = bytes(self._pending)
                        self._pending.clear()
                    if not self.silent and not booting:
                        out += encode_status(status)
                        self.status_sent += 1
                    if out and not booting:
                        self.link.write(out)
        except BaseException as exc:  # noqa: BLE001 - stored and re-raised by close()
            self.error = exc
            log.error("emulated JetRacer board failed: %r", exc)
