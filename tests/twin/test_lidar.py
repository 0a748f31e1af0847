"""LiDAR: numpy geometry; the ray caster against a golden scan of known obstacles (analytic slab and
circle distances), against every ray tested on every obstacle (brute force), and against PyBullet's
own ray test on the bodies the twin builds."""
import math

import numpy as np
import pytest

from smartbsp.frames import to_child, to_parent
from smartbsp.lidar import LidarParams
from twin.geometry import WorldGeometry
from twin.lidar import (
    RayCastLidar,
    beam_angles,
    corrupt_ranges,
    filter_to_fov,
    mount_pose_world,
    ranges_to_body_points,
)
from twin.sim import Twin, TwinConfig
from twin.world import Box, Circle, Polygon, World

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


TOL_M = 1e-9  # the caster solves the same crossings in closed form


def lidar(world, params, rng=None):
    return RayCastLidar(WorldGeometry(world), params, rng)


@pytest.mark.parametrize("mount_yaw", [0.0, math.pi])
def test_golden_scan_matches_analytic_distances(mount_yaw):
    params = LidarParams(mount_x_m=0.06, mount_yaw_rad=mount_yaw)
    ranges = lidar(WORLD, params).scan(POSE)
    expected = analytic_ranges(POSE, params)
    assert np.isfinite(expected).sum() > 40  # both obstacles are in view
    np.testing.assert_allclose(ranges, expected, atol=TOL_M)  # NaN where NaN
    # in the body frame the points lie on the obstacles whatever the mount yaw
    pts_world = to_parent(ranges_to_body_points(ranges, params), POSE)
    assert np.max(WorldGeometry(WORLD).distance(pts_world)) < 1e-9


def test_backward_mount_gives_the_same_body_frame_scan():
    fwd = LidarParams(mount_yaw_rad=0.0)
    back = LidarParams(mount_yaw_rad=math.pi)
    r_fwd = lidar(WORLD, fwd).scan(POSE)
    r_back = lidar(WORLD, back).scan(POSE)
    # 360 beams at 1 deg from -180 deg: sensor beam i of the backward unit is body beam i + 180
    np.testing.assert_allclose(np.roll(r_back, 180), r_fwd, atol=1e-9)
    p_fwd = ranges_to_body_points(r_fwd, fwd, keep_nan=True)
    p_back = ranges_to_body_points(r_back, back, keep_nan=True)
    np.testing.assert_allclose(np.roll(p_back, 180, axis=0), p_fwd, atol=1e-9)
    # a backward-mounted unit's beam 0 points forward in the body frame (sensor angle -pi + pi)
    body_dir = beam_angles(back)[0] + back.mount_yaw_rad
    assert math.cos(body_dir) == pytest.approx(1.0)


def test_empty_world_gives_no_returns_and_the_car_never_sees_itself(client):
    with Twin(World(name="empty", start=(0, 0, 0), goal=(1, 0)), client=client) as twin:
        scan = twin.scan()
    assert np.all(np.isnan(scan.ranges)) and len(scan.points_body) == 0


def test_range_limits_give_nan():
    near = World(name="near", start=(0, 0, 0), goal=(1, 0),
                 obstacles=(Circle((0.2, 0.0), 0.1), Circle((0.0, 3.0), 0.2)))
    params = LidarParams(beams=4, mount_x_m=0.0, mount_yaw_rad=0.0, max_range_m=2.0)
    ranges = lidar(near, params).scan((0.0, 0.0, 0.0))
    # beams at -180, -90, 0, 90 deg: at 0 deg the circle is 0.1 m away (< 0.15 min), at 90 deg 2.8 m (> 2 max)
    assert np.all(np.isnan(ranges))
    ranges = lidar(near, LidarParams(beams=4, mount_x_m=0.0, mount_yaw_rad=0.0)).scan((0.0, 0.0, 0.0))
    assert ranges[3] == pytest.approx(2.8, abs=TOL_M) and np.isnan(ranges[2])


def brute_force_distances(geometry, origin, first_angle, increment, beams, max_range):
    """Every ray against every circle and every polygon edge, no angular culling."""
    a = first_angle + increment * np.arange(beams)
    u = np.stack([np.cos(a), np.sin(a)], axis=1)
    best = np.full(beams, np.inf)
    for c, r in zip(geometry.circle_centers, geometry.circle_radii):
        b = u @ (c - origin)
        disc = r * r - (np.sum((c - origin) ** 2) - b * b)
        t = np.where((disc >= 0) & (b > 0), b - np.sqrt(np.maximum(disc, 0.0)), np.inf)
        best = np.minimum(best, t)
    for a0, a1 in zip(geometry.edge_a, geometry.edge_b):
        e, w = a1 - a0, a0 - origin
        for k in range(beams):
            m = np.array([[u[k, 0], -e[0]], [u[k, 1], -e[1]]])
            if abs(np.linalg.det(m)) > 1e-15:
                t, s = np.linalg.solve(m, w)
                if t >= 0 and 0 <= s <= 1:
                    best[k] = min(best[k], t)
    best[best > max_range] = np.inf
    return best


U_WORLD = World(name="u", start=(0, 0, 0), goal=(4, 0), obstacles=(
    Polygon(((1.0, -1.0), (2.0, -1.0), (2.0, 1.0), (1.0, 1.0), (1.0, 0.6), (1.6, 0.6), (1.6, -0.6), (1.0, -0.6))),
    Box((-1.0, 2.0), (0.5, 3.0), 0.7), Circle((0.5, -2.0), 0.4), Circle((-2.0, -0.5), 0.1)))


@pytest.mark.parametrize("fov_deg,beams", [(360.0, 360), (360.0, 7), (100.0, 50), (270.0, 1081)])
def test_ray_caster_equals_every_ray_on_every_obstacle(fov_deg, beams):
    from twin import barn
    from twin.sdf import load_sdf_world

    barn_world = load_sdf_world(BARN_WORLD, barn.START, barn.GOAL, barn.SUCCESS_RADIUS_M, barn.TIME_LIMIT_S)
    rng = np.random.default_rng(beams)
    params = LidarParams(beams=beams, fov_deg=fov_deg)
    for world in (U_WORLD, barn_world):
        geometry = WorldGeometry(world)
        xmin, ymin, xmax, ymax = world.bounds(1.0)
        for _ in range(20):
            origin = np.array([rng.uniform(xmin, xmax), rng.uniform(ymin, ymax)])
            first = rng.uniform(-2 * math.pi, 2 * math.pi)
            got = geometry.ray_distances(origin, first, params.angle_increment_rad, beams, 6.0)
            if geometry.inside_any(origin[None])[0]:
                assert np.all(got == 0.0)  # blinded: every beam returns at the sensor
                continue
            want = brute_force_distances(geometry, origin, first, params.angle_increment_rad, beams, 6.0)
            np.testing.assert_allclose(got, want, atol=1e-9, rtol=0)  # inf where inf


BARN_WORLD = __import__("os").path.join(__import__("os").path.dirname(__file__), "..", "data", "barn", "world_0.world")


def test_ray_caster_agrees_with_pybullets_ray_test_on_the_twins_bodies(client):
    """The bodies PyBullet collides with are the shapes the LiDAR sees. PyBullet's rayTestBatch on
    them hits within 1.5 mm of our hit (99% of beams; 5 mm at most), measured along its surface normal
    (its convex cast lands up to ~1.5 mm off a capsule, mesh prisms carry a 1 mm collision margin and
    round their corners), on beams that meet the surface at less than 75 deg from the normal and pass
    no circle's rim or polygon's corner; the two disagree about a hit on such grazing beams only."""
    from twin import barn
    from twin.sdf import load_sdf_world

    barn_world = load_sdf_world(BARN_WORLD, barn.START, barn.GOAL, barn.SUCCESS_RADIUS_M, barn.TIME_LIMIT_S)
    rng = np.random.default_rng(5)
    params = LidarParams()
    offsets, disagreed = [], 0
    for world in (barn_world, U_WORLD):
        with Twin(world, TwinConfig(lidar=params), client=client) as twin:
            xmin, ymin, xmax, ymax = world.bounds(0.5)
            for _ in range(30):
                pose = (rng.uniform(xmin, xmax), rng.uniform(ymin, ymax), rng.uniform(-math.pi, math.pi))
                sx, sy, syaw = mount_pose_world(pose, params)
                if twin.geometry.distance(np.array([[sx, sy]]))[0] < 0.05:
                    continue
                angles = syaw + beam_angles(params)
                u = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(params.beams)])
                starts = np.column_stack([np.full(params.beams, sx), np.full(params.beams, sy),
                                          np.full(params.beams, params.mount_z_m)])
                hits = twin.client.rayTestBatch(starts.tolist(), (starts + params.max_range_m * u).tolist())
                bullet = np.array([h[2] * params.max_range_m if h[0] >= 0 else np.inf for h in hits])
                facing = np.abs(np.sum(u * np.array([h[4] for h in hits]), axis=1))  # |cos incidence|
                ours = twin.geometry.ray_distances((sx, sy), angles[0], params.angle_increment_rad, params.beams,
                                                   params.max_range_m)
                # a beam passing a circle's rim (within 0.9 r to r + 2 mm of its centre) or within 2 mm
                # of a polygon's corner may hit it in one caster and not in the other
                grazing = np.zeros(params.beams, dtype=bool)
                for centres, low, high in ((twin.geometry.circle_centers, 0.9 * twin.geometry.circle_radii,
                                            twin.geometry.circle_radii + 2e-3),
                                           (twin.geometry.edge_a, 0.0, 2e-3)):
                    v = centres[None] - np.array([sx, sy])
                    along = u[:, :1] * v[..., 0] + u[:, 1:2] * v[..., 1]
                    across = np.abs(u[:, :1] * v[..., 1] - u[:, 1:2] * v[..., 0])
                    grazing |= np.any((along > 0) & (across >= low) & (across < high), axis=1)
                both = np.isfinite(ours) & np.isfinite(bullet) & ~grazing
                square = both & (facing > math.cos(math.radians(75)))
                offsets.append(np.abs(ours[square] - bullet[square]) * facing[square])
                disagreed += int(np.sum((np.isfinite(ours) != np.isfinite(bullet)) & ~grazing))
    offsets = np.concatenate(offsets)
    assert len(offsets) > 5000 and disagreed <= 0.005 * len(offsets)
    assert np.quantile(offsets, 0.99) <= 1.5e-3 and offsets.max() <= 5e-3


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
        RayCastLidar(None, params)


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
