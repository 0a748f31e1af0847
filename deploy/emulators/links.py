"""Byte links an emulated device speaks over: a pty, a loopback TCP port, or a pyserial URL.

Every link can be *unplugged* and *replugged* to emulate a USB device that disappears: the host
side sees an I/O error, and (for :class:`PtyLink` with a ``link_path``, like a udev symlink
``/dev/serial/by-id/...``, and for :class:`TcpLink`) the same name works again after the replug.
Writes never block: bytes written while nobody listens are dropped, as on a real UART.
"""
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
