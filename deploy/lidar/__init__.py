"""LiDAR drivers: whole 360-degree scans in the body frame (REP-103) from an RPLIDAR A1/A2 over a
serial port or pyserial URL, or from UDP datagrams on the loopback. docs/protocols.md has the
wire formats."""
from .protocol import DeviceHealth, DeviceInfo, Sample, SampleDecoder, to_body_angle
from .rplidar import RPLidar, RPLidarParams
from .scan import (
    LaserScan,
    LidarDisconnectedError,
    LidarError,
    LidarTimeoutError,
    ScanAssembler,
    ScanSource,
    make_scan,
)
from .udp import UdpScanSender, UdpScanSource, decode_scan_datagram, encode_scan_datagram

__all__ = [
    "DeviceHealth", "DeviceInfo", "LaserScan", "LidarDisconnectedError", "LidarError", "LidarSpecError",
    "LidarTimeoutError",
    "RPLidar", "RPLidarParams", "Sample", "SampleDecoder", "ScanAssembler", "ScanSource",
    "UdpScanSender", "UdpScanSource", "decode_scan_datagram", "encode_scan_datagram", "make_scan",
    "check_scan_spec", "make_scan_source", "parse_scan_spec", "to_body_angle",
]

from typing import Optional  # noqa: E402

from smartbsp.errors import InputError  # noqa: E402


class LidarSpecError(LidarError, InputError):
    """A scan-source spec naming no known source."""


SPEC_FORMS = "rplidar:///dev/ttyUSB0, rplidar:socket://HOST:PORT or udp://127.0.0.1:PORT"


def parse_scan_spec(spec: str, what: Optional[str] = "--lidar"):
    """``("rplidar", url)`` or ``("udp", host, port)`` from a scan-source spec; LidarSpecError (an
    InputError) at once for anything else, a UDP port outside 1-65535 included.
    `smartbsp.validate.argtype(check_scan_spec)` is the argparse type."""
    prefix = f"{what}: " if what else ""
    if spec.startswith("rplidar:"):
        rest = spec[len("rplidar:"):]
        url = rest[2:] if rest.startswith("///") else rest
        if url:
            return ("rplidar", url)
    elif spec.startswith("udp://"):
        host, sep, port = spec[len("udp://"):].rpartition(":")
        if sep and port.isdigit():
            if not 1 <= int(port) <= 65535:
                raise LidarSpecError(f"{prefix}scan source {spec!r}: UDP port must be in 1-65535, got {port}")
            return ("udp", host or "127.0.0.1", int(port))
    raise LidarSpecError(f"{prefix}scan source {spec!r}: expected {SPEC_FORMS}")


def check_scan_spec(spec: str, what: Optional[str] = "--lidar") -> str:
    parse_scan_spec(spec, what)
    return spec


def make_scan_source(spec: str, params=None) -> ScanSource:
    """A scan source for a spec (`parse_scan_spec`). Not yet open: use it in a ``with`` block."""
    parsed = parse_scan_spec(spec, None)
    if parsed[0] == "rplidar":
        return RPLidar(parsed[1], params)
    return UdpScanSource(parsed[2], parsed[1])
