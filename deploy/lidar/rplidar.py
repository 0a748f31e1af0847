"""RPLIDAR A1/A2 driver over any pyserial URL or device (115200 8N1).

``open()``: motor on (DTR low, where the port has DTR: a pty or TCP URL may not, which is logged
and ignored), STOP, flush, GET_HEALTH (an error status refuses to start), SCAN, check the scan
descriptor, then a reader thread assembles whole scans. ``close()``: STOP, motor off.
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
from .scan import LaserScan, LidarError, LidarTimeoutError, ScanAssembler, ScanSource

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RPLidarParams:
    baudrate: int = 115200
    mount_yaw_rad: float = 0.0  # yaw of the sensor's 0 degree direction in the body frame
    max_range_m: float = math.inf  # returns beyond are NaN
    min_samples: int = 10  # fewer samples in a revolution: dropped as a short scan
    response_timeout_s: float = 1.0  # for descriptors and single responses
    read_chunk: int = 4096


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
                                       self.params.max_range_m)
        self.info = None  # type: Optional[DeviceInfo]
        self.health = None  # type: Optional[DeviceHealth]
        self.motor_control = False  # whether DTR worked
        self._ser = None

    @property
    def counters(self) -> dict:
        c = dict(self.decoder.counters)
        c.update(self.assembler.counters)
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

    def _read_exact(self, n: int, what: str) -> bytes:
        deadline = self._clock() + self.params.response_timeout_s
        data = b""
        while len(data) < n:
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
        log.info("%s: scanning (model %d, firmware %d.%d)", self.name, self.info.model, *self.info.firmware)

    def _read_some(self) -> List[LaserScan]:
        ser = self._ser
        data = ser.read(max(1, min(ser.in_waiting, self.params.read_chunk)))
        if not data:
            return []
        samples = self.decoder.feed(data)
        return self.assembler.add(samples, self._clock(), self.decoder.counters)

    def _stop_device(self) -> None:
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
