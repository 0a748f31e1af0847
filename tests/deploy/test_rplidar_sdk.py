"""The emulated RPLIDAR A1 against what Slamtec's SDK asks of it: GET_LIDAR_CONF (scan modes),
GET_SAMPLERATE and EXPRESS_SCAN, each request and answer written by hand from the protocol
(docs/protocols.md), and, if ``SMARTBSP_RPLIDAR_SDK_BIN`` names the folder holding the SDK's
``ultra_simple`` (built from Slamtec's public sources), the SDK streaming from the emulator."""
import os
import re
import signal
import subprocess
import time

import numpy as np
import pytest
import serial
from bridge_testing import wait_until

from deploy.emulators import EmulatedRPLidar, LidarState, PtyLink
from deploy.lidar.protocol import DeviceInfo, encode_capsule, encode_sample, request_with_payload

A1_EXPRESS_RATE = dict(samples_per_rev=400, rev_hz=10.0)  # 4000 samples/s: 250 us a sample


RING_ANGLES = np.linspace(-np.pi, np.pi, 400, endpoint=False)


def _ring(now, range_m=1.0):
    return LidarState(RING_ANGLES, np.full(400, range_m), stamp=now)


def _exchange(port, request: bytes, n: int, timeout: float = 3.0) -> bytes:
    port.reset_input_buffer()
    port.write(request)
    port.timeout = timeout
    return port.read(n)


def _nothing_more(port) -> bool:
    port.timeout = 0.2
    return port.read(1) == b""


@pytest.fixture
def a1():
    with EmulatedRPLidar(PtyLink(), _ring, **A1_EXPRESS_RATE) as emu:
        with serial.Serial(emu.url, 115200, timeout=1.0) as port:
            yield emu, port


# Requests: A5 84 <size> <type u32 LE> [<mode u16 LE>] <checksum = XOR of the bytes before it>.
# Answers: descriptor A5 5A <length u32 LE, mode 0 in bits 30-31> 20, then type u32 and value.
CONF_EXCHANGES = [
    # scan mode count: A5^84^04^70 = 55; answer 2 modes
    ("A5 84 04 70 00 00 00 55", "A5 5A 06 00 00 00 20 70 00 00 00 02 00"),
    # typical scan mode: A5^84^04^7C = 59; answer mode 1 (Express)
    ("A5 84 04 7C 00 00 00 59", "A5 5A 06 00 00 00 20 7C 00 00 00 01 00"),
    # us per sample of mode 1: A5^84^06^71^01 = 57; 250 us * 256 = 64000 = 0x0000FA00
    ("A5 84 06 71 00 00 00 01 00 57", "A5 5A 08 00 00 00 20 71 00 00 00 00 FA 00 00"),
    # max distance of mode 0: A5^84^06^74 = 53; 12 m * 256 = 3072 = 0x00000C00
    ("A5 84 06 74 00 00 00 00 00 53", "A5 5A 08 00 00 00 20 74 00 00 00 00 0C 00 00"),
    # answer type of mode 0 (0x81 samples) and mode 1 (0x82 capsules)
    ("A5 84 06 75 00 00 00 00 00 52", "A5 5A 05 00 00 00 20 75 00 00 00 81"),
    ("A5 84 06 75 00 00 00 01 00 53", "A5 5A 05 00 00 00 20 75 00 00 00 82"),
    # name of mode 1: "Express" NUL-terminated (A5^84^06^7F^01 = 59)
    ("A5 84 06 7F 00 00 00 01 00 59", "A5 5A 0C 00 00 00 20 7F 00 00 00 45 78 70 72 65 73 73 00"),
    # desired rotation: 10 Hz = 600 rpm = 0x0258, pwm 0 (the A1's motor runs from DTR)
    ("A5 84 04 01 00 00 00 24", "A5 5A 08 00 00 00 20 01 00 00 00 58 02 00 00"),
]


@pytest.mark.parametrize("req,answer", CONF_EXCHANGES)
def test_lidar_conf_answers_byte_by_byte(a1, req, answer):
    _, port = a1
    expected = bytes.fromhex(answer)
    assert _exchange(port, bytes.fromhex(req), len(expected)) == expected
    assert _nothing_more(port)


def test_request_encoder_matches_the_hand_written_frame():
    assert request_with_payload(0x84, bytes.fromhex("71000000 0100")) == bytes.fromhex("A584067100000001 0057")
    with pytest.raises(ValueError, match="0x25"):
        request_with_payload(0x25, b"\x00")


def test_bad_checksum_unknown_entry_and_unknown_mode_get_no_answer(a1):
    emu, port = a1
    assert _exchange(port, bytes.fromhex("A5 84 04 70 00 00 00 54"), 1, timeout=0.3) == b""
    assert emu.bad_requests == 1
    # entry 0x7E (not an A1 entry; A5^84^04^7E = 5B) and the mode count asked of mode 2 (not listed)
    assert _exchange(port, bytes.fromhex("A5 84 04 7E 00 00 00 5B"), 1, timeout=0.3) == b""
    assert _exchange(port, bytes.fromhex("A5 84 06 71 00 00 00 02 00 54"), 1, timeout=0.3) == b""
    # still answering
    assert _exchange(port, bytes.fromhex("A5 84 04 70 00 00 00 55"), 13) == bytes.fromhex(CONF_EXCHANGES[0][1])


def test_sample_rate_answer_byte_by_byte(a1):
    _, port = a1
    # A5 59 -> length 4, type 0x15: standard and express sample durations, 250 us = 0x00FA each
    assert _exchange(port, bytes.fromhex("A5 59"), 11) == bytes.fromhex("A5 5A 04 00 00 00 15 FA 00 FA 00")
    assert _nothing_more(port)


# An express capsule of 32 samples at 1000 mm (distance field 1000 << 2 = 0x0FA0, offsets 0):
# each cabin A0 0F A0 0F 00 XORs to 0, so the checksum is the XOR of the start angle bytes.
CABINS_1M = bytes.fromhex("A00FA00F00") * 16
# first capsule: start angle 0 with the new-scan bit (00 80): checksum 0x80 -> A0 | 0, 50 | 8
CAPSULE_FIRST = bytes.fromhex("A0 58 00 80") + CABINS_1M
# second: 32 slots of 0.9 deg = 28.8 deg, q6 = round(1843.2) = 1843 = 0x0733; checksum 0x33 ^ 0x07 = 0x34
CAPSULE_SECOND = bytes.fromhex("A4 53 33 07") + CABINS_1M


def test_capsule_encoder_matches_the_hand_written_bytes():
    assert encode_capsule(0.0, [1000.0] * 32, new_scan=True) == CAPSULE_FIRST
    assert encode_capsule(28.8, [1000.0] * 32, new_scan=False) == CAPSULE_SECOND
    with pytest.raises(ValueError, match="16383"):
        encode_capsule(0.0, [20000.0] * 32, new_scan=False)
    with pytest.raises(ValueError, match="not finite"):  # not OverflowError
        encode_capsule(0.0, [float("inf")] * 32, new_scan=False)
    with pytest.raises(ValueError, match="not finite"):
        encode_sample(False, 10, float("inf"), 100.0)


@pytest.mark.parametrize("mode", [1, 0])  # Express as the SDK asks for it; legacy express (mode 0)
def test_express_scan_streams_capsules_byte_by_byte(a1, mode):
    emu, port = a1
    # A5 82 05 <mode> 00 00 00 00 <checksum>: A5^82^05 = 22, ^ mode
    req = bytes((0xA5, 0x82, 0x05, mode, 0, 0, 0, 0, 0x22 ^ mode))
    data = _exchange(port, req, 7 + 84 * 3, timeout=5.0)
    assert data[:7] == bytes.fromhex("A5 5A 54 00 00 40 82")  # length 84, mode 1 (multiple)
    assert data[7:91] == CAPSULE_FIRST
    assert data[91:175] == CAPSULE_SECOND
    assert data[175:177] == bytes.fromhex("A8 56")  # third: 57.6 deg, q6 3686 = 0x0E66; 0x66 ^ 0x0E = 0x68
    assert emu.scanning and emu.express
    port.write(bytes.fromhex("A5 25"))  # STOP
    wait_until(lambda: not emu.scanning, what="STOP")


def test_firmware_before_1_24_has_no_lidar_conf():
    info = DeviceInfo(24, (1, 20), 5, "00" * 16)
    with EmulatedRPLidar(PtyLink(), _ring, info=info, **A1_EXPRESS_RATE) as emu:
        with serial.Serial(emu.url, 115200, timeout=0.3) as port:
            assert _exchange(port, bytes.fromhex("A5 84 04 70 00 00 00 55"), 1, timeout=0.3) == b""
            assert _exchange(port, bytes.fromhex("A5 59"), 11) == bytes.fromhex("A5 5A 04 00 00 00 15 FA 00 FA 00")


SDK_BIN = os.environ.get("SMARTBSP_RPLIDAR_SDK_BIN", "")


@pytest.mark.skipif(not os.path.isfile(os.path.join(SDK_BIN, "ultra_simple")),
                    reason="SMARTBSP_RPLIDAR_SDK_BIN does not name a folder with Slamtec's ultra_simple")
def test_slamtec_sdk_streams_scans_from_the_emulator(tmp_path):
    """Slamtec's own ultra_simple, unmodified: it asks the scan modes, starts the typical one
    (Express) and prints every sample of every revolution, which must be the emulated world."""
    def world(now):  # 1.5 m ahead (RPLIDAR 270..90 deg through 0), 1.0 m behind
        angles = np.linspace(-np.pi, np.pi, 400, endpoint=False)
        return LidarState(angles, np.where(np.cos(angles) > 0.01, 1.5, 1.0), stamp=now)

    with EmulatedRPLidar(PtyLink(), world, **A1_EXPRESS_RATE) as emu:
        log = tmp_path / "ultra_simple.txt"  # a file, not a pipe nobody reads while it runs
        with open(log, "w") as out_file:
            proc = subprocess.Popen([os.path.join(SDK_BIN, "ultra_simple"), "--channel", "--serial", emu.url,
                                     "115200"], stdout=out_file, stderr=subprocess.STDOUT)
            deadline = time.monotonic() + 20.0  # 11 revolutions printed, however slow the machine
            while log.read_text().count("theta") < 400 * 11 and time.monotonic() < deadline:
                time.sleep(0.2)
            proc.send_signal(signal.SIGINT)  # its own clean exit: STOP, then it returns
            assert proc.wait(timeout=10) == 0
        out = log.read_text()
        assert "Firmware Ver: 1.29" in out, out[:2000]
        samples = re.findall(r"theta: ([\d.]+) Dist: ([\d.]+) Q: (\d+)", out)
        assert len(samples) >= 400 * 10, out[:2000]  # ten whole revolutions at least
        theta = np.array([float(t) for t, _, _ in samples])
        dist = np.array([float(d) for _, d, _ in samples])
        ahead = (theta < 85) | (theta > 275)
        behind = (theta > 95) & (theta < 265)
        assert np.all(dist[ahead] == 1500.0) and np.all(dist[behind] == 1000.0)
        assert len(set(np.round(theta, 1))) >= 399  # every one of the 400 slots, 0.9 deg apart
        assert 0x84 in emu.requests and 0x82 in emu.requests  # the conf path and the express scan
        wait_until(lambda: emu.requests[-1] == 0x25, what="STOP from the SDK at its exit")


def test_nothing_made_after_a_stop_goes_out():
    """A STOP that arrives while a batch of samples is being made (a thread scheduled late makes
    bursts): the batch is dropped, as a real sensor stops at once. Slamtec's SDK closes right after
    STOP, and bytes arriving while it tears down crash it (a bug of its own; docs/protocols.md)."""
    trigger = {}

    def scan_fn(now):
        if emu.samples_sent >= 200 and "sent_before" not in trigger:
            trigger["sent_before"] = emu.samples_sent  # this batch is not counted yet
            port.write(bytes.fromhex("A5 25"))  # STOP, in the middle of making the batch
        return _ring(now)

    emu = EmulatedRPLidar(PtyLink(), scan_fn, live=True, **A1_EXPRESS_RATE)
    with emu, serial.Serial(emu.url, 115200, timeout=1.0) as port:
        port.write(bytes.fromhex("A5 20"))  # SCAN: 5-byte samples after the 7-byte descriptor
        data = b""
        while True:
            chunk = port.read(65536)
            if not chunk:
                break
            data += chunk
        assert emu.error is None and "sent_before" in trigger and not emu.scanning
        assert (len(data) - 7) % 5 == 0
        assert (len(data) - 7) // 5 == trigger["sent_before"] == emu.samples_sent
