"""CAN motor bridge: messages from deploy/jetracer_can.dbc, encoded with cantools, sent with
python-can on any interface (socketcan, slcan, virtual, ...).

HostCommand (0x100, 20 ms): speed (m/s), steer (rad), counter. HostHeartbeat (0x710, 100 ms).
The controller answers BoardStatus (0x101, 20 ms: wheel speed, steering angle, fault bits) and
BoardHeartbeat (0x711). Odometry is integrated on the host from wheel speed and steering angle
with the bicycle model. Received frames that do not decode are counted in ``rx_counters``.
"""
import logging
import math
import os
import time
from typing import Callable, Optional

from smartbsp.frames import wrap_angle
from smartbsp.vehicle import VehicleParams

from .base import BridgeDisconnectedError, BridgeParams, MotorBridge, Odometry

log = logging.getLogger(__name__)

DBC_PATH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "jetracer_can.dbc")
FAULT_SIGNALS = ("fault_watchdog", "fault_overcurrent", "fault_undervoltage", "fault_overtemp", "fault_sequence")
HEARTBEAT_STATES = {"init": 0, "driving": 1, "stopped": 2, "fault": 3}


# A send that has not gone out after this long is a lost link. Not less: pyserial's socket:// write
# (slcan over TCP) raises "Write timeout" when its timeout has expired by the time the bytes are
# out, so on a loaded machine a thread descheduled for 50 ms turned a frame sent in full into a
# lost link, a reconnect and (before CanOdometry.restart) a pose back at zero (docs/faults.md)
SEND_TIMEOUT_S = 0.25


def load_dbc(path: Optional[str] = None):
    """The cantools database of the JetRacer CAN messages."""
    import cantools

    return cantools.database.load_file(path or DBC_PATH)


def bus_options(interface: str, channel: str, bitrate: int) -> dict:
    """Explicit python-can options per interface (no **kwargs passthrough)."""
    if interface == "virtual":
        return {"receive_own_messages": False}
    if interface == "socketcan":
        return {}  # the bit rate is the kernel's (ip link set can0 type can bitrate ...)
    if interface == "slcan":
        # python-can waits 2 s after opening a serial adapter; a TCP peer needs no wait
        return {"bitrate": bitrate, "sleep_after_open": 0.0 if channel.startswith("socket://") else 2.0}
    return {"bitrate": bitrate}


class CanOdometry:
    """Integrates wheel speed and steering angle (bicycle model, midpoint yaw) into a pose.

    The time step of a BoardStatus frame is the board's, not the host's: its counter steps once
    per status period (20 ms), so ``counter steps x period`` is the time the frame's speed stands
    for, also when the host reads frames late or in bursts (a busy Jetson, a descheduled thread)
    and when frames were lost on the bus. The host's clock only bounds it: a gap longer than
    ``max_gap_s`` (a silent board, a reboot, a counter that wrapped) is not integrated."""

    def __init__(self, wheelbase_m: float, max_gap_s: float = 0.5, period_s: float = 0.02):
        self.wheelbase_m, self.max_gap_s, self.period_s = wheelbase_m, max_gap_s, period_s
        self.reset()

    def reset(self) -> None:
        self.x = self.y = self.yaw = 0.0
        self.restart()

    def restart(self) -> None:
        """A new link: the next frame starts integrating afresh (the gap is not integrated); the
        pose carries on. Zeroing it would put the car back at its start in its own belief, and it
        would drive the whole way to the goal again (seen in HIL after one slcan write timeout)."""
        self._t = None  # type: Optional[float]
        self._counter = None  # type: Optional[int]

    def update(self, speed: float, steer: float, t: float, counter: Optional[int] = None) -> Odometry:
        """One BoardStatus frame received at host time `t`; `counter` is its counter (mod 256),
        None to time the frame by the host's clock."""
        w = speed * math.tan(steer) / self.wheelbase_m
        dt = 0.0
        if self._t is not None and 0.0 <= t - self._t <= self.max_gap_s:
            if counter is None or self._counter is None:
                dt = t - self._t
            else:
                steps = (counter - self._counter) & 0xFF
                dt = steps * self.period_s if steps * self.period_s <= self.max_gap_s else 0.0
        self._t, self._counter = t, counter
        mid = self.yaw + 0.5 * w * dt
        self.x += speed * math.cos(mid) * dt
        self.y += speed * math.sin(mid) * dt
        self.yaw = wrap_angle(self.yaw + w * dt)
        return Odometry(self.x, self.y, self.yaw, speed, w, t)


class CanBridge(MotorBridge):
    """Bridge to a CAN motor controller through python-can ``interface`` and ``channel``."""

    def __init__(
        self,
        interface: str,
        channel: str,
        vehicle: Optional[VehicleParams] = None,
        params: Optional[BridgeParams] = None,
        bitrate: int = 500000,
        dbc_path: Optional[str] = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        super().__init__(vehicle=vehicle, params=params, clock=clock)
        self.interface, self.channel, self.bitrate = interface, channel, bitrate
        self.name = f"can {interface}:{channel}"
        self.db = load_dbc(dbc_path)
        self._cmd = self.db.get_message_by_name("HostCommand")
        self._hb = self.db.get_message_by_name("HostHeartbeat")
        self._status_id = self.db.get_message_by_name("BoardStatus").frame_id
        self._board_hb_id = self.db.get_message_by_name("BoardHeartbeat").frame_id
        self._hb_period = (self._hb.cycle_time or 100) / 1000.0
        self._next_hb = 0.0
        self._counter = 0
        self._hb_counter = 0
        self._bus = None
        status_period = self.db.get_message_by_name("BoardStatus").cycle_time or 20
        self._odom = CanOdometry(self.vehicle.wheelbase_m, period_s=status_period / 1000.0)
        self.board_faults = frozenset()  # type: FrozenSet[str]
        self.board_state = None  # type: Optional[str]
        self.rx_counters = {"status": 0, "heartbeat": 0, "unknown_id": 0, "bad_frame": 0}

    def _open_link(self) -> None:
        import can

        self._bus = can.Bus(interface=self.interface, channel=self.channel,
                            **bus_options(self.interface, self.channel, self.bitrate))

    def _close_link(self) -> None:
        bus, self._bus = self._bus, None
        if bus is not None:
            bus.shutdown()

    def _odometry_reset(self) -> None:
        self._odom.restart()

    def _send(self, message, data: dict) -> None:
        import can

        bus = self._bus
        if bus is None:
            raise BridgeDisconnectedError(f"{self.name}: bus is closed")
        frame = can.Message(arbitration_id=message.frame_id, data=message.encode(data), is_extended_id=False)
        try:
            bus.send(frame, timeout=SEND_TIMEOUT_S)
        except (can.CanError, OSError) as exc:
            raise BridgeDisconnectedError(f"{self.name}: send {message.name} failed: {exc}") from exc

    def _write_command(self, speed: float, steer: float, yaw_rate: float) -> None:
        self._send(self._cmd, {"speed": speed, "steer": steer, "counter": self._counter})
        self._counter = (self._counter + 1) & 0xFF

    def _on_tick(self, now: float) -> None:
        if now < self._next_hb:
            return
        self._next_hb = now + self._hb_period
        sent = self.last_sent
        state = "driving" if sent is not None and sent.reason == "command" else "stopped"
        self._send(self._hb, {"state": HEARTBEAT_STATES[state], "counter": self._hb_counter})
        self._hb_counter = (self._hb_counter + 1) & 0xFF

    def _read(self, timeout: float) -> None:
        import can

        bus = self._bus
        if bus is None:
            raise BridgeDisconnectedError(f"{self.name}: bus is closed")
        deadline = self._clock() + timeout
        while True:
            try:
                msg = bus.recv(timeout=max(0.0, deadline - self._clock()))
            except (can.CanError, OSError) as exc:
                raise BridgeDisconnectedError(f"{self.name}: receive failed: {exc}") from exc
            if msg is None:
                return
            self._handle(msg)
            if self._clock() >= deadline:
                return

    def _handle(self, msg) -> None:
        if msg.is_error_frame or msg.is_remote_frame:
            self.rx_counters["bad_frame"] += 1
            return
        if msg.arbitration_id not in (self._status_id, self._board_hb_id):
            self.rx_counters["unknown_id"] += 1
            return
        try:
            values = self.db.decode_message(msg.arbitration_id, bytes(msg.data), decode_choices=False)
        except Exception:  # noqa: BLE001 - cantools raises several types for short/odd frames
            self.rx_counters["bad_frame"] += 1
            return
        if msg.arbitration_id == self._board_hb_id:
            self.rx_counters["heartbeat"] += 1
            names = {v: k for k, v in HEARTBEAT_STATES.items()}
            self.board_state = names.get(int(values["state"]), "unknown")
            return
        self.rx_counters["status"] += 1
        faults = frozenset(name for name in FAULT_SIGNALS if values[name])
        if faults != self.board_faults:
            if faults:
                log.warning("%s: motor controller reports %s", self.name, ", ".join(sorted(faults)))
            else:
                log.info("%s: motor controller faults cleared", self.name)
            self.board_faults = faults
        self._on_odometry(self._odom.update(float(values["wheel_speed"]), float(values["steer_angle"]),
                                            self._clock(), int(values["counter"])))
