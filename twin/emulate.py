"""The twin as the car's devices for anyone's stack: `smartbsp emulate` (docs/twin.md, "Emulated devices").

The HIL rig's hardware side (`twin.hil_rig.TwinHardware`: the twin stepped in real time, its board and
LiDAR callbacks) runs the emulators of `deploy.emulators` on links a user's own driver opens, with
no vehicle side of ours: whatever connects drives the car (velocity or HostCommand frames move the
twin's JetRacer) and sees the world (the RPLIDAR streams the twin's ray-cast scans from wherever
the car is). Devices and links:

  rplidar    an RPLIDAR A1 (SCAN, and EXPRESS_SCAN as Slamtec's SDK asks) on pty | pty:PATH |
             tcp://127.0.0.1:PORT | any pyserial URL or device
  board      the Waveshare JetRacer serial board (0xAA 0x55), on the same links
  can-board  the CAN motor controller (deploy/jetracer_can.dbc) behind an slcan adapter on
             tcp://127.0.0.1:PORT (default), or straight on a python-can bus can:INTERFACE:CHANNEL
"""
import logging
import re
from dataclasses import dataclass
from typing import Any, List, Optional, Sequence, Tuple

import numpy as np

from smartbsp.errors import InputError
from twin.hil import HilConfig
from twin.hil_rig import (
    HilError,
    TwinHardware,
    can_board_emulator,
    close_devices,
    lidar_emulator,
    serial_board_emulator,
)
from twin.sim import Twin, TwinConfig
from twin.world import World

log = logging.getLogger(__name__)

DEVICES = ("rplidar", "board", "can-board")
DEFAULT_LINKS = {"rplidar": "pty", "board": "pty", "can-board": "tcp://127.0.0.1:0"}
_TCP = re.compile(r"^tcp://(127\.0\.0\.1|localhost):(\d{1,5})$")


@dataclass(frozen=True)
class Endpoint:
    device: str
    url: str  # what the host opens: a device path, a pyserial URL, or the python-can bus spec
    spec: str  # the same as `smartbsp drive` takes it (--lidar or --bridge)


def _byte_link(device: str, link: str):
    from deploy.emulators import PtyLink, SerialUrlLink, TcpLink

    if link == "pty" or link.startswith("pty:"):
        return PtyLink(link[4:] or None)
    m = _TCP.match(link)
    if m:
        return TcpLink(m.group(1), _port(device, link, m.group(2)))
    if link.startswith("tcp://"):
        raise InputError(f"--link {link!r} for {device}: tcp links serve the loopback only, tcp://127.0.0.1:PORT")
    if link.startswith("can:"):
        raise InputError(f"--link {link!r}: {device} is a serial device (pty, tcp://127.0.0.1:PORT or a serial URL)")
    return SerialUrlLink(link)


def _port(device: str, link: str, text: str) -> int:
    port = int(text)
    if port > 65535:
        raise InputError(f"--link {link!r} for {device}: port {port} is not in 0..65535")
    return port


class EmulatorRig:
    """The twin stepped in real time behind the emulated devices. ``with EmulatorRig(world,
    [("board", "pty"), ("rplidar", "pty")]) as rig:`` starts them; ``rig.endpoints`` says where to
    connect; ``rig.check()`` raises HilError if the twin or an emulator died. Closing stops the
    twin's car and closes every emulator and bus."""

    def __init__(self, world: World, devices: Sequence[Tuple[str, str]], seed: int = 0,
                 config: Optional[HilConfig] = None):
        kinds = [d for d, _ in devices]
        for kind in kinds:
            if kind not in DEVICES:
                raise InputError("device {!r}: expected {}".format(kind, " | ".join(DEVICES)))
        if len(set(kinds)) != len(kinds) or {"board", "can-board"} <= set(kinds):
            raise InputError(f"devices {' '.join(kinds)}: each at most once, and one motor board (board or can-board)")
        if (world.vehicle or "jetracer") != "jetracer":
            raise InputError(f"{world.name}: the emulated devices are the JetRacer's, "
                             f"the world asks for {world.vehicle!r}")
        self.world = world
        self.devices = list(devices)
        self.seed = seed
        self.config = config or HilConfig()
        self.endpoints: List[Endpoint] = []
        self.hardware: Optional[TwinHardware] = None
        self._twin: Optional[Twin] = None
        self._emulators: List[Any] = []  # closed in reverse order
        self._buses: List[Any] = []

    def __enter__(self) -> "EmulatorRig":
        try:
            self._twin = Twin(self.world, TwinConfig(vehicle="jetracer", timing=self.config.timing),
                              rng=np.random.default_rng(self.seed))
            self.hardware = TwinHardware(self._twin, self.world, self.config).start()
            for device, link in self.devices:
                self.endpoints.append(self._open(device, link))
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _add(self, emulator):
        self._emulators.append(emulator)
        return emulator.start()

    def _open(self, device: str, link: str) -> Endpoint:
        hw, cfg = self.hardware, self.config
        if device == "rplidar":
            lidar = self._add(lidar_emulator(hw, _byte_link(device, link), cfg.lidar_watchdog_s))
            return Endpoint(device, lidar.url, "rplidar://" + lidar.url)
        if device == "board":
            board = self._add(serial_board_emulator(hw, _byte_link(device, link), cfg.board_watchdog_s))
            return Endpoint(device, board.url, "serial://" + board.url)
        return self._open_can_board(link)

    def _open_can_board(self, link: str) -> Endpoint:
        import can

        from deploy.bridge import BridgeSpecError, parse_bridge_spec
        from deploy.emulators import SlcanTcpPeer

        hw, cfg = self.hardware, self.config
        m = _TCP.match(link)
        if m:
            channel = f"smartbsp-emulate-{id(self)}"
            board_bus = can.Bus(interface="virtual", channel=channel)
            self._buses.append(board_bus)
            peer_bus = can.Bus(interface="virtual", channel=channel)
            self._buses.append(peer_bus)
            self._add(can_board_emulator(hw, board_bus, cfg.board_watchdog_s))
            peer = self._add(SlcanTcpPeer(peer_bus, host=m.group(1),
                                          port=_port("can-board", link, m.group(2))))
            return Endpoint("can-board", peer.url, "can:slcan:" + peer.url)
        try:
            _, interface, channel = parse_bridge_spec(link) if link.startswith("can:") else ("", "", "")
        except BridgeSpecError as exc:
            raise InputError(f"--link for can-board: {exc}") from None
        if not interface:
            raise InputError(f"--link {link!r} for can-board: expected tcp://127.0.0.1:PORT (slcan) or "
                             "can:INTERFACE:CHANNEL (a python-can bus)")
        try:
            bus = can.Bus(interface=interface, channel=channel)
        except Exception as exc:  # noqa: BLE001 - python-can raises many kinds for a bus it cannot open
            raise InputError(f"--link {link!r} for can-board: cannot open the bus: {exc}") from None
        self._buses.append(bus)
        self._add(can_board_emulator(hw, bus, cfg.board_watchdog_s))
        return Endpoint("can-board", link, link)

    def check(self) -> None:
        hw = self.hardware
        if hw.error is not None or not hw.alive:
            raise HilError(f"the twin's physics stopped: {hw.error!r}")
        for emulator in self._emulators:
            if emulator.error is not None:
                raise HilError(f"{emulator.device_name} failed: {emulator.error!r}")

    def close(self) -> None:
        if self.hardware is not None:
            self.hardware.command_stop()
        errors = close_devices(self._emulators, self._buses)
        self._emulators, self._buses = [], []
        if self.hardware is not None:
            self.hardware.stop()  # the twin's car ends commanded to a stop
            self.hardware = None
        if self._twin is not None:
            self._twin.close()
            self._twin = None
        if errors:
            raise HilError(f"emulator failed: {errors[0]}") from errors[0]
