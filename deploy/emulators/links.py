"""Byte links an emulated device speaks over: a pty, a loopback TCP port, or a pyserial URL.

Every link can be *unplugged* and *replugged* to emulate a USB device that disappears: the host
side sees an I/O error, and (for :class:`PtyLink` with a ``link_path``, like a udev symlink
``/dev/serial/by-id/...``, and for :class:`TcpLink`) the same name works again after the replug.
Writes never block: bytes written while nobody listens are dropped, as on a real UART.
"""
import collections
import errno
import logging
import os
import select
import socket
import threading
from typing import Optional

log = logging.getLogger(__name__)

_LOOPBACK = ("127.0.0.1", "::1", "localhost")


class ByteLink:
    """The device side of a serial line."""

    #: what the host opens (a device path or pyserial URL)
    url = ""

    def read(self, max_bytes: int, timeout: float) -> bytes:
        """Up to ``max_bytes``, waiting at most ``timeout`` s; b"" when nothing came or unplugged."""
        raise NotImplementedError

    def write(self, data: bytes) -> int:
        """Write without blocking; returns the bytes accepted (0 when unplugged or nobody reads)."""
        raise NotImplementedError

    def unplug(self) -> None:
        raise NotImplementedError

    def replug(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class PtyLink(ByteLink):
    """A pseudo-terminal: the host opens ``url`` (the slave, or ``link_path`` if given, a symlink
    to it) as a serial port. Linux/macOS only. DTR/RTS ioctls fail on a pty (the host must cope)."""

    def __init__(self, link_path: Optional[str] = None):
        self.link_path = link_path
        self._master = None  # type: Optional[int]
        self._slave = None  # type: Optional[int]
        self.slave_name = ""
        self.replug()

    @property
    def url(self) -> str:  # type: ignore[override]
        return self.link_path or self.slave_name

    def replug(self) -> None:
        import tty

        if self._master is not None:
            return
        master, slave = os.openpty()
        tty.setraw(slave)  # raw until the host configures it (it will, when it opens the port)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self.slave_name = os.ttyname(slave)
        if self.link_path:
            tmp = self.link_path + ".tmp"
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(self.slave_name, tmp)
            os.replace(tmp, self.link_path)
        log.debug("pty %s (%s) plugged", self.slave_name, self.link_path)

    def unplug(self) -> None:
        """Close the pty: the host's reads and writes fail with an I/O error; the symlink goes."""
        if self.link_path and os.path.lexists(self.link_path):
            os.unlink(self.link_path)
        for fd in (self._master, self._slave):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = None

    def read(self, max_bytes: int, timeout: float) -> bytes:
        fd = self._master
        if fd is None:
            select.select([], [], [], timeout)
            return b""
        try:
            ready, _, _ = select.select([fd], [], [], timeout)
            if not ready:
                return b""
            return os.read(fd, max_bytes)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError as exc:
            if exc.errno in (errno.EIO, errno.EBADF):  # no host has the slave open
                return b""
            raise

    def write(self, data: bytes) -> int:
        fd = self._master
        if fd is None:
            return 0
        try:
            return os.write(fd, data)
        except (BlockingIOError, InterruptedError):
            return 0  # nobody reads: the tty buffer is full, drop like a UART would
        except OSError as exc:
            if exc.errno in (errno.EIO, errno.EBADF):
                return 0
            raise

    def close(self) -> None:
        self.unplug()


class TcpLink(ByteLink):
    """A loopback TCP server the host opens as ``socket://127.0.0.1:PORT`` (pyserial URL).

    One client at a time; a new client replaces the old one. ``unplug`` drops the client and
    closes the listening socket (connections are refused) until ``replug`` listens again on the
    same port."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0):
        if host not in _LOOPBACK:
            raise ValueError(f"TcpLink serves loopback only, not {host!r}")
        self.host, self.port = host, port
        self._server = None  # type: Optional[socket.socket]
        self._client = None  # type: Optional[socket.socket]
        self._lock = threading.Lock()
        self._listen()

    def _listen(self) -> None:
        server = socket.socket(socket.AF_INET6 if ":" in self.host else socket.AF_INET, socket.SOCK_STREAM)
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind((self.host, self.port))
        server.listen(1)
        server.setblocking(False)
        self.port = server.getsockname()[1]
        self._server = server

    @property
    def url(self) -> str:  # type: ignore[override]
        return f"socket://{self.host}:{self.port}"

    @property
    def has_client(self) -> bool:
        return self._client is not None

    def _accept(self) -> None:
        try:
            client, _ = self._server.accept()
        except (BlockingIOError, InterruptedError, OSError):
            return
        client.setblocking(False)
        client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        with self._lock:
            if self._client is not None:
                self._client.close()
            self._client = client

    def read(self, max_bytes: int, timeout: float) -> bytes:
        watch = [s for s in (self._server, self._client) if s is not None]
        if not watch:
            select.select([], [], [], timeout)
            return b""
        try:
            ready, _, _ = select.select(watch, [], [], timeout)
        except (OSError, ValueError):
            return b""
        if self._server is not None and self._server in ready:
            self._accept()
        client = self._client
        if client is None or client not in ready:
            return b""
        try:
            data = client.recv(max_bytes)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            data = b""
        if not data:  # the host closed the port
            self._drop_client()
        return data

    def write(self, data: bytes) -> int:
        client = self._client
        if client is None:
            return 0
        try:
            return client.send(data)
        except (BlockingIOError, InterruptedError):
            return 0
        except OSError:
            self._drop_client()
            return 0

    def _drop_client(self) -> None:
        with self._lock:
            if self._client is not None:
                self._client.close()
            self._client = None

    def unplug(self) -> None:
        """Drop the client and stop listening: connecting is refused until ``replug``."""
        self._drop_client()
        server, self._server = self._server, None
        if server is not None:
            server.close()

    def replug(self) -> None:
        if self._server is None:
            self._listen()

    def close(self) -> None:
        self.unplug()


class SerialUrlLink(ByteLink):
    """Any pyserial URL or device, for an emulator on the far end of a real cable or a null modem."""

    def __init__(self, url: str, baudrate: int = 115200):
        self._url, self.baudrate = url, baudrate
        self._ser = None
        self.replug()

    @property
    def url(self) -> str:  # type: ignore[override]
        return self._url

    def replug(self) -> None:
        import serial

        if self._ser is None:
            self._ser = serial.serial_for_url(self._url, baudrate=self.baudrate, timeout=0, write_timeout=0)

    def unplug(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            ser.close()

    def read(self, max_bytes: int, timeout: float) -> bytes:
        ser = self._ser
        if ser is None:
            select.select([], [], [], timeout)
            return b""
        ser.timeout = timeout
        return ser.read(max(1, min(max_bytes, ser.in_waiting)))

    def write(self, data: bytes) -> int:
        import serial

        ser = self._ser
        if ser is None:
            return 0
        try:
            return ser.write(data) or 0
        except serial.SerialTimeoutException:
            return 0

    def close(self) -> None:
        self.unplug()


class FaultyLink(ByteLink):
    """Another link with faults that can be switched on and off while the device runs (the HIL
    fault campaign, docs/faults.md). Each fault acts on the bytes as a bad cable or adapter would:

    - ``silent``: the device's writes are dropped (it still reads: a broken TX line);
    - ``corrupt_rate``: each byte, either way, is replaced by a different random byte with this
      probability (line noise);
    - ``drop_rate``: each write of the device (an emulator writes a whole frame, or a batch of
      frames, at a time) and each chunk read from the host is lost with this probability;
    - ``latency_s``: bytes either way are held back this long (a slow USB hub, a busy adapter);
    - ``unplug()``/``replug()``: the wrapped link's own.

    ``seed`` makes the random faults repeatable for the same sequence of reads and writes."""

    def __init__(self, inner: ByteLink, seed: int = 0, clock=None):
        import random
        import time

        self.inner = inner
        self.silent = False
        self.corrupt_rate = 0.0
        self.drop_rate = 0.0
        self.latency_s = 0.0
        self.counters = {"bytes_corrupted": 0, "chunks_dropped": 0, "writes_silenced": 0}
        self._rng = random.Random(seed)
        self._clock = clock or time.monotonic
        self._out = collections.deque()  # (due, bytes) to the host
        self._in = collections.deque()  # (due, bytes) from the host

    @property
    def url(self) -> str:  # type: ignore[override]
        return self.inner.url

    def _damage(self, data: bytes) -> Optional[bytes]:
        """The bytes after drop and corruption: None when lost."""
        if self.drop_rate > 0.0 and self._rng.random() < self.drop_rate:
            self.counters["chunks_dropped"] += 1
            return None
        if self.corrupt_rate > 0.0:
            out = bytearray(data)
            for i in range(len(out)):
                if self._rng.random() < self.corrupt_rate:
                    out[i] ^= self._rng.randrange(1, 256)
                    self.counters["bytes_corrupted"] += 1
            data = bytes(out)
        return data

    def _flush(self) -> None:
        now = self._clock()
        while self._out and self._out[0][0] <= now:
            self.inner.write(self._out.popleft()[1])  # what the inner link cannot take is lost, as on a UART

    def write(self, data: bytes) -> int:
        self._flush()
        if self.silent:
            self.counters["writes_silenced"] += 1
            return len(data)
        damaged = self._damage(data)
        if damaged is None:
            return len(data)
        if self.latency_s > 0.0 or self._out:  # behind bytes already held back: keep the order
            self._out.append((self._clock() + self.latency_s, damaged))
            return len(data)
        return self.inner.write(damaged)

    def read(self, max_bytes: int, timeout: float) -> bytes:
        self._flush()
        if self.latency_s <= 0.0 and not self._in:
            data = self.inner.read(max_bytes, timeout)
            return (self._damage(data) or b"") if data else b""
        # held back: wait no longer than the next byte is due, so the caller's loop keeps its pace
        if self._in:
            timeout = min(timeout, max(0.0, self._in[0][0] - self._clock()))
        data = self.inner.read(max_bytes, timeout)
        if data:
            damaged = self._damage(data)
            if damaged:
                self._in.append((self._clock() + self.latency_s, damaged))
        now = self._clock()
        out = bytearray()
        while self._in and self._in[0][0] <= now and len(out) < max_bytes:
            out += self._in.popleft()[1]
        return bytes(out)

    def unplug(self) -> None:
        self._out.clear()
        self._in.clear()
        self.inner.unplug()

    def replug(self) -> None:
        self.inner.replug()

    def close(self) -> None:
        self.unplug()
        self.inner.close()
