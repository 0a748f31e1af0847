"""Scans as UDP datagrams on the loopback, for a LiDAR process the user already runs.

Datagram (little-endian): magic ``b"SBSC"``, version u8 (1), reserved u8, count N u16, the
sender's timestamp float64 (s), then N float32 angles (rad, body frame, counter-clockwise),
N float32 ranges (m, NaN = no return), N uint8 qualities: 16 + 9 N bytes.
"""
import logging
import socket
import struct
import time
from typing import Callable, List, Optional, Tuple

import numpy as np

from .scan import LaserScan, LidarError, ScanSource, make_scan

log = logging.getLogger(__name__)

MAGIC = b"SBSC"
VERSION = 1
_HEADER = struct.Struct("<4sBBHd")
MAX_POINTS = (65507 - _HEADER.size) // 9


def encode_scan_datagram(scan: LaserScan, stamp: Optional[float] = None) -> bytes:
    n = len(scan)
    if n > MAX_POINTS:
        raise ValueError(f"scan of {n} points does not fit one datagram (max {MAX_POINTS})")
    head = _HEADER.pack(MAGIC, VERSION, 0, n, scan.timestamp if stamp is None else stamp)
    return (head + scan.angles.astype("<f4").tobytes() + scan.ranges.astype("<f4").tobytes()
            + scan.quality.astype(np.uint8).tobytes())


def decode_scan_datagram(data: bytes, timestamp: float) -> Tuple[Optional[LaserScan], str]:
    """(scan, "") or (None, reason): reason is one of bad_magic, bad_version, bad_length, bad_values."""
    if len(data) < _HEADER.size or data[:4] != MAGIC:
        return None, "bad_magic"
    magic, version, _, n, _stamp = _HEADER.unpack_from(data)
    if version != VERSION:
        return None, "bad_version"
    if len(data) != _HEADER.size + 9 * n:
        return None, "bad_length"
    off = _HEADER.size
    angles = np.frombuffer(data, "<f4", n, off)
    ranges = np.frombuffer(data, "<f4", n, off + 4 * n)
    quality = np.frombuffer(data, np.uint8, n, off + 8 * n)
    if not np.all(np.isfinite(angles)) or np.any(np.abs(angles) > 4.0):
        return None, "bad_values"
    return make_scan(angles, ranges, quality, timestamp), ""


class UdpScanSource(ScanSource):
    """Receives scan datagrams on ``host:port`` (loopback by default; port 0 picks one, see
    ``.port``). Bad datagrams are dropped and counted by reason in ``counters``."""

    def __init__(self, port: int = 0, host: str = "127.0.0.1", clock: Callable[[], float] = time.monotonic):
        super().__init__(clock)
        self.host, self.port = host, port
        self.name = f"udp://{host}:{port}"
        self.counters = {"datagrams": 0, "bad_magic": 0, "bad_version": 0, "bad_length": 0, "bad_values": 0}
        self._sock = None  # type: Optional[socket.socket]

    def _start_device(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((self.host, self.port))
        except OSError as exc:
            sock.close()
            raise LidarError(f"{self.name}: cannot bind: {exc}") from exc
        sock.settimeout(0.05)
        self._sock = sock
        self.port = sock.getsockname()[1]
        self.name = f"udp://{self.host}:{self.port}"

    def _read_some(self) -> List[LaserScan]:
        try:
            data = self._sock.recv(65536)
        except socket.timeout:
            return []
        self.counters["datagrams"] += 1
        scan, reason = decode_scan_datagram(data, self._clock())
        if scan is None:
            self.counters[reason] += 1
            return []
        return [scan]

    def _stop_device(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()


class UdpScanSender:
    """Sends scans as datagrams to ``host:port`` (for a LiDAR process, or tests)."""

    def __init__(self, port: int, host: str = "127.0.0.1"):
        self.addr = (host, port)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send(self, scan: LaserScan) -> None:
        self._sock.sendto(encode_scan_datagram(scan), self.addr)

    def send_raw(self, data: bytes) -> None:
        self._sock.sendto(data, self.addr)

    def close(self) -> None:
        self._sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
