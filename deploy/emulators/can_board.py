"""An emulated CAN motor controller (deploy/jetracer_can.dbc) and a loopback slcan adapter.

:class:`EmulatedCanBoard` sits on any python-can bus, obeys HostCommand, enforces its own
watchdog (no command for ``watchdog_s`` = 1 s: wheels stopped, ``fault_watchdog`` set), checks
the command counter, and sends BoardStatus every 20 ms and BoardHeartbeat every 100 ms with the
state from ``state_fn(command: CanBoardCommand, now) -> CanBoardState``.

:class:`SlcanTcpPeer` speaks the slcan (Lawicel) ASCII protocol to one TCP client on the
loopback, so python-can's ``slcan`` interface can open ``socket://127.0.0.1:PORT``, and relays
frames to and from a python-can bus. ``python -m deploy.emulators.can_board`` runs both in a
process of their own and prints the port.
"""
import argparse
import collections
import logging
import select
import socket
import sys
import threading
import time
from dataclasses import dataclass
from typing import Callable, FrozenSet, Optional

from deploy.bridge.can_bridge import FAULT_SIGNALS, HEARTBEAT_STATES, load_dbc

from .device import EmulatedDevice

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CanBoardCommand:
    speed: float = 0.0
    steer: float = 0.0
    stamp: float = 0.0
    watchdog: bool = False


@dataclass(frozen=True)
class CanBoardState:
    wheel_speed: float = 0.0
    steer_angle: float = 0.0
    faults: FrozenSet[str] = frozenset()


def follow_command(command: CanBoardCommand, now: float) -> CanBoardState:
    """Default state callback: the wheels and the servo do exactly what they are told."""
    return CanBoardState(command.speed, command.steer)


class EmulatedCanBoard(EmulatedDevice):
    device_name = "emulated CAN board"

    def __init__(
        self,
        bus,
        state_fn: Optional[Callable[[CanBoardCommand, float], CanBoardState]] = None,
        watchdog_s: float = 1.0,
        dbc_path: Optional[str] = None,
        clock: Callable[[], float] = time.monotonic,
        on_reset: Optional[Callable[[], None]] = None,
    ):
        super().__init__()
        self.bus = bus
        self.on_reset = on_reset
        self.resets = 0
        self._booting_until = -float("inf")
        self.state_fn = follow_command if state_fn is None else state_fn
        self.watchdog_s = watchdog_s
        self._clock = clock
        self.db = load_dbc(dbc_path)
        self._cmd_id = self.db.get_message_by_name("HostCommand").frame_id
        self._host_hb_id = self.db.get_message_by_name("HostHeartbeat").frame_id
        self._status = self.db.get_message_by_name("BoardStatus")
        self._hb = self.db.get_message_by_name("BoardHeartbeat")
        self.silent = False
        self.commands = 0
        self.counters_seen = []  # type: list
        self.sequence_errors = 0
        self.bad_frames = 0
        self.watchdog_trips = 0
        self.host_state = None  # type: Optional[int]
        self._last = CanBoardCommand()
        self._tripped = True
        self._seq_fault = False
        self._expect = None  # type: Optional[int]

    def reset(self, boot_s: float = 0.3) -> None:
        """Reboot now: the command is lost (the wheels stop), the counters restart, nothing is read
        or sent for ``boot_s``; ``on_reset`` restarts the state callback's own state."""
        self._last = CanBoardCommand()
        self._tripped = True
        self._expect = None
        self._booting_until = self._clock() + boot_s
        self.resets += 1
        if self.on_reset is not None:
            self.on_reset()
        log.info("emulated CAN board: reset (booting for %.2f s)", boot_s)

    @property
    def command(self) -> CanBoardCommand:
        last = self._last
        if self._tripped or self._clock() - last.stamp > self.watchdog_s:
            return CanBoardCommand(0.0, 0.0, last.stamp, watchdog=True)
        return last

    def _handle(self, msg, now: float) -> None:
        if msg.arbitration_id not in (self._cmd_id, self._host_hb_id):
            return
        try:
            values = self.db.decode_message(msg.arbitration_id, bytes(msg.data), decode_choices=False)
        except Exception:  # noqa: BLE001
            self.bad_frames += 1
            return
        if msg.arbitration_id == self._host_hb_id:
            self.host_state = int(values["state"])
            return
        counter = int(values["counter"])
        if self._expect is not None and counter != self._expect:
            self.sequence_errors += 1
            self._seq_fault = True
        self._expect = (counter + 1) & 0xFF
        self.counters_seen.append(counter)
        self.commands += 1
        self._last = CanBoardCommand(float(values["speed"]), float(values["steer"]), now)
        self._tripped = False

    def _send(self, message, data) -> None:
        import can

        self.bus.send(can.Message(arbitration_id=message.frame_id, data=message.encode(data),
                                  is_extended_id=False))

    def _run(self) -> None:
        next_status = next_hb = self._clock()
        status_counter = hb_counter = 0
        try:
            while not self._stop.is_set():
                msg = self.bus.recv(timeout=0.005)
                now = self._clock()
                booting = now < self._booting_until
                while msg is not None:
                    if not booting:  # a rebooting controller hears nothing
                        self._handle(msg, now)
                    msg = self.bus.recv(timeout=0)
                if not self._tripped and now - self._last.stamp > self.watchdog_s:
                    self._tripped = True
                    self.watchdog_trips += 1
                    self._expect = None
                    log.info("emulated CAN board: no command for %.2f s: wheels stopped", self.watchdog_s)
                if now >= next_status:
                    next_status = max(next_status + 0.02, now)
                    cmd = self.command
                    state = self.state_fn(cmd, now)
                    faults = set(state.faults)
                    if cmd.watchdog and cmd.stamp > 0:
                        faults.add("fault_watchdog")
                    if self._seq_fault:
                        faults.add("fault_sequence")
                        self._seq_fault = False
                    data = {"wheel_speed": state.wheel_speed, "steer_angle": state.steer_angle,
                            "counter": status_counter}
                    data.update({name: int(name in faults) for name in FAULT_SIGNALS})
                    if not self.silent and not booting:
                        self._send(self._status, data)
                    status_counter = (status_counter + 1) & 0xFF
                if now >= next_hb:
                    next_hb = max(next_hb + 0.1, now)
                    state = "stopped" if self.command.watchdog else "driving"
                    if not self.silent and not booting:
                        self._send(self._hb, {"state": HEARTBEAT_STATES[state], "counter": hb_counter})
                    hb_counter = (hb_counter + 1) & 0xFF
        except BaseException as exc:  # noqa: BLE001 - re-raised by close()
            self.error = exc
            log.error("emulated CAN board failed: %r", exc)


class FaultyBus:
    """A python-can bus with faults switched on and off while it runs (the HIL fault campaign):
    ``drop_rate`` loses each frame, either way, with this probability; ``latency_s`` holds frames
    either way back this long; ``bus_off`` loses every frame (the controller left the bus after
    too many errors, until it recovers). Wrap the board's bus with it; ``seed`` makes the drops
    repeatable for the same sequence of frames."""

    def __init__(self, bus, seed: int = 0, clock: Callable[[], float] = time.monotonic):
        import random

        self.bus = bus
        self.drop_rate = 0.0
        self.latency_s = 0.0
        self.bus_off = False
        self.counters = {"frames_dropped": 0}
        self._rng = random.Random(seed)
        self._clock = clock
        self._out = collections.deque()  # (due, message) onto the bus
        self._in = collections.deque()  # (due, message) from the bus

    def _lost(self) -> bool:
        lost = self.bus_off or (self.drop_rate > 0.0 and self._rng.random() < self.drop_rate)
        self.counters["frames_dropped"] += int(lost)
        return lost

    def _flush(self) -> None:
        now = self._clock()
        while self._out and self._out[0][0] <= now:
            self.bus.send(self._out.popleft()[1])

    def send(self, msg, timeout=None) -> None:
        self._flush()
        if self._lost():
            return
        if self.latency_s > 0.0 or self._out:
            self._out.append((self._clock() + self.latency_s, msg))
        else:
            self.bus.send(msg, timeout)

    def recv(self, timeout=None):
        """A frame, or None: after ``timeout`` s, or sooner when the one that came was lost."""
        self._flush()
        wait = timeout or 0.0
        if self._in:
            wait = min(wait, max(0.0, self._in[0][0] - self._clock()))
        msg = self.bus.recv(timeout=wait)
        if msg is not None and not self._lost():
            if self.latency_s <= 0.0 and not self._in:
                return msg
            self._in.append((self._clock() + self.latency_s, msg))
        if self._in and self._in[0][0] <= self._clock():
            return self._in.popleft()[1]
        return None

    def shutdown(self) -> None:
        self.bus.shutdown()


class SlcanTcpPeer(EmulatedDevice):
    """A loopback TCP server speaking slcan to one client, relaying frames to/from ``bus``."""

    device_name = "slcan peer"

    def __init__(self, bus, host: str = "127.0.0.1", port: int = 0):
        super().__init__()
        if host not in ("127.0.0.1", "localhost"):
            raise ValueError(f"SlcanTcpPeer serves loopback only, not {host!r}")
        self.bus = bus
        self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._server.bind((host, port))
        self._server.listen(1)
        self.host, self.port = host, self._server.getsockname()[1]
        self._client = None  # type: Optional[socket.socket]
        self._rx = bytearray()
        self.is_open = False
        self.bitrate_code = None  # type: Optional[str]
        self.frames_in = self.frames_out = self.errors = 0

    def _release(self) -> None:
        self.drop_client()
        self._server.close()

    @property
    def url(self) -> str:
        return f"socket://{self.host}:{self.port}"

    def drop_client(self) -> None:
        """Close the client's connection (a USB-CAN adapter pulled out)."""
        if self._client is not None:
            self._client.close()
            self._client = None
        self.is_open = False
        self._rx.clear()

    def _reply(self, data: bytes) -> None:
        if self._client is not None:
            try:
                self._client.sendall(data)
            except OSError:
                self.drop_client()

    def _command(self, line: str) -> bytes:
        import can

        if not line:
            return b"\r"
        op = line[0]
        if op in "OL":
            self.is_open = True
            return b"\r"
        if op == "C":
            self.is_open = False
            return b"\r"
        if op in "Ss":
            self.bitrate_code = line
            return b"\r"
        if op == "V":
            return b"V1013\r"
        if op == "v":
            return b"vEMU\r"
        if op == "N":
            return b"NEMU1\r"
        if op == "F":
            return b"F00\r"
        if op in "ZMmX":
            return b"\r"
        if op in "tTrR" and self.is_open:
            try:
                ext = op in "TR"
                id_len = 8 if ext else 3
                can_id = int(line[1:1 + id_len], 16)
                dlc = int(line[1 + id_len])
                data = b"" if op in "rR" else bytes.fromhex(line[2 + id_len:2 + id_len + 2 * dlc])
                if len(data) != (0 if op in "rR" else dlc) or dlc > 8:
                    raise ValueError("length")
            except ValueError:
                self.errors += 1
                return b"\a"
            self.bus.send(can.Message(arbitration_id=can_id, is_extended_id=ext, is_remote_frame=op in "rR",
                                      dlc=dlc, data=data))
            self.frames_in += 1
            return b"Z\r" if ext else b"z\r"
        self.errors += 1
        return b"\a"

    @staticmethod
    def _format(msg) -> bytes:
        if msg.is_extended_id:
            head = ("R" if msg.is_remote_frame else "T") + f"{msg.arbitration_id:08X}{msg.dlc:d}"
        else:
            head = ("r" if msg.is_remote_frame else "t") + f"{msg.arbitration_id:03X}{msg.dlc:d}"
        body = "" if msg.is_remote_frame else bytes(msg.data).hex().upper()
        return (head + body + "\r").encode()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                watch = [self._server] + ([self._client] if self._client is not None else [])
                ready, _, _ = select.select(watch, [], [], 0.002)
                if self._server in ready:
                    client, _ = self._server.accept()
                    client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    self.drop_client()
                    self._client = client
                elif self._client is not None and self._client in ready:
                    try:
                        data = self._client.recv(4096)
                    except OSError:
                        data = b""
                    if not data:
                        self.drop_client()
                    else:
                        self._rx.extend(data)
                        while b"\r" in self._rx:
                            line, _, rest = bytes(self._rx).partition(b"\r")
                            self._rx[:] = rest
                            self._reply(self._command(line.decode("ascii", "replace").strip()))
                msg = self.bus.recv(timeout=0)
                while msg is not None:
                    if self.is_open and self._client is not None:
                        self._reply(self._format(msg))
                        self.frames_out += 1
                    msg = self.bus.recv(timeout=0)
        except BaseException as exc:  # noqa: BLE001 - re-raised by close()
            self.error = exc
            log.error("slcan peer failed: %r", exc)


def main(argv=None) -> int:
    """Run an emulated CAN board behind a loopback slcan peer until stdin closes or SIGTERM."""
    import signal

    import can

    parser = argparse.ArgumentParser(prog="python -m deploy.emulators.can_board", description=main.__doc__)
    parser.add_argument("--slcan-port", type=int, default=0, help="TCP port on 127.0.0.1 (0: any free)")
    parser.add_argument("--watchdog", type=float, default=1.0, help="board watchdog, s")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    channel = f"emulated-can-{id(parser)}"
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: done.set())
    with can.Bus(interface="virtual", channel=channel) as board_bus, \
            can.Bus(interface="virtual", channel=channel) as peer_bus, \
            EmulatedCanBoard(board_bus, watchdog_s=args.watchdog), \
            SlcanTcpPeer(peer_bus, port=args.slcan_port) as peer:
        sys.stdout.write(f"{peer.port}\n")
        sys.stdout.flush()
        threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
        done.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
