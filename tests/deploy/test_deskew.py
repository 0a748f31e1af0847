"""De-skewed scans: every sample has its time, and the drive loop moves it to the scan's pose.

The oracle is analytic: a car turning at a known rate (an exact unicycle) scans a straight wall
during one 100 ms revolution; the range of each sample is the wall's distance along the ray at
that sample's own time. Corrected, the points lie on the wall; uncorrected, they do not."""
import math

import numpy as np
import pytest

from deploy.drive import deskew, pose_at, poses_at
from deploy.lidar.protocol import Sample
from deploy.lidar.scan import ScanAssembler

WALL_X = 1.2  # the wall: the line x = 1.2 m of the odometry frame
REV_S = 0.1  # one revolution


def unicycle(v, w, t):
    """Exact pose at time t of a car starting at the origin facing +x, at speed v and yaw rate w."""
    if abs(w) < 1e-12:
        return v * t, 0.0, 0.0
    yaw = w * t
    return v / w * math.sin(yaw), v / w * (1.0 - math.cos(yaw)), yaw


def wall_scan(v, w, n=360):
    """Body-frame points of the wall, sample i measured at its own time (the revolution from 0 to
    REV_S, evenly spread), and the odometry history at 50 Hz around it."""
    times = (np.arange(n) + 0.5) / n * REV_S
    angles = -np.radians(np.arange(n) * 360.0 / n)  # clockwise, as an RPLIDAR turns
    pts, keep = [], []
    for t, a in zip(times, angles):
        x, y, yaw = unicycle(v, w, t)
        c = math.cos(yaw + a)
        if c < 0.2:  # the ray points away from the wall, or grazes it
            continue
        r = (WALL_X - x) / c
        pts.append((r * math.cos(a), r * math.sin(a)))
        keep.append(t)
    history = [(t,) + unicycle(v, w, t) for t in np.arange(-0.04, REV_S + 0.05, 0.02)]
    return np.array(pts), np.array(keep), history


def to_world(points, pose):
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    return np.stack([x + c * points[:, 0] - s * points[:, 1], y + s * points[:, 0] + c * points[:, 1]], 1)


@pytest.mark.parametrize("v,w", [(0.0, 1.0), (0.3, 1.0), (0.3, -2.0)])
def test_deskewed_points_lie_on_the_wall(v, w):
    pts, times, history = wall_scan(v, w)
    scan_pose = pose_at(history, REV_S)
    corrected = to_world(deskew(pts, times, history, REV_S), scan_pose)
    # linear interpolation of 20 ms odometry samples of an arc: the chord error, well under 1 mm
    assert np.max(np.abs(corrected[:, 0] - WALL_X)) < 1e-3
    # without it, the points are placed as if all were measured at the scan's end: up to
    # |w| * 100 ms * 1.2 m or so off the wall (the reason for the correction)
    raw = to_world(pts, scan_pose)
    assert np.max(np.abs(raw[:, 0] - WALL_X)) > 0.05 * abs(w)


def test_standing_still_changes_nothing():
    pts, times, history = wall_scan(0.0, 0.0)
    np.testing.assert_allclose(deskew(pts, times, history, REV_S), pts, atol=1e-12)


def test_poses_at_is_pose_at_for_many_times_across_the_yaw_wrap():
    history = [(0.0, 0.0, 0.0, 3.0), (0.1, 1.0, 0.5, -3.0), (0.2, 2.0, 1.0, -2.5)]
    times = [-1.0, 0.0, 0.05, 0.1, 0.15, 0.3]
    got = poses_at(history, times)
    for t, row in zip(times, got):
        x, y, yaw = pose_at(history, t)
        assert row[:2] == pytest.approx((x, y), abs=1e-12)
        assert math.cos(row[2] - yaw) == pytest.approx(1.0, abs=1e-12)
        assert -math.pi <= row[2] < math.pi


def _samples(n, start_index=0):
    return [Sample(k == 0, 47, k * 360.0 / n, 1000.0) for k in range(start_index, n)]


def test_the_assembler_spreads_a_revolution_s_sample_times_evenly_between_completions():
    asm = ScanAssembler(min_samples=10)
    n = 100
    assert asm.add(_samples(n), 10.0) == []  # the first revolution begins at 10.0
    # the next start flag arrives at 10.1, in a chunk read then: the first scan is complete
    (scan,) = asm.add([Sample(True, 47, 0.0, 1000.0)], 10.1)
    assert scan.timestamp == 10.1
    np.testing.assert_allclose(np.sort(scan.sample_times), 10.0 + (np.arange(n) + 0.5) / n * 0.1)
    # the second one runs from the first's completion to its own
    asm.add(_samples(n, 1), 10.15)
    (scan2,) = asm.add([Sample(True, 47, 0.0, 1000.0)], 10.2)
    np.testing.assert_allclose(np.sort(scan2.sample_times), 10.1 + (np.arange(n) + 0.5) / n * 0.1)
    # each time goes with its own sample: angles turn clockwise with time (body angle falls)
    order = np.argsort(scan2.sample_times)
    assert np.all(np.diff(np.unwrap(scan2.angles[order].astype(np.float64))) < 0)
    assert len(scan2.point_times()) == len(scan2.points())


def test_a_revolution_without_a_single_return_is_dropped_as_blind():
    asm = ScanAssembler(min_samples=10)
    blind = [Sample(k == 0, 0, k * 3.6, 0.0) for k in range(100)]
    asm.add(blind, 1.0)
    assert asm.add([Sample(True, 47, 0.0, 1000.0)], 1.1) == []
    assert asm.counters["blind_scans"] == 1 and asm.counters["scans"] == 0
    one = [Sample(True, 47, 0.0, 1000.0)] + [Sample(False, 0, k * 3.6, 0.0) for k in range(1, 100)]
    asm.add(one[1:], 1.15)
    (scan,) = asm.add([Sample(True, 47, 0.0, 1000.0)], 1.2)  # one return: a scan (of nearly nothing)
    assert np.isfinite(scan.ranges).sum() == 1
