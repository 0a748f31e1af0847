"""RPLIDAR protocol against hand-written bytes, a fuzzed sample decoder, and the driver end to end
against the emulated RPLIDAR; the UDP scan source."""
import math
import re
import threading
import time

import numpy as np
import pytest
from bridge_testing import wait_until
from hypothesis import given, settings
from hypothesis import strategies as st

from deploy.emulators import EmulatedRPLidar, LidarState, PtyLink, TcpLink
from deploy.lidar import (
    LidarError,
    LidarSpecError,
    LidarTimeoutError,
    RPLidar,
    RPLidarParams,
    SampleDecoder,
    ScanAssembler,
    UdpScanSender,
    UdpScanSource,
    encode_scan_datagram,
    make_scan,
    make_scan_source,
    to_body_angle,
)
from deploy.lidar.protocol import (
    CMD_GET_HEALTH,
    CMD_SCAN,
    CMD_STOP,
    SCAN_DESCRIPTOR,
    DeviceHealth,
    decode_descriptor,
    encode_sample,
    request,
)
from smartbsp.errors import InputError

# Hand-written from the protocol description:
# start sample, quality 15, angle 90.0 deg (q6 = 5760 = 0b10110100_0000000), 1000.0 mm (q2 4000 = 0x0FA0)
# byte0 = 15 << 2 | 0b01 = 0x3D; byte1 = (5760 & 0x7F) << 1 | 1 = 0x01; byte2 = 5760 >> 7 = 45 = 0x2D
SAMPLE_START = bytes([0x3D, 0x01, 0x2D, 0xA0, 0x0F])
# not a start, quality 63, angle 359.984375 deg (q6 23039 = 0x59FF), no return (0)
# byte0 = 63 << 2 | 0b10 = 0xFE; byte1 = (0x7F << 1) | 1 = 0xFF; byte2 = 23039 >> 7 = 179 = 0xB3
SAMPLE_LAST = bytes([0xFE, 0xFF, 0xB3, 0x00, 0x00])


def test_requests_and_scan_descriptor_byte_by_byte():
    assert request(CMD_STOP) == b"\xa5\x25"
    assert request(CMD_SCAN) == b"\xa5\x20"
    assert request(CMD_GET_HEALTH) == b"\xa5\x52"
    # length 5, mode 1 (multiple): 0x40000005 little-endian, type 0x81
    assert SCAN_DESCRIPTOR == bytes([0xA5, 0x5A, 0x05, 0x00, 0x00, 0x40, 0x81])
    d = decode_descriptor(SCAN_DESCRIPTOR)
    assert (d.length, d.mode, d.type) == (5, 1, 0x81)
    assert decode_descriptor(b"\xa5\x5b\x05\x00\x00\x40\x81") is None


def test_samples_byte_by_byte():
    assert encode_sample(True, 15, 90.0, 1000.0) == SAMPLE_START
    assert encode_sample(False, 63, 359.984375, 0.0) == SAMPLE_LAST
    dec = SampleDecoder(lock_samples=1)
    a, b = dec.feed(SAMPLE_START + SAMPLE_LAST)
    assert (a.start, a.quality, a.angle_deg, a.distance_mm) == (True, 15, 90.0, 1000.0)
    assert (b.start, b.quality, b.angle_deg, b.distance_mm) == (False, 63, 359.984375, 0.0)


def test_body_frame_is_counter_clockwise():
    # RPLIDAR 90 deg clockwise = the sensor's right = -pi/2 in REP-103
    assert to_body_angle(90.0) == pytest.approx(-math.pi / 2)
    assert to_body_angle(270.0) == pytest.approx(math.pi / 2)
    assert to_body_angle(0.0, mount_yaw_rad=math.pi) == pytest.approx(-math.pi)


def test_bad_samples_are_skipped_and_counted_by_reason():
    both_flags = bytes([0x3F]) + SAMPLE_START[1:]  # S == not-S
    no_check = bytes([SAMPLE_START[0], 0x00]) + SAMPLE_START[2:]
    big_angle = bytes([0x3D, 0x01, 0xB4, 0x00, 0x00])  # q6 = 180 << 7 = 23040 = 360 deg
    good = [encode_sample(False, 10, a, 1000.0) for a in (1.0, 2.0, 3.0)]
    for bad, reason in ((both_flags, "bad_start_flag"), (no_check, "bad_check_bit"),
                        (big_angle, "bad_angle")):
        dec = SampleDecoder()
        out = dec.feed(b"".join(good) + bad + b"".join(good))
        assert [s.angle_deg for s in out] == [1.0, 2.0, 3.0] * 2, reason
        assert dec.counters[reason] >= 1
        assert dec.counters["samples"] == 6 and dec.buffered == 0
        assert dec.counters["resync_bytes"] == 5


def test_a_misaligned_stream_relocks_on_the_real_samples():
    good = b"".join(encode_sample(k == 0, 10, k * 10.0, 1234.0) for k in range(20))
    dec = SampleDecoder()
    out = dec.feed(good[2:])  # joined mid-sample
    assert [s.angle_deg for s in out] == [k * 10.0 for k in range(1, 20)]
    assert dec.counters["resync_bytes"] == 3


def test_assembler_builds_sorted_body_frame_scans_with_nan():
    asm = ScanAssembler(min_samples=2)
    dec = SampleDecoder()
    stream = encode_sample(False, 5, 10.0, 500.0)  # before the first start: dropped
    stream += encode_sample(True, 10, 0.0, 1000.0) + encode_sample(False, 10, 90.0, 2000.0)
    stream += encode_sample(False, 10, 180.0, 0.0) + encode_sample(False, 10, 270.0, 4000.0)
    stream += encode_sample(True, 10, 0.0, 1000.0)  # closes the scan
    scans = asm.add(dec.feed(stream), 1.0)
    assert len(scans) == 1 and asm.counters["partial_scans"] == 1
    s = scans[0]
    assert np.all(np.diff(s.angles) > 0)
    expected = {0.0: 1.0, -math.pi / 2: 2.0, -math.pi: math.nan, math.pi / 2: 4.0}
    for a, r in zip(s.angles, s.ranges):
        key = min(expected, key=lambda k: abs(k - a))
        assert a == pytest.approx(key, abs=1e-6)
        assert (math.isnan(r) and math.isnan(expected[key])) or r == pytest.approx(expected[key])
    assert asm.counters["invalid_distance"] == 1
    with pytest.raises(ValueError):
        s.ranges[0] = 1.0  # read-only


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600), st.integers(1, 40))
def test_fuzz_sample_decoder_never_raises(data, chunk):
    dec, asm = SampleDecoder(), ScanAssembler(min_samples=1)
    total = 0
    for i in range(0, len(data), chunk):
        samples = dec.feed(data[i:i + chunk])
        for s in samples:
            assert 0.0 <= s.angle_deg < 360.0 and 0 <= s.quality <= 63
        total += len(samples)
        for scan in asm.add(samples, 0.0):
            assert np.all((scan.angles >= -math.pi) & (scan.angles < math.pi))
    assert total * 5 + dec.counters["resync_bytes"] + dec.buffered == len(data)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.integers(0, 63), st.floats(0, 359.98), st.floats(0, 16000)),
                min_size=3, max_size=40),
       st.binary(max_size=12), st.integers(0, 4))
def test_fuzz_real_samples_after_garbage_are_recovered(samples, junk, cut):
    good = [encode_sample(*s) for s in samples]
    stream = junk + b"".join(good)
    stream = stream[: len(stream) - cut]  # a truncated tail
    dec = SampleDecoder()
    out = dec.feed(stream)
    # without garbage every sample comes out, in order, except up to two at the very end that wait
    # in the buffer for the bytes confirming the lock; after garbage the decoder re-locks within
    # a few samples and from there on returns the real stream
    expect = [encode_sample(*s) for s in samples[: len(samples) - (1 if cut else 0)]]
    got = [encode_sample(s.start, s.quality, s.angle_deg, s.distance_mm) for s in out]
    if not junk:
        assert got == expect[: len(got)] and len(got) >= len(expect) - 2
    m = len(expect) - len(junk) - 8
    if m > 0:
        run = expect[-(m + 2):-2]
        assert any(got[i:i + len(run)] == run for i in range(len(got) - len(run) + 1))


def _ring_world(radius=2.0, n=720, blocked=None):
    angles = np.linspace(-math.pi, math.pi, n, endpoint=False)
    ranges = np.full(n, radius)
    if blocked is not None:
        ranges[np.abs(angles - blocked) < 0.2] = np.inf  # no return there
    return angles, ranges


@pytest.fixture
def fresh_state():
    angles, ranges = _ring_world(blocked=math.pi / 2)  # nothing on the left
    ranges = ranges.copy()
    ranges[np.abs(angles) < 0.1] = 0.5  # an obstacle straight ahead
    return lambda now: LidarState(angles, ranges, stamp=now)


@pytest.mark.parametrize("kind", ["pty", "tcp"])
def test_driver_against_emulator_gives_whole_scans_in_body_frame(kind, fresh_state):
    link = PtyLink() if kind == "pty" else TcpLink()
    with EmulatedRPLidar(link, fresh_state, samples_per_rev=180, rev_hz=25.0) as emu:
        with RPLidar(emu.url) as lidar:
            scan = lidar.read_scan(timeout=2.0)
            scan = lidar.read_scan(timeout=2.0)
            assert len(scan) == 180
            assert lidar.info.model == 24 and lidar.health == DeviceHealth(0, 0)
            ahead = np.abs(scan.angles) < 0.05
            assert np.allclose(scan.ranges[ahead], 0.5, atol=1e-3)
            left = np.abs(scan.angles - math.pi / 2) < 0.1
            assert np.all(np.isnan(scan.ranges[left]))
            right = np.abs(scan.angles + math.pi / 2) < 0.1
            assert np.allclose(scan.ranges[right], 2.0, atol=1e-3)
            assert lidar.counters["samples"] >= 360 and lidar.counters["scans"] >= 2
        assert emu.requests[:1] == [CMD_STOP] and CMD_SCAN in emu.requests
        wait_until(lambda: emu.requests[-1] == CMD_STOP, what="STOP on close")
        assert not emu.scanning


def test_pty_has_no_dtr_and_the_driver_copes(fresh_state):
    with EmulatedRPLidar(PtyLink(), fresh_state, samples_per_rev=90, rev_hz=40.0) as emu:
        with RPLidar(emu.url) as lidar:
            lidar.read_scan(timeout=2.0)
            assert lidar.motor_control is False


def test_garbage_mid_stream_is_counted_and_scans_continue(fresh_state):
    with EmulatedRPLidar(PtyLink(), fresh_state, samples_per_rev=120, rev_hz=40.0) as emu:
        with RPLidar(emu.url) as lidar:
            lidar.read_scan(timeout=2.0)
            emu.inject(bytes([0x00, 0x13, 0xFF, 0x3F, 0x00, 0x07]))
            emu.inject(b"\x00\x00\x00")
            for _ in range(3):
                scan = lidar.read_scan(timeout=2.0)
            assert lidar.decoder.counters["resync_bytes"] > 0
            assert len(scan) == 120
            ahead = np.abs(scan.angles) < 0.05
            assert np.allclose(scan.ranges[ahead], 0.5, atol=1e-3)


def _freezable_ring():
    """A ring world whose state stops ageing while clock["frozen"] (the emulator then falls silent)."""
    angles, ranges = _ring_world()
    clock = {"stamp": 0.0, "frozen": False}

    def scan_fn(now):
        if not clock["frozen"]:
            clock["stamp"] = now
        return LidarState(angles, ranges, clock["stamp"])

    return clock, scan_fn


def test_stalled_state_pauses_samples_then_resumes():
    clock, scan_fn = _freezable_ring()

    with EmulatedRPLidar(PtyLink(), scan_fn, samples_per_rev=90, rev_hz=40.0, watchdog_s=0.1) as emu:
        with RPLidar(emu.url) as lidar:
            lidar.read_scan(timeout=2.0)
            clock["frozen"] = True
            wait_until(lambda: emu.stalled, what="emulator watchdog")
            with pytest.raises(LidarTimeoutError, match="rplidar"):
                lidar.read_scan(timeout=0.1)
                lidar.read_scan(timeout=0.1)
            clock["frozen"] = False
            lidar.read_scan(timeout=2.0)
            assert not emu.stalled


@pytest.mark.parametrize("live", [False, True])
def test_live_emulator_sends_each_sample_with_the_state_of_its_moment(live):
    """A world receding at 1 m/s: once per revolution, a scan has one range throughout; live, its
    ranges grow over the revolution (0.1 s at 10 Hz), as a spinning head measures them in turn."""
    angles = np.linspace(-math.pi, math.pi, 90, endpoint=False)
    t0 = time.monotonic()

    def scan_fn(now):
        return LidarState(angles, np.full(90, 1.0 + (now - t0)), stamp=now)

    with EmulatedRPLidar(PtyLink(), scan_fn, samples_per_rev=90, rev_hz=10.0, live=live) as emu:
        with RPLidar(emu.url) as lidar:
            lidar.read_scan(timeout=2.0)
            scan = lidar.read_scan(timeout=2.0)
    spread = np.nanmax(scan.ranges) - np.nanmin(scan.ranges)
    if live:
        assert spread > 0.02  # the samples of one scan carry different moments of the world
    else:
        assert spread < 1e-3  # one moment per revolution


def test_port_that_disappears_surfaces_as_lidar_error_with_reconnecting_off(fresh_state):
    link = PtyLink()
    with EmulatedRPLidar(link, fresh_state, samples_per_rev=90, rev_hz=40.0) as emu:
        lidar = RPLidar(emu.url, RPLidarParams(reconnect_timeout_s=0.0))
        with lidar:
            lidar.read_scan(timeout=2.0)
            link.unplug()
            with pytest.raises(LidarError, match="rplidar") as info:
                for _ in range(50):
                    lidar.read_scan(timeout=0.5)
            assert not isinstance(info.value, LidarTimeoutError)
            assert lidar.counters["disconnects"] == 1 and lidar.counters["reconnect_attempts"] == 0


# Reconnecting: the links unplug and replug under the same name (a pty behind a stable symlink, as
# udev's /dev/serial/by-id/... is, or the same loopback TCP port), as a USB adapter re-enumerates.
FAST_RECONNECT = dict(reconnect_interval_s=0.05, reconnect_timeout_s=2.0)


def _link(kind, tmp_path):
    return PtyLink(str(tmp_path / "ttyUSB0")) if kind == "pty" else TcpLink()


def _lidar_threads(lidar):
    return [t for t in threading.enumerate() if t.name == "lidar " + lidar.name and t.is_alive()]


@pytest.mark.parametrize("kind", ["pty", "tcp"])
def test_scans_resume_after_the_port_comes_back(kind, tmp_path, fresh_state):
    link = _link(kind, tmp_path)
    with EmulatedRPLidar(link, fresh_state, samples_per_rev=90, rev_hz=40.0) as emu:
        with RPLidar(emu.url, RPLidarParams(**FAST_RECONNECT)) as lidar:
            lidar.read_scan(timeout=2.0)
            link.unplug()
            wait_until(lambda: lidar.counters["disconnects"] == 1, what="the loss noticed")
            kept = lidar.latest_scan
            wait_until(lambda: lidar.counters["reconnect_attempts"] >= 2, what="reconnect attempts")
            assert lidar.latest_scan is kept and lidar.error is None  # the last scan stays, getting old
            t_replug = time.monotonic()
            link.replug()
            wait_until(lambda: lidar.latest_scan.timestamp > t_replug, what="a scan after the replug")
            scan = lidar.read_scan(timeout=2.0)
            assert scan.timestamp > kept.timestamp and len(scan) == 90
            assert np.allclose(scan.ranges[np.abs(scan.angles) < 0.05], 0.5, atol=1e-3)
            c = lidar.counters
            assert (c["disconnects"], c["reconnects"]) == (1, 1) and c["reconnect_attempts"] >= 2
            assert lidar.error is None
        assert emu.requests.count(CMD_SCAN) == 2  # started again the way open() starts it


def test_a_port_that_never_comes_back_fails_naming_it_after_the_timeout(tmp_path, fresh_state):
    link = _link("pty", tmp_path)
    with EmulatedRPLidar(link, fresh_state, samples_per_rev=90, rev_hz=40.0) as emu:
        with RPLidar(emu.url, RPLidarParams(reconnect_interval_s=0.05, reconnect_timeout_s=0.4)) as lidar:
            lidar.read_scan(timeout=2.0)
            t_unplug = time.monotonic()
            link.unplug()
            wait_until(lambda: lidar.error is not None, timeout=3.0, what="the reader to give up")
            waited = time.monotonic() - t_unplug
            assert 0.4 <= waited < 1.5
            message = str(lidar.error)
            assert emu.url in message and re.search(r"no scan for 0\.[45] s of reconnecting", message)
            assert "reconnect_timeout_s 0.4" in message
            with pytest.raises(LidarError, match="reader failed") as info:
                lidar.read_scan(timeout=0.5)
            assert not isinstance(info.value, LidarTimeoutError)
            c = lidar.counters
            assert c["reconnect_attempts"] >= 3 and c["reconnects"] == 0
            assert not _lidar_threads(lidar)  # the reader ended


@pytest.mark.parametrize("phase", ["waiting", "handshaking"])
def test_close_during_reconnecting_returns_at_once_and_leaves_nothing_open(phase, tmp_path, fresh_state):
    """Waiting: close() interrupts the pause between attempts (5 s here). Handshaking: the port
    reopens but nothing answers (a response timeout of 3 s); close() cuts the attempt short."""
    path = str(tmp_path / "ttyUSB0")
    emu = EmulatedRPLidar(PtyLink(path), fresh_state, samples_per_rev=90, rev_hz=40.0).start()
    interval = 5.0 if phase == "waiting" else 0.05
    params = RPLidarParams(reconnect_interval_s=interval, reconnect_timeout_s=30.0, response_timeout_s=3.0)
    lidar = RPLidar(emu.url, params).open()
    mute = None
    try:
        lidar.read_scan(timeout=2.0)
        emu.close()  # unplugs its link: the symlink goes
        wait_until(lambda: lidar.counters["disconnects"] == 1, what="the loss noticed")
        if phase == "handshaking":
            mute = PtyLink(path)  # the name is back, but no device answers
            wait_until(lambda: lidar.counters["reconnect_attempts"] >= 1 and lidar._ser is not None,
                       what="an attempt on the mute port")
        else:
            time.sleep(0.1)
        assert _lidar_threads(lidar)
        t0 = time.monotonic()
    finally:
        lidar.close()
        if mute is not None:
            mute.close()
    assert time.monotonic() - t0 < 0.5  # the pause is 5 s, the response timeout 3 s
    assert not _lidar_threads(lidar) and lidar._ser is None  # no reader left, no port left open
    assert lidar.error is None and lidar.counters["reconnects"] == 0


def test_a_device_that_goes_silent_is_reconnected():
    """The emulator stops sending samples while its state is stale (as an A1 whose motor stopped
    sends nothing): after silence_timeout_s the driver reopens the port and starts SCAN again."""
    clock, scan_fn = _freezable_ring()

    params = RPLidarParams(silence_timeout_s=0.3, reconnect_interval_s=0.05, reconnect_timeout_s=3.0)
    with EmulatedRPLidar(PtyLink(), scan_fn, samples_per_rev=90, rev_hz=40.0, watchdog_s=0.1) as emu:
        with RPLidar(emu.url, params) as lidar:
            lidar.read_scan(timeout=2.0)
            clock["frozen"] = True
            wait_until(lambda: emu.stalled, what="emulator watchdog")
            t_silent = time.monotonic()
            wait_until(lambda: lidar.counters["reconnects"] >= 1, what="a reconnect after the silence")
            assert time.monotonic() - t_silent >= 0.25  # not before the silence timeout
            assert emu.requests.count(CMD_SCAN) >= 2
            clock["frozen"] = False
            t_fresh = time.monotonic()
            wait_until(lambda: lidar.latest_scan.timestamp > t_fresh, what="scans again")
            assert lidar.error is None and lidar.counters["disconnects"] >= 1


def test_health_error_refuses_to_start(fresh_state):
    with EmulatedRPLidar(PtyLink(), fresh_state, health=DeviceHealth(2, 0x8001)) as emu:
        with pytest.raises(LidarError, match="health error, code 0x8001"):
            RPLidar(emu.url).open()


def test_silent_port_times_out_naming_it():
    link = PtyLink()
    try:
        with pytest.raises(LidarTimeoutError, match=link.url):
            RPLidar(link.url, RPLidarParams(response_timeout_s=0.1)).open()
    finally:
        link.close()


def test_udp_scan_source_roundtrip_and_bad_datagrams():
    with UdpScanSource(0) as src:
        assert src.port > 0
        scan = make_scan([0.5, -0.5, 0.0], [1.0, float("nan"), 2.0], [1, 2, 3], 5.0)
        with UdpScanSender(src.port) as tx:
            tx.send_raw(b"junk")
            tx.send_raw(encode_scan_datagram(scan)[:-1])
            wait_until(lambda: src.counters["datagrams"] >= 2, what="bad datagrams")
            tx.send(scan)
            got = src.read_scan(timeout=2.0)
    assert np.allclose(got.angles, [-0.5, 0.0, 0.5])
    assert np.isnan(got.ranges[0]) and list(got.ranges[1:]) == [2.0, 1.0]
    assert list(got.quality) == [2, 3, 1]
    assert src.counters["bad_magic"] == 1 and src.counters["bad_length"] == 1


def test_scan_source_specs():
    assert isinstance(make_scan_source("rplidar:///dev/ttyUSB0"), RPLidar)
    assert make_scan_source("rplidar:socket://127.0.0.1:9").url == "socket://127.0.0.1:9"
    assert isinstance(make_scan_source("udp://127.0.0.1:9000"), UdpScanSource)
    for bad in ("lidar:/dev/x", "udp://127.0.0.1", "rplidar:"):
        with pytest.raises(LidarSpecError) as info:
            make_scan_source(bad)
        assert isinstance(info.value, InputError)
