"""Device emulators that speak the car's wire protocols, for tests and the twin's hardware-in-the-loop.

- :class:`EmulatedJetRacerBoard`: the Waveshare JetRacer board (serial 0xAA 0x55 protocol);
- :class:`EmulatedCanBoard` and :class:`SlcanTcpPeer`: the CAN motor controller and a loopback
  slcan adapter that bridges a TCP client to a python-can bus;
- :class:`EmulatedRPLidar`: an RPLIDAR A1, answering what Slamtec's SDK asks too (scan modes, express scan).

Each takes its state from a callback and enforces its own watchdog. The serial ones talk over a
:class:`PtyLink` (a pseudo-terminal, optionally behind a stable symlink), a :class:`TcpLink`
(``socket://127.0.0.1:PORT`` for pyserial) or a :class:`SerialUrlLink` (any pyserial URL), and a
:class:`FaultyLink` around any of them injects faults (silence, corruption, drops, latency).
"""
from .can_board import CanBoardCommand, CanBoardState, EmulatedCanBoard, SlcanTcpPeer, follow_command
from .jetracer_board import BoardCommand, EmulatedJetRacerBoard, KinematicBoardModel
from .links import ByteLink, FaultyLink, PtyLink, SerialUrlLink, TcpLink
from .rplidar import EmulatedRPLidar, LidarState

__all__ = [
    "BoardCommand",
    "CanBoardCommand",
    "CanBoardState",
    "EmulatedCanBoard",
    "SlcanTcpPeer",
    "follow_command",
    "ByteLink",
    "EmulatedJetRacerBoard",
    "EmulatedRPLidar",
    "FaultyLink",
    "KinematicBoardModel",
    "LidarState",
    "PtyLink",
    "SerialUrlLink",
    "TcpLink",
]
