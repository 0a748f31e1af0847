"""The HIL rig: the twin as the JetRacer's hardware, in real time (twin.hil runs the car's drive loop
against it; twin.emulate serves it to anyone's stack).

`TwinHardware` steps the twin's physics in a thread of its own on the wall clock, publishes the
twin's state for the callbacks of the emulated board and LiDAR, and records and judges the run on
the ground truth (twin.outcome). `serial_board_emulator`, `can_board_emulator` and `lidar_emulator`
make the deploy.emulators devices that play the twin; `Emulators` starts a HIL run's set on
pseudo-terminals and a loopback slcan peer; `FaultRig` is what a fault campaign (twin.faults) acts
on. Only the physics thread touches PyBullet; the emulators' callbacks read the state it publishes.
"""
import logging
import math
import os
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Dict, List, Optional, Tuple

import numpy as np

from deploy.emulators.can_board import CanBoardCommand, CanBoardState
from deploy.emulators.jetracer_board import BoardCommand
from deploy.emulators.rplidar import LidarState
from smartbsp.frames import to_child, wrap_angle
from smartbsp.vehicle import steer_from_yaw_rate
from twin.faults import Fault, FaultCampaign
from twin.lidar import beam_angles
from twin.outcome import Judge
from twin.sim import Twin
from twin.world import World

if TYPE_CHECKING:  # twin.hil imports this module; its config is only read here
    from twin.hil import HilConfig

log = logging.getLogger(__name__)

CAN_SPEED_LIMIT_MPS = 3.0  # BoardStatus.wheel_speed's range (deploy/jetracer_can.dbc)
CAN_STATUS_PERIOD_S = 0.02  # BoardStatus's cycle time (deploy/jetracer_can.dbc)


class HilError(RuntimeError):
    """The HIL rig itself failed (an emulator or the physics thread died, the vehicle never came up)."""



@dataclass(frozen=True)
class _State:
    """What the physics thread publishes for the emulators after every control tick."""

    time_s: float
    pose: Tuple[float, float, float]  # world frame, ground truth
    odom: Tuple[float, float, float]  # the same pose in the odometry frame (the start pose is the origin)
    speed: float  # forward speed of the body origin, m/s
    yaw_rate: float
    steer: float  # the applied (rate-limited) bicycle steering angle


class TwinHardware:
    """The twin as the car's hardware: physics stepped in real time in a thread of its own, the
    state callbacks of the emulated board and LiDAR, and the ground-truth record of the run."""

    def __init__(self, twin: Twin, world: World, config: "HilConfig"):
        self.twin = twin
        self.world = world
        self.config = config
        self.limit_s = world.time_limit if config.max_time_s is None else min(world.time_limit, config.max_time_s)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._begin = threading.Event()
        self._finish = threading.Event()
        self.finished = threading.Event()
        self.error: Optional[BaseException] = None
        self._thread: Optional[threading.Thread] = None
        p = twin.lidar.params
        self._angles = beam_angles(p) + p.mount_yaw_rad  # body-frame directions of the twin's beams
        self._command = (0.0, 0.0, time.monotonic())  # speed, steer, when the board last reported it
        self.board_command = (0.0, 0.0)  # the board's effective command, as it last reported it
        self._last_reported: Optional[Tuple[float, float, float]] = None
        self._odom_origin = tuple(world.start)  # the board's odometry frame (a board reset moves it)
        self._encoder: Optional[Tuple[Tuple[float, float, float], float]] = None  # CAN: pose, carry
        self.scans_frozen = False  # fault: the twin's scans stop advancing
        self.board_zero_since: Optional[float] = 0.0  # monotonic time the board's command became zero speed
        self._applied_zero_since: Optional[float] = 0.0  # twin time the physics began applying a zero speed
        self.campaign: Optional[FaultCampaign] = None
        self.lost_time_s = 0.0
        self._state = self._snapshot()
        self._scan = LidarState(self._angles, twin.lidar.scan(self._state.pose), twin.time_s)
        # the run (written by the physics thread only)
        self.t_start: Optional[float] = None
        self.wall_start: Optional[float] = None
        self.wall_end: Optional[float] = None
        self.trajectory: List[Tuple[float, float, float, float]] = []
        self.judge: Optional[Judge] = None
        self.outcome: Optional[str] = None
        self.end_speed_mps = 0.0
        self.max_lag_s = 0.0
        self.scans_cast = 0

    # -- the run, from the supervisor -------------------------------------------------------------
    def start(self) -> "TwinHardware":
        self._thread = threading.Thread(target=self._main, name="hil twin physics", daemon=True)
        self._thread.start()
        return self

    def begin_run(self) -> None:
        """The vehicle side is up: the run clock (trajectory, stuck rule, time limit) starts now."""
        self._begin.set()

    def finish(self) -> None:
        """End the run at the next tick (the vehicle side stopped on its own): judged on the truth."""
        self._finish.set()

    def command_stop(self) -> None:
        with self._lock:
            self._command = (0.0, 0.0, time.monotonic())

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        self.twin.stop()  # whatever the board said last, the twin's car ends commanded to a stop

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def state(self) -> _State:
        return self._state

    # -- emulator callbacks (their threads) -------------------------------------------------------
    def board_state(self, command: BoardCommand, now: float):
        """EmulatedJetRacerBoard's callback: (vx, yaw rate) -> the twin's (speed, steer); the status
        frame carries the twin's pose in the odometry frame and the increments since the last frame."""
        from deploy.bridge.jetracer_protocol import BoardStatus

        steer = steer_from_yaw_rate(command.vx, command.yaw_rate, self.twin.vehicle.params.wheelbase_m)
        self._set_command(command.vx, steer)
        s = self._state
        x, y, yaw = s.odom
        px, py, pyaw = self._last_reported if self._last_reported is not None else s.odom
        self._last_reported = s.odom
        c, sn = math.cos(pyaw), math.sin(pyaw)
        dx, dy = c * (x - px) + sn * (y - py), -sn * (x - px) + c * (y - py)
        track = self.twin.vehicle.params.track_m
        left = int(round((s.speed - s.yaw_rate * track / 2.0) * 1000.0))
        right = int(round((s.speed + s.yaw_rate * track / 2.0) * 1000.0))
        set_l = int(round((command.vx - command.yaw_rate * track / 2.0) * 1000.0))
        set_r = int(round((command.vx + command.yaw_rate * track / 2.0) * 1000.0))
        return BoardStatus(gyro=(0.0, 0.0, s.yaw_rate), accel=(0.0, 0.0, 9.8), angles_deg=(0.0, 0.0, math.degrees(yaw)),
                           x=x, y=y, yaw=yaw, d_x=dx, d_y=dy, d_yaw=wrap_angle(yaw - pyaw),
                           wheel_speed_left=left, wheel_speed_right=right,
                           wheel_setpoint_left=set_l, wheel_setpoint_right=set_r)

    def can_state(self, command: CanBoardCommand, now: float) -> CanBoardState:
        """EmulatedCanBoard's callback, once per status period: (speed, steer) straight to the twin;
        the twin's wheel speed and steering angle back (the host integrates its own odometry).

        The wheel speed is what the board's encoder counts in one status period: the distance the
        twin's car moved since the previous frame over the nominal 20 ms, which is the time step the
        host integrates it over (the frame counter, see CanOdometry). On a loaded machine neither
        the board's thread nor the host keeps to 20 ms and the twin falls behind real time; the
        integral stays the twin's own path whatever the timing (before this, dead reckoning timed
        by the host's clock ran 0.1-0.5 m ahead of the car and a CAN HIL run ended short)."""
        self._set_command(command.speed, command.steer)
        s = self._state
        speed = s.speed
        last = self._encoder
        if last is not None:
            x0, y0, yaw0 = last[0]
            mid = yaw0 + 0.5 * wrap_angle(s.pose[2] - yaw0)
            moved = (s.pose[0] - x0) * math.cos(mid) + (s.pose[1] - y0) * math.sin(mid) + last[1]
            speed = max(-CAN_SPEED_LIMIT_MPS, min(CAN_SPEED_LIMIT_MPS, moved / CAN_STATUS_PERIOD_S))
            carry = moved - speed * CAN_STATUS_PERIOD_S  # beyond the frame's range: reported in the next ones
        else:
            carry = 0.0
        self._encoder = (s.pose, carry)
        return CanBoardState(wheel_speed=speed, steer_angle=s.steer)

    def lidar_state(self, now: float) -> LidarState:
        """EmulatedRPLidar's callback: the twin's latest scan (ranges from the LiDAR, body-frame angles)."""
        return self._scan

    def block_goal(self) -> None:
        """A post appears on the goal, wider than the goal tolerance (the goal cannot be reached)."""
        from twin.world import Circle

        self.twin.add_obstacles([Circle(tuple(self.world.goal), self.world.goal_tolerance + 0.25)])
        self.world = self.twin.world

    def reset_odometry(self) -> None:
        """The serial board rebooted: its odometry restarts from zero at the car's pose now."""
        self._odom_origin = self._state.pose
        self._last_reported = None

    def _set_command(self, speed: float, steer: float) -> None:
        now = time.monotonic()
        with self._lock:
            self._command = (float(speed), float(steer), now)
        if speed != 0.0:
            self.board_zero_since = None
        elif self.board_zero_since is None:
            self.board_zero_since = now  # the board's own clock: when its effective command became a stop
        self.board_command = (float(speed), float(steer))

    # -- the physics thread -----------------------------------------------------------------------
    def _snapshot(self) -> _State:
        tw = self.twin
        pose = tw.pose()
        sx, sy, syaw = self._odom_origin
        odom_xy = to_child(np.array([pose[:2]]), (sx, sy, syaw))[0]
        v, _, w = tw.vehicle.velocity()
        return _State(tw.time_s, pose, (float(odom_xy[0]), float(odom_xy[1]), wrap_angle(pose[2] - syaw)), v, w,
                      float(tw.vehicle.steer))

    def _main(self) -> None:
        tw, cfg = self.twin, self.config
        clock = time.monotonic
        sim0, wall0 = tw.time_s, clock()
        try:
            while not self._stop.is_set():
                with self._lock:
                    speed, steer, stamp = self._command
                if clock() - stamp > cfg.board_watchdog_s + 0.5:  # the board's thread is gone: no stale command
                    speed = steer = 0.0
                tw.command(speed, steer)
                if speed != 0.0:
                    self._applied_zero_since = None
                elif self._applied_zero_since is None:
                    self._applied_zero_since = tw.time_s
                tw.step_control()
                self._state = state = self._snapshot()
                if self._begin.is_set() and self.t_start is None:
                    self._start_run(state)
                # a fresh scan every control tick, not only on the twin's 10 Hz LiDAR ticks: the live
                # emulator takes the latest for every batch of samples it sends (its own 10 Hz revolution
                # on the wall clock), so each sample is at most one control tick old when it goes out
                if not self.scans_frozen:
                    self._scan = LidarState(self._angles, tw.lidar.scan(state.pose), state.time_s)
                    self.scans_cast += 1
                if self.t_start is not None and self.outcome is None:
                    if self.campaign is not None:
                        self.campaign.tick(self._fault_clock(state))
                    self._judge(state)
                ahead = (tw.time_s - sim0) - (clock() - wall0)
                self.max_lag_s = max(self.max_lag_s, -ahead)
                if ahead > 0.0:
                    self._stop.wait(ahead)
                elif ahead < -0.1:  # fell behind real time (a loaded machine): carry on from now
                    log.warning("HIL: the twin fell %.2f s behind real time", -ahead)
                    self.lost_time_s += -ahead  # the wheels did not turn in that time (see can_state)
                    sim0, wall0 = tw.time_s, clock()
        except BaseException as exc:  # noqa: BLE001 - re-raised by the supervisor
            self.error = exc
            log.error("HIL twin physics failed: %r", exc)
        finally:
            self.finished.set()

    def _fault_clock(self, state: _State):
        """What the fault campaign reads at a tick: real time (the emulators' clock) since the run
        began, and the wheels' state. `board_stopped_s`: when the board's command became a stop
        (None while it drives); `braking_s`: how long the twin's physics have applied that stop
        and `stopped`: whether the wheels are at rest (twin time: on a loaded machine the twin
        lags real time, and the braking is the twin's physics, not the wall clock's)."""
        from twin.faults import Tick

        zero = self.board_zero_since
        braking = None if self._applied_zero_since is None else state.time_s - self._applied_zero_since
        return Tick(time.monotonic() - self.wall_start, None if zero is None else zero - self.wall_start,
                    braking, state.speed)

    def _start_run(self, state: _State) -> None:
        self.t_start = state.time_s
        self.wall_start = time.monotonic()
        self.twin.watch_contacts = True
        self.twin.collided_since_check()  # contacts before the start (none: the car stood still) do not count
        cfg = self.config
        self.judge = Judge(self.world, cfg.stuck_time_s, cfg.stuck_progress_m, self.twin.distance_to_goal())

    def _judge(self, state: _State) -> None:
        cfg = self.config
        t = state.time_s - self.t_start
        x, y, yaw = state.pose
        self.trajectory.append((t, x, y, yaw))
        outcome = self.judge(t, state.pose, self.twin.collided_since_check())
        if outcome is None and self._finish.is_set():
            outcome = "stuck"  # the vehicle side stopped short of the goal (or failed)
        if outcome is None:
            wall = time.monotonic() - self.wall_start
            if wall >= self.limit_s:
                outcome = "timeout"
            elif cfg.end_when_settled_s is not None and self.campaign is not None:
                settled = self.campaign.settled_s()
                if settled is not None and wall >= settled + cfg.end_when_settled_s:
                    outcome = "timeout"  # the faults' story is told: cut the run as --max-time would
        if outcome is not None:
            self.outcome = outcome
            self.wall_end = time.monotonic()
            self.end_speed_mps = state.speed
            self.finished.set()



class FaultRig:
    """What the fault campaign acts on and watches: the emulators' fault hooks, the twin, the
    vehicle side. Called from the physics thread."""

    def __init__(self, hw: TwinHardware, emulators: "Emulators", vehicle):
        self.hw, self.emulators, self.vehicle = hw, emulators, vehicle

    def board_watchdog_trips(self) -> int:
        return int(self.emulators.board.watchdog_trips)

    def host_resets_seen(self) -> int:
        """Board resets the car's bridge noticed (serial: its odometry jumped)."""
        bridge = self.vehicle.bridge
        return int(bridge.counters.get("board_resets", 0)) if bridge is not None else 0

    def host_holding(self) -> bool:
        """The car's bridge is holding it stopped (its last frame was not a drive command)."""
        bridge = self.vehicle.bridge
        sent = bridge.last_sent if bridge is not None else None
        return sent is not None and sent.reason != "command"

    def inject(self, fault: Fault, on: bool) -> None:
        em, hw, kind, value = self.emulators, self.hw, fault.kind, fault.value
        motor_link = em.board_link if em.board_link is not None else em.board_bus
        if kind == "lidar-silent":
            em.lidar_link.silent = on
        elif kind == "lidar-unplug":
            em.lidar_link.unplug() if on else em.lidar_link.replug()
        elif kind == "lidar-nan":
            em.lidar.no_returns = on
        elif kind == "lidar-stale":
            hw.scans_frozen = on
        elif kind == "board-silent":
            em.board.silent = on
        elif kind == "board-reset":
            if on:
                em.board.reset(value)
        elif kind == "serial-corrupt":
            em.board_link.corrupt_rate = value if on else 0.0
        elif kind in ("serial-drop", "can-drop"):
            motor_link.drop_rate = value if on else 0.0
        elif kind == "latency":
            motor_link.latency_s = value if on else 0.0
        elif kind == "can-bus-off":
            em.board_bus.bus_off = on
        elif kind == "kill-drive":
            if on:
                self.vehicle.kill()
        elif kind == "goal-unreachable":
            if on:
                hw.block_goal()
        else:  # pragma: no cover - twin.faults.KINDS and this list go together
            raise ValueError(f"no injector for fault {kind!r}")
        log.info("HIL fault %s %s", fault, "injected" if on else "cleared")



# ---------------------------------------------------------------------------------------------
# The emulators


def serial_board_emulator(hw: TwinHardware, link, watchdog_s: float):
    """The twin as the JetRacer's serial board on ``link`` (not started)."""
    from deploy.emulators import EmulatedJetRacerBoard

    return EmulatedJetRacerBoard(link, hw.board_state, watchdog_s=watchdog_s, on_reset=hw.reset_odometry)


def can_board_emulator(hw: TwinHardware, bus, watchdog_s: float):
    """The twin as the CAN motor controller on the python-can ``bus`` (not started)."""
    from deploy.emulators import EmulatedCanBoard

    return EmulatedCanBoard(bus, hw.can_state, watchdog_s=watchdog_s)


def lidar_emulator(hw: TwinHardware, link, watchdog_s: float):
    """The twin's LiDAR as an RPLIDAR A1 on ``link`` (not started): its beams, rate and mount,
    every sample from the latest scan (live)."""
    from deploy.emulators import EmulatedRPLidar

    lp = hw.twin.lidar.params
    return EmulatedRPLidar(link, hw.lidar_state, samples_per_rev=lp.beams, rev_hz=lp.rate_hz, watchdog_s=watchdog_s,
                           mount_yaw_rad=lp.mount_yaw_rad, live=True)


class Emulators:
    """The emulated board (serial or CAN) and RPLIDAR, started, with the specs the car opens."""

    def __init__(self, hw: TwinHardware, config: "HilConfig", seed: int = 0):
        import tempfile

        from deploy.emulators import FaultyLink, PtyLink

        self.devices: List[Any] = []  # closed in reverse order
        self.buses: List[Any] = []
        self.board = None
        self.board_link = self.board_bus = None  # the motor link's fault hooks (FaultyLink / FaultyBus)
        # stable port names (like udev's /dev/serial/by-id links), so an unplugged port comes back as itself
        self._dir = tempfile.TemporaryDirectory(prefix="smartbsp-hil-")
        try:
            if config.bridge == "serial":
                self.board_link = FaultyLink(PtyLink(os.path.join(self._dir.name, "ttyACM0")), seed=seed)
                self.board = self._add(serial_board_emulator(hw, self.board_link, config.board_watchdog_s))
                self.bridge_spec = "serial://" + self.board.url
            else:
                import can

                from deploy.emulators import SlcanTcpPeer
                from deploy.emulators.can_board import FaultyBus

                channel = f"smartbsp-hil-{id(self)}-{time.monotonic_ns()}"
                board_bus = can.Bus(interface="virtual", channel=channel)
                self.buses.append(board_bus)
                peer_bus = can.Bus(interface="virtual", channel=channel)
                self.buses.append(peer_bus)
                self.board_bus = FaultyBus(board_bus, seed=seed)
                self.board = self._add(can_board_emulator(hw, self.board_bus, config.board_watchdog_s))
                peer = self._add(SlcanTcpPeer(peer_bus))
                self.bridge_spec = "can:slcan:" + peer.url  # a USB-CAN adapter on the loopback
            self.lidar_link = FaultyLink(PtyLink(os.path.join(self._dir.name, "ttyUSB0")), seed=seed + 1)
            self.lidar = self._add(lidar_emulator(hw, self.lidar_link, config.lidar_watchdog_s))
            self.lidar_spec = "rplidar://" + self.lidar.url
        except BaseException:
            self.close()
            raise

    def _add(self, device):
        self.devices.append(device)
        return device.start()

    def counters(self) -> Dict[str, int]:
        board = self.board
        out = {"lidar_samples": int(self.lidar.samples_sent)}
        if hasattr(board, "velocity_log"):
            out["board_commands"] = int(len(board.velocity_log))
            out["board_watchdog_trips"] = int(board.watchdog_trips)
        else:
            out["board_commands"] = int(board.commands)
            out["board_watchdog_trips"] = int(board.watchdog_trips)
            out["can_sequence_errors"] = int(board.sequence_errors)
        return out

    def close(self) -> None:
        errors = close_devices(self.devices, self.buses)
        self.devices, self.buses = [], []
        self._dir.cleanup()
        if errors:
            raise HilError(f"HIL emulator failed: {errors[0]}") from errors[0]


def close_devices(devices, buses) -> list:
    """Close the emulated devices (the last opened first), then shut the CAN buses down; every one
    is closed whatever the others do, and their errors are returned for the caller to report."""
    errors = []
    for device in reversed(devices):
        try:
            device.close()
        except Exception as exc:  # noqa: BLE001 - close them all, then report
            errors.append(exc)
    for bus in buses:
        bus.shutdown()
    return errors


