"""Motor bridges: the car's runtime commands the motors only through these.

``open_bridge(spec)`` builds one from a URL-like spec (see :func:`open_bridge`); every bridge has
``send_command(speed, steer)``, ``stop()``, ``odometry``, ``check()``, ``wait_ready(timeout)`` and
is a context manager that sends a stop when it closes. docs/protocols.md describes the wire formats.
"""
import contextlib
import logging
import os
import signal
import threading
from typing import Iterator, Optional

from smartbsp.vehicle import VehicleParams

from .base import (
    BridgeDisconnectedError,
    BridgeError,
    BridgeParams,
    BridgeSpecError,
    BridgeTimeoutError,
    MotorBridge,
    Odometry,
    SentCommand,
)
from .calibration import BoardCalibration, load_board_calibration
from .serial_bridge import SerialBridge

__all__ = [
    "BoardCalibration",
    "BridgeDisconnectedError",
    "BridgeError",
    "BridgeParams",
    "BridgeSpecError",
    "BridgeTimeoutError",
    "MotorBridge",
    "Odometry",
    "SentCommand",
    "SerialBridge",
    "check_bridge_spec",
    "load_board_calibration",
    "make_bridge",
    "parse_bridge_spec",
    "sigterm_raises",
]

log = logging.getLogger(__name__)

SCHEMES = ("serial", "can")
NET_DEVICES = "/sys/class/net"  # socketcan channels are network interfaces


def parse_bridge_spec(spec: str):
    """Split a bridge spec into ``("serial", url)`` or ``("can", interface, channel)``.

    - ``serial:///dev/ttyACM0``, ``serial:/dev/ttyACM0``, ``serial:loop://``,
      ``serial:socket://127.0.0.1:PORT`` (anything after ``serial:`` is a pyserial URL or device);
    - ``can:INTERFACE:CHANNEL``, a python-can interface and channel: ``can:socketcan:can0``,
      ``can:virtual:ch0``, ``can:slcan:/dev/ttyACM0``, ``can:slcan:socket://127.0.0.1:PORT``.
    """
    scheme, sep, rest = spec.partition(":")
    if not sep or scheme not in SCHEMES:
        raise BridgeSpecError(
            "bridge spec {!r}: unknown scheme {!r}; expected one of {} "
            "(e.g. serial:///dev/ttyACM0, can:socketcan:can0)".format(spec, scheme, ", ".join(SCHEMES))
        )
    if scheme == "serial":
        url = rest[2:] if rest.startswith("///") else rest
        if not url:
            raise BridgeSpecError(f"bridge spec {spec!r}: no serial port or URL after 'serial:'")
        return ("serial", url)
    interface, sep, channel = rest.partition(":")
    if not interface or not sep or not channel:
        raise BridgeSpecError(
            f"bridge spec {spec!r}: expected can:INTERFACE:CHANNEL, e.g. can:socketcan:can0"
        )
    return ("can", interface, channel)


def check_bridge_spec(spec: str, what: Optional[str] = "--bridge") -> str:
    """`spec` if a bridge can be built from it, else BridgeSpecError at once (an InputError): the
    scheme and form (`parse_bridge_spec`), a CAN interface python-can knows, and for socketcan a
    network interface that exists. A serial device that is missing is not refused: the bridge
    waits for it (a USB adapter plugged in late). `smartbsp.validate.argtype(check_bridge_spec)`
    is its argparse type."""
    try:
        parsed = parse_bridge_spec(spec)
    except BridgeSpecError as exc:
        raise BridgeSpecError(f"{what}: {exc}" if what else str(exc)) from None
    if parsed[0] == "can":
        interface, channel = parsed[1], parsed[2]
        problem = None
        try:
            from can.interfaces import VALID_INTERFACES
        except ImportError:
            problem = "CAN bridges need python-can (pip install smartbsp[deploy])"
        else:
            if interface not in VALID_INTERFACES:
                problem = "unknown python-can interface {!r} (known: {})".format(
                    interface, ", ".join(sorted(VALID_INTERFACES)))
            elif interface == "socketcan" and os.path.isdir(NET_DEVICES) and \
                    not os.path.exists(os.path.join(NET_DEVICES, channel)):
                problem = f"no network interface {channel!r} (ip link show; bring it up with ip link set {channel} up)"
        if problem:
            raise BridgeSpecError(f"{what}: bridge spec {spec!r}: {problem}" if what
                                  else f"bridge spec {spec!r}: {problem}")
    return spec


def make_bridge(
    spec: str,
    vehicle: Optional[VehicleParams] = None,
    params: Optional[BridgeParams] = None,
    bitrate: int = 500000,
    calibration: Optional[BoardCalibration] = None,
) -> MotorBridge:
    """A bridge (not yet open: use ``with make_bridge(spec) as bridge:``) for ``spec``
    (see :func:`parse_bridge_spec`). ``bitrate`` is the CAN bit rate where the interface sets it;
    ``calibration`` the serial board's parameters and coefficients (default the vendor's)."""
    parsed = parse_bridge_spec(check_bridge_spec(spec, None))
    if parsed[0] == "serial":
        return SerialBridge(parsed[1], vehicle=vehicle, params=params, calibration=calibration)
    if calibration is not None:
        raise BridgeSpecError(f"bridge spec {spec!r}: a board calibration is for the serial JetRacer board only")
    from .can_bridge import CanBridge  # python-can and cantools only when asked for

    return CanBridge(parsed[1], parsed[2], vehicle=vehicle, params=params, bitrate=bitrate)


class _Terminated(SystemExit):
    """Raised in the main thread on SIGTERM, so that ``with`` blocks unwind and stop the car."""


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """Within this block SIGTERM raises SystemExit(143) in the main thread (the default handler
    kills the process without unwinding, so a bridge's stop would never be sent). Use around the
    drive loop: ``with sigterm_raises(), make_bridge(spec) as bridge: ...``."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        log.warning("SIGTERM: stopping")
        raise _Terminated(128 + signal.SIGTERM)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
