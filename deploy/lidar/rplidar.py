"""RPLIDAR A1/A2 driver over any pyserial URL or device (115200 8N1).

``open()``: motor on (DTR low, where the port has DTR: a pty or TCP URL may not, which is logged
and ignored), STOP, flush, GET_INFO, GET_HEALTH (an error status refuses to start), SCAN, check the
scan descriptor, then a reader thread assembles whole scans. ``close()``: STOP, motor off.

A port that fails while scanning (a read raises: USB unplugged, socket closed; or no byte at all
for ``silence_timeout_s``: motor stopped, adapter hung) is closed and reopened the way ``open()``
opens it, every ``reconnect_interval_s``. Meanwhile ``latest_scan`` keeps the last scan (its old
timestamp lets the navigator's scan timeout stop the car). Only when no whole scan has come for
``reconnect_timeout_s`` since the port was lost does the reader fail (``read_scan`` and ``error``
then report it). Protocol garbage is not a lost port: the decoder counts and skips it.
"""
import logging
import math
import time
from dataclasses import dataclass
from typing import Callable, List, Optional

from .protocol import (
    CMD_GET_HEALTH,
    CMD_GET_INFO,
    CMD_SCAN,
    CMD_STOP,
    DESCRIPTOR_LENGTH,
    DESCRIPTOR_SYNC,
    HEALTH_ERROR,
    MODE_MULTIPLE,
    SAMPLE_LENGTH,
    TYPE_HEALTH,
    TYPE_INFO,
    TYPE_SCAN,
    DeviceHealth,
    DeviceInfo,
    SampleDecoder,
    decode_descriptor,
    decode_health,
    decode_info,
    request,
)
from .scan import LaserScan, LidarDisconnectedError, LidarError, LidarTimeoutError, ScanAssembler, ScanSource

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RPLidarParams:
    baudrate: int = 115200
    mount_yaw_rad: float = 0.0  # yaw of the sensor's 0 degree direction in the body frame
    max_range_m: float = math.inf  # returns beyond are NaN
    min_samples: int = 10  # fewer samples in a revolution: dropped as a short scan
    min_returns: int = 1  # fewer returns in a revolution: dropped as blind (the car must not drive on it)
    response_timeout_s: float = 1.0  # for descriptors and single responses
    read_chunk: int = 4096
    reconnect_interval_s: float = 0.5  # between attempts to reopen a lost port
    reconnect_timeout_s: float = 5.0  # no scan this long after the port was lost: the reader fails; 0: at once
    silence_timeout_s: float = 2.0  # no byte at all while scanning for this long: the port is lost; 0: never

    def __post_init__(self):
        if not self.reconnect_interval_s > 0:
            raise ValueError(f"RPLidarParams.reconnect_interval_s must be > 0, got {self.reconnect_interval_s!r}")
        for name in ("reconnect_timeout_s", "silence_timeout_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"RPLidarParams.{name} must be >= 0, got {getattr(self, name)!r}")


class RPLidar(ScanSource):
    """Scans from an RPLIDAR A1/A2 at ``url`` (``/dev/ttyUSB0``, ``socket://127.0.0.1:PORT``, a pty)."""

    def __init__(self, url: str, params: Optional[RPLidarParams] = None,
                 clock: Callable[[], float] = time.monotonic):
        super().__init__(clock)
        self.url = url
        self.name = "rplidar " + url
        self.params = RPLidarParams() if params is None else params
        self.decoder = SampleDecoder()
        self.assembler = ScanAssembler(self.params.mount_yaw_rad, self.params.min_samples,
                                       self.params.max_range_m, self.params.min_returns)
        self.info = None  # type: Optional[DeviceInfo]
        self.health = None  # type: Optional[DeviceHealth]
        self.motor_control = False  # whether DTR worked
        self._ser = None
        self._link_counters = {"disconnects": 0, "reconnect_attempts": 0, "reconnects": 0}
        self._last_data = 0.0  # host time of the last byte read
        self._lost_since = None  # type: Optional[float]  # when the port was lost, until a scan comes again
        self._lost_attempts = 0  # reconnect attempts since then

    @property
    def counters(self) -> dict:
        c = dict(self.decoder.counters)
        c.update(self.assembler.counters)
        c.update(self._link_counters)
        return c

    # -- device
    def _set_motor(self, on: bool) -> None:
        # the A1/A2 USB adapter drives the motor enable from DTR, inverted: DTR low = spinning
        try:
            self._ser.dtr = not on
            self.motor_control = True
        except (OSError, ValueError) as exc:
            self.motor_control = False
            log.info("%s: no motor control through DTR (%s); the motor runs as wired", self.name, exc)

    def _abort_if_closing(self, what: str) -> None:
        # a reconnect attempt in the reader thread gives way to close() at once
        if self._stop.is_set():
            raise LidarError(f"{self.name}: closed while waiting for {what}")

    def _read_exact(self, n: int, what: str) -> bytes:
        deadline = self._clock() + self.params.response_timeout_s
        data = b""
        while len(data) < n:
            self._abort_if_closing(what)
            if self._clock() > deadline:
                raise LidarTimeoutError(
                    f"{self.name}: no {what} within {self.params.response_timeout_s:.2f} s (got {data.hex()})")
            data += self._ser.read(n - len(data))
        return data

    def _read_descriptor(self, expect_type: int, what: str):
        # skip anything before the descriptor (a RESET banner, the tail of an old scan)
        deadline = self._clock() + self.params.response_timeout_s
        window = b""
        while True:
            self._abort_if_closing(what)
            if self._clock() > deadline:
                raise LidarTimeoutError(f"{self.name}: no {what} descriptor within "
                                        f"{self.params.response_timeout_s:.2f} s")
            byte = self._ser.read(1)
            if not byte:
                continue
            window = (window + byte)[-2:]
            if window == DESCRIPTOR_SYNC:
                desc = decode_descriptor(DESCRIPTOR_SYNC + self._read_exact(DESCRIPTOR_LENGTH - 2, what))
                if desc.type != expect_type:
                    raise LidarError(f"{self.name}: {what} descriptor has type 0x{desc.type:02X}, "
                                     f"expected 0x{expect_type:02X}")
                return desc

    def _command(self, cmd: int, expect_type: int, length: int, what: str) -> bytes:
        self._ser.reset_input_buffer()
        self._ser.write(request(cmd))
        desc = self._read_descriptor(expect_type, what)
        if desc.length != length:
            raise LidarError(f"{self.name}: {what} response length {desc.length}, expected {length}")
        return self._read_exact(length, what)

    def _stop_scanning(self) -> None:
        self._ser.write(request(CMD_STOP))
        self._ser.flush()
        time.sleep(0.002)  # the device needs 1 ms after STOP before the next request
        self._ser.reset_input_buffer()

    def get_info(self) -> DeviceInfo:
        return decode_info(self._command(CMD_GET_INFO, TYPE_INFO, 20, "GET_INFO"))

    def get_health(self) -> DeviceHealth:
        return decode_health(self._command(CMD_GET_HEALTH, TYPE_HEALTH, 3, "GET_HEALTH"))

    def _start_device(self) -> None:
        import serial

        try:
            self._ser = serial.serial_for_url(self.url, baudrate=self.params.baudrate, timeout=0.02)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LidarError(f"{self.name}: cannot open: {exc}") from exc
        try:
            self._set_motor(True)
            self._stop_scanning()
            self.info = self.get_info()
            self.health = self.get_health()
            if self.health.status == HEALTH_ERROR:
                raise LidarError(f"{self.name}: device reports health error, code 0x{self.health.error_code:04X}"
                                 " (power-cycle or RESET it)")
            self._ser.write(request(CMD_SCAN))
            desc = self._read_descriptor(TYPE_SCAN, "SCAN")
            if desc.length != SAMPLE_LENGTH or desc.mode != MODE_MULTIPLE:
                raise LidarError(f"{self.name}: SCAN descriptor length {desc.length} mode {desc.mode}, "
                                 f"expected {SAMPLE_LENGTH} / {MODE_MULTIPLE}")
        except BaseException:
            self._ser.close()
            self._ser = None
            raise
        self.decoder.reset()
        self.assembler.reset()
        self._last_data = self._clock()
        log.info("%s: scanning (model %d, firmware %d.%d)", self.name, self.info.model, *self.info.firmware)

    def _read_some(self) -> List[LaserScan]:
        try:
            scans = self._read_port()
        except LidarDisconnectedError as exc:
            self._reconnect(exc)
            return []
        if scans:
            self._lost_since = None  # whole scans again: the outage is over
        return scans

    def _read_port(self) -> List[LaserScan]:
        ser = self._ser
        if ser is None or not ser.is_open:
            raise LidarDisconnectedError(f"{self.name}: port is closed")
        try:
            data = ser.read(max(1, min(ser.in_waiting, self.params.read_chunk)))
        except OSError as exc:  # pyserial's SerialException is an OSError
            raise LidarDisconnectedError(f"{self.name}: read failed: {exc}") from exc
        now = self._clock()
        if not data:
            silence = self.params.silence_timeout_s
            if silence > 0 and now - self._last_data > silence:
                raise LidarDisconnectedError(f"{self.name}: no bytes for {now - self._last_data:.1f} s")
            return []
        self._last_data = now
        samples = self.decoder.feed(data)
        return self.assembler.add(samples, now, self.decoder.counters)

    def _reconnect(self, lost: LidarDisconnectedError) -> None:
        """In the reader thread: close the lost port and reopen it as ``open()`` does, every
        ``reconnect_interval_s``, until it scans again or ``close()`` is called. Raises (the reader
        then fails) once ``reconnect_timeout_s`` has passed since the port was lost with no whole
        scan in between: a port that reopens but stays silent does not reset the clock."""
        p = self.params
        self._link_counters["disconnects"] += 1
        if p.reconnect_timeout_s <= 0:
            raise lost
        if self._lost_since is None:
            self._lost_since = self._clock()
            self._lost_attempts = 0
        self._close_port()
        log.warning("%s: port lost (%s); the last scan is kept while reconnecting every %.2f s for up to %.1f s",
                    self.name, lost, p.reconnect_interval_s, p.reconnect_timeout_s)
        last = lost  # type: BaseException
        while not self._stop.is_set():
            elapsed = self._clock() - self._lost_since
            if elapsed >= p.reconnect_timeout_s:  # also when it reopened before but no scan came since
                log.error("%s: no scan for %.1f s since the port was lost; giving up", self.name, elapsed)
                raise LidarError(
                    f"{self.name}: no scan for {elapsed:.1f} s of reconnecting ({self._lost_attempts} attempts, "
                    f"every {p.reconnect_interval_s:g} s, reconnect_timeout_s {p.reconnect_timeout_s:g}) since "
                    f"{lost}; last error: {last}") from last
            if self._stop.wait(p.reconnect_interval_s):
                return  # close() is waiting for the thread
            self._lost_attempts += 1
            self._link_counters["reconnect_attempts"] += 1
            try:
                self._start_device()
            except (LidarError, OSError) as exc:  # OSError: a write to a port that went again
                last = exc
                log.debug("%s: reconnect attempt %d: %s", self.name, self._lost_attempts, exc)
                continue
            self._link_counters["reconnects"] += 1
            log.warning("%s: reconnected after %.1f s", self.name, self._clock() - self._lost_since)
            return

    def _close_port(self) -> None:
        # no STOP: writing to a dead port may fail or, on a hung adapter, block in flush()
        ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except OSError as exc:
                log.debug("%s: closing the lost port: %r", self.name, exc)

    def _stop_device(self) -> None:
        self._lost_since = None
        if self._ser is None:
            return
        try:
            self._stop_scanning()
            self._set_motor(False)
        except Exception as exc:  # noqa: BLE001 - the port may be gone
            log.debug("%s: stop: %r", self.name, exc)
        finally:
            self._ser.close()
            self._ser = None
