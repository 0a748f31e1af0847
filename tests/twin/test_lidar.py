"""LiDAR: numpy geometry, and a golden scan of known obstacles against analytic distances."""
import math

import numpy as np
import pytest

from smartbsp.frames import to_child, to_parent
from smartbsp.lidar import LidarParams
from twin.lidar import (
    BulletLidar,
    beam_angles,
    corrupt_ranges,
    filter_to_fov,
    mount_pose_world,
    ranges_to_body_points,
)
from twin.sim import Twin, TwinConfig
from twin.world import Box, Circle, World

POSE = (1.0, 0.5, 0.3)
CIRCLE = Circle(center=(3.0, 0.8), radius=0.3)
BOX = Box(center=(1.0, -1.5), size=(2.0, 0.4), yaw=0.2)
WORLD = World(name="golden", start=POSE, goal=(5.0, 0.0), obstacles=(CIRCLE, BOX))


def analytic_ranges(pose, params):
    """Exact ray / circle and ray / rotated-box (slab) distances from the sensor, NaN if no hit."""
    sx, sy, syaw = mount_pose_world(pose, params)
    ang = syaw + beam_angles(params)
    d = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    o = np.array([sx, sy])
    best = np.full(len(ang), np.inf)
    # circle
    oc = o - np.asarray(CIRCLE.center)
    b = d @ oc
    disc = b * b - (oc @ oc - CIRCLE.radius ** 2)
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    best = np.where((disc >= 0) & (t > 0), np.minimum(best, t), best)
    # box: slabs in the box frame
    c, s = math.cos(BOX.yaw), math.sin(BOX.yaw)
    rot = np.array([[c, s], [-s, c]])
    ol = rot @ (o - np.asarray(BOX.center))
    dl = d @ rot.T
    half = np.asarray(BOX.size) / 2.0
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - ol) / dl
        t2 = (half - ol) / dl
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = (tmax >= tmin) & (tmin > 0)
    best = np.where(hit, np.minimum(best, tmin), best)
    best[(best > params.max_range_m) | (best < params.min_range_m)] = np.inf
    return np.where(np.isfinite(best), best, np.nan)


# Bullet's ray test is exact for boxes but casts against a cylinder with its convex-cast routine,
# which lands within ~2 mm of the true surface at these distances (measured); 5 mm leaves margin
# and is still far below the 0.5 m grid cell and the A1's own ~1% range error.
TOL_M = 5e-3


@pytest.mark.parametrize("mount_yaw", [0.0, math.pi])
def test_golden_scan_matches_analytic_distances(client, mount_yaw):
    params = LidarParams(mount_x_m=0.06, mount_yaw_rad=mount_yaw)
    from twin.bullet_world import build_obstacles

    build_obstacles(client, WORLD)
    ranges = BulletLidar(client, params).scan(POSE)
    expected = analytic_ranges(POSE, params)
    both = np.isfinite(ranges) & np.isfinite(expected)
    assert both.sum() > 40  # both obstacles are in view
    assert np.max(np.abs(ranges[both] - expected[both])) < TOL_M
    # hit / no-hit agree except possibly a grazing beam at an obstacle's edge
    assert np.sum(np.isfinite(ranges) != np.isfinite(expected)) <= 2
    # in the body frame the points lie on the obstacles whatever the mount yaw
    pts_world = to_parent(ranges_to_body_points(ranges, params), POSE)
    from twin.geometry import WorldGeometry

    assert np.max(WorldGeometry(WORLD).distance(pts_world)) < TOL_M


def test_backward_mount_gives_the_same_body_frame_scan(client):
    from twin.bullet_world import build_obstacles

    build_obstacles(client, WORLD)
    fwd = LidarParams(mount_yaw_rad=0.0)
    back = LidarParams(mount_yaw_rad=math.pi)
    r_fwd = BulletLidar(client, fwd).scan(POSE)
    r_back = BulletLidar(client, back).scan(POSE)
    # 360 beams at 1 deg from -180 deg: sensor beam i of the backward unit is body beam i + 180
    # (same beams up to float rounding of the angles; the cylinder's convex cast moves by < 0.1 mm)
    np.testing.assert_allclose(np.roll(r_back, 180), r_fwd, atol=1e-3)
    p_fwd = ranges_to_body_points(r_fwd, fwd, keep_nan=True)
    p_back = ranges_to_body_points(r_back, back, keep_nan=True)
    np.testing.assert_allclose(np.roll(p_back, 180, axis=0), p_fwd, atol=1e-3)
    # a backward-mounted unit's beam 0 points forward in the body frame (sensor angle -pi + pi)
    body_dir = beam_angles(back)[0] + back.mount_yaw_rad
    assert math.cos(body_dir) == pytest.approx(1.0)


def test_empty_world_gives_no_returns_and_the_car_never_sees_itself(client):
    with Twin(World(name="empty", start=(0, 0, 0), goal=(1, 0)), client=client) as twin:
        scan = twin.scan()
    assert np.all(np.isnan(scan.ranges)) and len(scan.points_body) == 0


def test_range_limits_give_nan(client):
    from twin.bullet_world import build_obstacles

    build_obstacles(client, World(name="near", start=(0, 0, 0), goal=(1, 0),
                                  obstacles=(Circle((0.2, 0.0), 0.1), Circle((0.0, 3.0), 0.2))))
    params = LidarParams(beams=4, mount_x_m=0.0, mount_yaw_rad=0.0, max_range_m=2.0)
    ranges = BulletLidar(client, params).scan((0.0, 0.0, 0.0))
    # beams at -180, -90, 0, 90 deg: at 0 deg the circle is 0.1 m away (< 0.15 min), at 90 deg 2.8 m (> 2 max)
    assert np.all(np.isnan(ranges))
    ranges = BulletLidar(client, LidarParams(beams=4, mount_x_m=0.0, mount_yaw_rad=0.0)).scan((0.0, 0.0, 0.0))
    assert ranges[3] == pytest.approx(2.8, abs=TOL_M) and np.isnan(ranges[2])


def test_noise_and_dropouts_are_deterministic_per_seed():
    params = LidarParams(range_noise_std_m=0.02, dropout_prob=0.1)
    exact = np.full(params.beams, 2.0)
    a = corrupt_ranges(exact, params, np.random.default_rng(7))
    b = corrupt_ranges(exact, params, np.random.default_rng(7))
    c = corrupt_ranges(exact, params, np.random.default_rng(8))
    np.testing.assert_array_equal(a, b)  # NaN == NaN for assert_array_equal
    assert not np.array_equal(np.nan_to_num(a), np.nan_to_num(c))
    dropped = np.isnan(a).mean()
    assert 0.05 < dropped < 0.15
    assert np.nanstd(a) == pytest.approx(0.02, rel=0.25)
    with pytest.raises(ValueError, match="Generator"):
        BulletLidar(None, params)


def test_twin_scans_are_deterministic_per_seed():
    cfg = TwinConfig(lidar=LidarParams(range_noise_std_m=0.01, dropout_prob=0.05))
    scans = []
    for seed in (3, 3, 4):
        with Twin(WORLD, cfg, rng=np.random.default_rng(seed)) as twin:
            scans.append(twin.scan().ranges)
    np.testing.assert_array_equal(scans[0], scans[1])
    assert not np.array_equal(np.nan_to_num(scans[0]), np.nan_to_num(scans[2]))


def test_beam_angles_and_frames():
    full = LidarParams(beams=4)
    np.testing.assert_allclose(beam_angles(full), [-math.pi, -math.pi / 2, 0.0, math.pi / 2])
    part = LidarParams(beams=3, fov_deg=180)
    np.testing.assert_allclose(beam_angles(part), [-math.pi / 2, 0.0, math.pi / 2])
    pts = np.array([[1.0, 2.0], [-0.5, 0.3]])
    pose = (0.4, -1.0, 1.1)
    np.testing.assert_allclose(to_child(to_parent(pts, pose), pose), pts, atol=1e-12)
    # mount offset: with the sensor 0.06 m ahead and facing back, a 1 m return on sensor beam
    # "-180 deg" (straight back for the sensor) is 1.06 m ahead of the body origin
    back = LidarParams(beams=4, mount_x_m=0.06, mount_yaw_rad=math.pi)
    np.testing.assert_allclose(ranges_to_body_points(np.array([1.0, np.nan, np.nan, np.nan]), back),
                               [[1.06, 0.0]], atol=1e-12)


def test_filter_to_planner_fov_and_range():
    pts = np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [-1.0, 0.0], [3.5, 0.0], [np.nan, 0.0], [0.5, -0.4]])
    kept = filter_to_fov(pts, math.radians(100), 3.0)
    np.testing.assert_allclose(kept, [[1.0, 0.0], [1.0, 1.0], [0.5, -0.4]])
    assert len(filter_to_fov(pts, math.radians(360), 3.0)) == 5
