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
    "make_scan_source", "to_body_angle",
]

from smartbsp.errors import InputError  # noqa: E402


class LidarSpecError(LidarError, InputError):
    """A scan-source spec naming no known source."""


def make_scan_source(spec: str, params=None) -> ScanSource:
    """``rplidar:///dev/ttyUSB0``, ``rplidar:socket://127.0.0.1:PORT`` (any pyserial URL after
    ``rplidar:``) or ``udp://127.0.0.1:PORT``. Not yet open: use it in a ``with`` block."""
    if spec.startswith("rplidar:"):
        rest = spec[len("rplidar:"):]
        url = rest[2:] if rest.startswith("///") else rest
        if url:
            return RPLidar(url, params)
    elif spec.startswith("udp://"):
        host, sep, port = spec[len("udp://"):].rpartition(":")
        if sep and port.isdigit():
            return UdpScanSource(int(port), host or "127.0.0.1")
    raise LidarSpecError(
        f"scan source {spec!r}: expected rplidar:///dev/ttyUSB0, rplidar:socket://HOST:PORT or udp://127.0.0.1:PORT")
