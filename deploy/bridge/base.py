"""The motor bridge interface and the safety layer every backend shares.

A :class:`MotorBridge` owns one I/O thread per open bridge. Backends (serial, CAN) implement the
link: ``_open_link``, ``_close_link``, ``_write_command`` and ``_read``; the base owns timing and
safety:

- commands are clamped to the vehicle's speed and steering limits; the steering sent follows the
  requested angle at no more than ``max_steer_rate_radps``;
- the command is resent every ``command_period_s`` (20 ms); no fresh command for
  ``host_watchdog_s`` (0.5 s) sends zero speed and centred steering;
- the car is held stopped until the board has sent status, while the board is silent
  (``status_timeout_s``) and while the link is down; after any of these it moves again only on a
  command issued after the condition cleared;
- a link that fails (unplugged USB, closed socket, CAN bus error) is reported, closed and reopened
  every ``reconnect_interval_s``;
- any other exception in the I/O thread is handed to the caller: the bridge sends a stop, and the
  next ``send_command``/``check`` raises :class:`BridgeError` from it;
- ``stop()``, ``close()`` and leaving the ``with`` block (normally, by Ctrl-C, by SIGTERM through
  :func:`deploy.bridge.sigterm_raises`, or by any exception) send a stop first.
"""
import collections
import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Callable, Optional, Tuple

from smartbsp.errors import InputError
from smartbsp.vehicle import JETRACER, VehicleParams, clamp, yaw_rate_from_steer

log = logging.getLogger(__name__)


class BridgeError(Exception):
    """Anything that keeps the bridge from driving the car."""


class BridgeTimeoutError(BridgeError, TimeoutError):
    """The board sent no valid status for ``status_timeout_s``."""


class BridgeDisconnectedError(BridgeError, ConnectionError):
    """The link to the board is down (the bridge keeps retrying)."""


class BridgeSpecError(BridgeError, InputError):
    """A bridge URL that names no known backend or is malformed."""


@dataclass(frozen=True)
class BridgeParams:
    """Timing and safety figures shared by every bridge."""

    command_period_s: float = 0.02  # the velocity command is resent at this period
    host_watchdog_s: float = 0.5  # no send_command for this long -> stop
    status_timeout_s: float = 0.5  # no valid status for this long -> stop, check() raises
    reconnect_interval_s: float = 0.5  # between attempts to reopen a lost link
    odometry_window_s: float = 0.1  # speeds are averaged over the status frames of this window

    def __post_init__(self):
        for name in ("command_period_s", "host_watchdog_s", "status_timeout_s", "reconnect_interval_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"BridgeParams.{name} must be > 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class Odometry:
    """Pose and velocity for the runtime: world frame x, y (m), yaw (rad, counter-clockwise),
    forward speed v (m/s), yaw rate (rad/s), and the host's monotonic time of the status frame."""

    x: float
    y: float
    yaw: float
    v: float
    yaw_rate: float
    timestamp: float


@dataclass(frozen=True)
class SentCommand:
    """What the bridge last put on the wire (after clamping, rate limit and watchdog)."""

    speed: float
    steer: float
    yaw_rate: float
    timestamp: float
    reason: str  # "command", "watchdog", "no_status", "stop"


class MotorBridge:
    """Base of every motor bridge. Use as a context manager; ``open()`` starts the I/O thread."""

    #: shown in log lines and errors: the port, bus or URL of this bridge
    name = "bridge"

    def __init__(
        self,
        vehicle: Optional[VehicleParams] = None,
        params: Optional[BridgeParams] = None,
        clock: Callable[[], float] = time.monotonic,
        sent_log_size: int = 1000,
    ):
        self.vehicle = JETRACER if vehicle is None else vehicle
        self.params = BridgeParams() if params is None else params
        self._clock = clock
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self._thread = None  # type: Optional[threading.Thread]
        self._target = None  # type: Optional[Tuple[float, float, float]]  # speed, steer, time
        self._steer_out = 0.0
        self._last_tx = None  # type: Optional[float]
        self._stop_requested = False
        self._fatal = None  # type: Optional[BaseException]
        self._connected = False
        self._ever_connected = False
        self._connected_since = None  # type: Optional[float]
        self._last_status = None  # type: Optional[float]
        self._odometry = None  # type: Optional[Odometry]
        self._last_sent = None  # type: Optional[SentCommand]
        self._holding = "no_status"  # why the car is held stopped, or None when commands pass
        self._timed_out = False
        self._ready = threading.Event()
        #: the last commands put on the wire (bounded), for diagnostics and tests
        self.sent_log = collections.deque(maxlen=sent_log_size)  # type: Deque[SentCommand]
        self.counters = {
            "commands": 0,
            "clamped": 0,
            "frames_sent": 0,
            "watchdog_stops": 0,
            "status_timeouts": 0,
            "disconnects": 0,
            "reconnects": 0,
            "open_failures": 0,
        }  # type: Dict[str, int]

    # ---------------------------------------------------------------- backend interface
    def _open_link(self) -> None:
        """Open the port/bus; raise on failure (retried)."""
        raise NotImplementedError

    def _close_link(self) -> None:
        raise NotImplementedError

    def _write_command(self, speed: float, steer: float, yaw_rate: float) -> None:
        """Put one command on the wire; raise BridgeDisconnectedError if the link is gone."""
        raise NotImplementedError

    def _read(self, timeout: float) -> None:
        """Read for up to ``timeout`` s, calling ``_on_odometry`` for every status received;
        raise BridgeDisconnectedError if the link is gone."""
        raise NotImplementedError

    def _on_link_up(self) -> None:
        """Called in the I/O thread after the link (re)opens, before the first command."""

    def _on_tick(self, now: float) -> None:
        """Called in the I/O thread after every command write (periodic extras, heartbeats)."""

    # ---------------------------------------------------------------- public API
    def open(self) -> "MotorBridge":
        if self._thread is not None:
            return self
        self._closing.clear()
        self._thread = threading.Thread(target=self._io_main, name="bridge-io " + self.name, daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Send a stop, then close the link and join the I/O thread."""
        thread = self._thread
        if thread is None:
            return
        with self._lock:
            self._target = None
            self._stop_requested = True
        self._closing.set()
        thread.join()
        self._thread = None

    def __enter__(self) -> "MotorBridge":
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            log.warning("%s: stopping the car on %s", self.name, exc_type.__name__)
        self.close()

    def send_command(self, speed: float, steer: float) -> None:
        """Request ``speed`` (m/s, forward positive) and bicycle steering angle ``steer`` (rad, left
        positive). Clamped to the vehicle limits. Raises BridgeError if the bridge has failed and
        ValueError (after commanding a stop) for a non-finite value."""
        self._raise_fatal()
        for field, value in (("speed", speed), ("steer", steer)):
            if not math.isfinite(value):
                self.stop()
                raise ValueError(f"{self.name}: command {field} is not finite: {value!r}")
        v_max, s_max = self.vehicle.max_speed_mps, self.vehicle.max_steer_rad
        speed_c, steer_c = clamp(float(speed), -v_max, v_max), clamp(float(steer), -s_max, s_max)
        with self._lock:
            if speed_c != speed or steer_c != steer:
                self.counters["clamped"] += 1
            self.counters["commands"] += 1
            self._target = (speed_c, steer_c, self._clock())

    def stop(self) -> None:
        """Zero speed and centred steering at once; stays stopped until the next send_command."""
        with self._lock:
            self._target = None
            self._stop_requested = True

    def check(self) -> None:
        """Raise if the car cannot be driven now: BridgeError (fatal, from the I/O thread),
        BridgeDisconnectedError (link down, retrying) or BridgeTimeoutError (board silent)."""
        self._raise_fatal()
        if not self._connected:
            raise BridgeDisconnectedError(f"{self.name}: link to the motor board is down")
        if self._holding == "no_status" and self._timed_out:
            raise BridgeTimeoutError(
                f"{self.name}: no valid status from the motor board for {self.params.status_timeout_s:.2f} s"
            )

    def wait_ready(self, timeout: float) -> None:
        """Block until the link is up and the board has sent status; BridgeTimeoutError otherwise."""
        deadline = self._clock() + timeout
        while not self._ready.wait(0.005):
            self._raise_fatal()
            if self._clock() > deadline:
                raise BridgeTimeoutError(
                    f"{self.name}: motor board not ready after {timeout:.2f} s (connected: {self._connected})")
        self._raise_fatal()

    @property
    def odometry(self) -> Optional[Odometry]:
        """Latest odometry, or None before the first status frame."""
        return self._odometry

    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def error(self) -> Optional[BaseException]:
        """The exception that ended the I/O thread, if any."""
        return self._fatal

    @property
    def last_sent(self) -> Optional[SentCommand]:
        return self._last_sent

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # ---------------------------------------------------------------- internals
    def _raise_fatal(self) -> None:
        if self._fatal is not None:
            raise BridgeError(f"{self.name}: motor bridge failed: {self._fatal!r}") from self._fatal

    def _on_odometry(self, odometry: Odometry) -> None:
        self._odometry = odometry
        self._last_status = odometry.timestamp

    def _compute_command(self, now: float) -> Tuple[float, float, str]:
        p = self.params
        with self._lock:
            target = self._target
            last = self._last_status
            if last is None:
                # no status yet on this link: hold; it is a timeout once status_timeout_s has passed
                since = self._connected_since if self._connected_since is not None else now
                silent, overdue = True, now - since > p.status_timeout_s
            else:
                silent = overdue = now - last > p.status_timeout_s
            # the board's state first, a stop request second: a drive loop that asks for a stop on
            # every tick while check() reports the board silent must still see it come back (it
            # did not, for seconds, when the stop was answered before this bookkeeping)
            if silent:
                if overdue and not self._timed_out:
                    self._timed_out = True
                    self.counters["status_timeouts"] += 1
                    log.warning("%s: no valid status from the motor board for %.2f s: car held stopped",
                                self.name, p.status_timeout_s)
                self._holding = "no_status"
                self._ready.clear()
                self._target = None
            else:
                if self._timed_out:
                    log.warning("%s: motor board status is back", self.name)
                self._timed_out = False
                if self._holding == "no_status":
                    # status (back): only a command issued from now on moves the car
                    self._holding = "watchdog"
                    self._target = target = None
                    self._ready.set()
            if self._stop_requested or silent:
                reason = "stop" if self._stop_requested else "no_status"
                self._stop_requested = False
                self._steer_out = 0.0
                return 0.0, 0.0, reason
            if target is None or now - target[2] > p.host_watchdog_s:
                if target is not None:
                    self.counters["watchdog_stops"] += 1
                    log.warning("%s: no command for %.2f s: watchdog stop", self.name, p.host_watchdog_s)
                    self._target = None
                self._steer_out = 0.0
                self._holding = "watchdog"
                return 0.0, 0.0, "watchdog"
            self._holding = None
            speed, steer, _ = target
            dt = p.command_period_s if self._last_tx is None else max(0.0, now - self._last_tx)
            step = self.vehicle.max_steer_rate_radps * dt
            self._steer_out += clamp(steer - self._steer_out, -step, step)
            return speed, self._steer_out, "command"

    def _send_once(self, now: float) -> None:
        speed, steer, reason = self._compute_command(now)
        yaw_rate = yaw_rate_from_steer(speed, steer, self.vehicle.wheelbase_m)
        self._write_command(speed, steer, yaw_rate)
        self._last_tx = now
        self.counters["frames_sent"] += 1
        sent = SentCommand(speed, steer, yaw_rate, now, reason)
        self._last_sent = sent
        self.sent_log.append(sent)

    def _link_lost(self, exc: BaseException) -> None:
        self.counters["disconnects"] += 1
        log.warning("%s: link lost (%s); car stopped, retrying every %.2f s",
                    self.name, exc, self.params.reconnect_interval_s)
        with self._lock:
            self._connected = False
            self._connected_since = None
            self._last_status = None
            self._holding = "no_status"
            self._target = None
            self._steer_out = 0.0
        self._ready.clear()
        self._odometry_reset()
        try:
            self._close_link()
        except Exception as close_exc:  # noqa: BLE001 - closing a dead link may fail any way
            log.debug("%s: closing the lost link: %r", self.name, close_exc)

    def _odometry_reset(self) -> None:
        """Backends with host-side odometry state reset it here after a reconnect."""

    def _try_open(self) -> bool:
        try:
            self._open_link()
        except Exception as exc:  # noqa: BLE001 - any open failure is retried
            self.counters["open_failures"] += 1
            if self.counters["open_failures"] == 1 or self._ever_connected:
                log.warning("%s: cannot open: %s (retrying every %.2f s)",
                            self.name, exc, self.params.reconnect_interval_s)
            return False
        now = self._clock()
        with self._lock:
            self._connected = True
            self._connected_since = now
            self._last_status = None
            self._holding = "no_status"
            self._stop_requested = True  # the first frame on a fresh link is a stop
        if self._ever_connected:
            self.counters["reconnects"] += 1
            log.warning("%s: reconnected", self.name)
        else:
            log.info("%s: connected", self.name)
        self._ever_connected = True
        self._on_link_up()
        return True

    def _io_main(self) -> None:
        p = self.params
        next_tx = 0.0
        try:
            while not self._closing.is_set():
                if not self._connected:
                    if not self._try_open():
                        self._closing.wait(p.reconnect_interval_s)
                        continue
                    next_tx = self._clock()
                try:
                    now = self._clock()
                    if now >= next_tx:
                        self._send_once(now)
                        self._on_tick(now)
                        next_tx += p.command_period_s
                        if next_tx < now:
                            next_tx = now + p.command_period_s
                    self._read(max(0.0, min(next_tx - self._clock(), p.command_period_s)))
                except BridgeDisconnectedError as exc:
                    self._link_lost(exc)
        except BaseException as exc:  # noqa: BLE001 - handed to the caller, never swallowed
            self._fatal = exc
            log.error("%s: I/O thread failed: %r; sending a stop", self.name, exc)
        finally:
            self._shutdown_link()

    def _shutdown_link(self) -> None:
        if self._connected:
            try:
                with self._lock:
                    self._stop_requested = True
                self._send_once(self._clock())
                log.info("%s: stop sent", self.name)
            except Exception as exc:  # noqa: BLE001
                log.error("%s: could not send the final stop: %r", self.name, exc)
            try:
                self._close_link()
            except Exception as exc:  # noqa: BLE001
                log.debug("%s: close: %r", self.name, exc)
            self._connected = False
