"""deploy.lattice against geometry written out here: arcs, the body's discs, the raster, the search."""
import math

import numpy as np
import pytest

from deploy import lattice
from deploy.lattice import LatticeConfig
from smartbsp.vehicle import JETRACER

CAR = LatticeConfig(JETRACER.wheelbase_m, JETRACER.max_steer_rad, rear_x_m=-0.0475, front_x_m=0.1925,
                    half_width_m=JETRACER.width_m / 2.0 + 0.03)


def body_hits(points: np.ndarray, poses: np.ndarray, config: LatticeConfig) -> bool:
    """Whether any point lies inside the body rectangle at any pose (brute force)."""
    for x, y, th in poses:
        dx, dy = points[:, 0] - x, points[:, 1] - y
        u, v = dx * math.cos(th) + dy * math.sin(th), -dx * math.sin(th) + dy * math.cos(th)
        if ((u >= config.rear_x_m) & (u <= config.front_x_m) & (np.abs(v) <= config.half_width_m)).any():
            return True
    return False


def line(a, b, step=0.01):
    n = int(math.ceil(math.dist(a, b) / step)) + 1
    return np.linspace(a, b, n)


def test_primitives_are_the_arcs_of_the_bicycle_model():
    steers, directions, table = lattice._primitives(CAR)
    n = CAR.steers
    assert (directions[:n] == 1.0).all() and (directions[n:] == -1.0).all() and len(steers) == 2 * n
    lock = JETRACER.max_steer_rad
    assert steers[0] == pytest.approx(lock) and steers[n - 1] == pytest.approx(-lock)
    k = math.tan(lock) / JETRACER.wheelbase_m  # full lock left: a circle of radius 1 / k
    for s, a in ((CAR.step_m, 0), (-CAR.step_m, n)):  # forward, and backing up
        for p in (0, n // 2, n + 1):  # with the steering at once (rate 0), whatever came before
            assert table[p, a, -1] == pytest.approx([math.sin(k * s) / k, (1.0 - math.cos(k * s)) / k, k * s])
    assert table[0, n // 2, -1] == pytest.approx([CAR.step_m, 0.0, 0.0])  # straight ahead
    assert table[0, n + n // 2, -1] == pytest.approx([-CAR.step_m, 0.0, 0.0])  # straight back
    spacing = np.hypot(*np.diff(np.concatenate([np.zeros((2 * n, 2 * n, 1, 3)), table], axis=2)[..., :2], axis=2).T)
    assert spacing.max() <= 0.03 + 1e-9


def test_with_a_steering_rate_each_primitive_starts_from_the_steering_before():
    """Straight ahead, then full lock left at 3 rad/s and 0.15 m/s: the steering takes 0.2 s (0.03 m)
    to get there; the primitive against a fine Euler integration of the same ramp, and against the
    arcs at once and straight on either side of it. Backing up after driving forward, the steering
    is set standing: the plain arc."""
    ramped = LatticeConfig(**{**CAR.__dict__, "steer_rate_radps": 3.0, "speed_mps": 0.15})
    steers, directions, table = lattice._primitives(ramped)
    n = CAR.steers
    x = y = th = 0.0
    ds = 1e-5
    for i in range(int(round(CAR.step_m / ds))):
        steer = min((i + 0.5) * ds / 0.15 * 3.0, JETRACER.max_steer_rad)
        x, y, th = x + ds * math.cos(th), y + ds * math.sin(th), th + ds * math.tan(steer) / JETRACER.wheelbase_m
    end = table[n // 2, 0, -1]
    assert end == pytest.approx([x, y, th], abs=1e-4)
    at_once = lattice._primitives(CAR)[2][n // 2, 0, -1]
    assert 0.0 < end[2] < at_once[2] and 0.0 < end[1] < at_once[1]
    assert table[n // 2, n, -1] == pytest.approx(lattice._primitives(CAR)[2][0, n, -1])


def test_the_discs_cover_the_body_rectangle():
    centres, radius = lattice._discs(CAR)
    u, v = np.meshgrid(np.linspace(CAR.rear_x_m, CAR.front_x_m, 60),
                       np.linspace(-CAR.half_width_m, CAR.half_width_m, 30))
    d = np.hypot(u.ravel()[:, None] - centres[None], v.ravel()[:, None]).min(axis=1)
    assert d.max() <= radius + 1e-9
    assert radius < CAR.half_width_m + 0.02  # and not by much: a gap the body fits stays open


def test_the_raster_blocks_every_cell_within_the_radius_of_a_point_and_few_beyond():
    rng = np.random.default_rng(0)
    points = rng.uniform(-1.0, 1.0, (40, 2))
    raster = lattice._Raster(points, 0.12, 1.5)
    queries = rng.uniform(-1.2, 1.2, (20000, 2))
    d = np.hypot(queries[:, None, 0] - points[None, :, 0], queries[:, None, 1] - points[None, :, 1]).min(axis=1)
    hits = raster.hits(queries)
    assert hits[d <= 0.12].all()
    assert not hits[d > 0.12 + 2.0 * lattice.RASTER_M * math.sqrt(2.0)].any()
    assert raster.hits(np.array([[5.0, 0.0]]))[0]  # off the raster counts as blocked


def test_in_the_open_the_way_follows_a_straight_route():
    way = line((0.0, 0.0), (2.0, 0.0), 0.1)
    found = lattice.search(np.empty((0, 2)), way, CAR)
    assert found is not None and found.progress_m >= CAR.progress_m - 1e-9
    assert np.abs(found.poses[:, 1]).max() < 0.05 and (found.steers == 0.0).all()


def test_the_way_round_a_sharp_bend_keeps_the_body_clear_of_the_walls():
    """A corridor 0.5 m wide runs 0.6 m ahead, then turns 90 deg left: no gentle curve fits it,
    the car's arcs do; every pose of the way keeps the body rectangle off the walls."""
    walls = np.vstack([line((-0.3, -0.25), (0.85, -0.25)), line((0.85, -0.25), (0.85, 2.0)),  # outer
                       line((-0.3, 0.25), (0.35, 0.25)), line((0.35, 0.25), (0.35, 2.0))])  # inner
    way = np.vstack([line((0.0, 0.0), (0.6, 0.0), 0.1), line((0.6, 0.1), (0.6, 1.5), 0.1)])
    found = lattice.search(walls, way, CAR)
    assert found is not None and found.progress_m >= 1.0
    assert not body_hits(walls, found.poses, CAR)
    assert found.poses[-1, 2] > 1.2 and (found.steers > 0).any()  # it turned left, into the bend
    assert (found.directions > 0).all()
    assert np.hypot(*np.diff(found.poses[:, :2], axis=0).T).max() <= 0.03 + 1e-9


def test_the_way_through_a_gap_the_body_fits_with_a_few_centimetres_to_spare():
    """A passage 0.31 m wide, 1.2 m long, dead ahead: the body with its clearance is 0.23 m wide, and
    the raster's conservative excess (two cell diagonals) leaves it open; the way goes through it
    straight, off every wall point. (With 2 cm cells the raster closed it.)"""
    half = 0.155
    walls = np.vstack([line((0.3, -half), (1.5, -half)), line((0.3, half), (1.5, half))])
    found = lattice.search(walls, line((0.0, 0.0), (2.0, 0.0), 0.1), CAR)
    assert found is not None and found.progress_m >= CAR.progress_m - 1e-9
    assert (found.directions > 0).all() and not body_hits(walls, found.poses, CAR)
    assert np.abs(found.poses[:, 1]).max() < half - CAR.half_width_m


def test_no_way_when_every_first_arc_meets_a_point():
    wall = line((0.25, -1.0), (0.25, 1.0))
    assert lattice.search(wall, line((0.0, 0.0), (2.0, 0.0), 0.1), CAR) is None


def test_out_of_a_dead_end_the_route_turned_back_from_the_way_backs_up():
    """The car faces the end of a pocket 0.45 m wide, too narrow to turn in; the route leads back
    out behind it: the way backs up along the pocket, never covering a wall point."""
    walls = np.vstack([line((-1.5, -0.225), (0.35, -0.225)), line((-1.5, 0.225), (0.35, 0.225)),
                       line((0.35, -0.225), (0.35, 0.225))])
    found = lattice.search(walls, line((0.0, 0.0), (-2.0, 0.0), 0.1), CAR)
    assert found is not None and found.progress_m >= CAR.progress_m - 1e-9
    assert (found.directions < 0).all() and not body_hits(walls, found.poses, CAR)
    forward_only = LatticeConfig(**{**CAR.__dict__, "reverse": False})
    assert lattice.search(walls, line((0.0, 0.0), (-2.0, 0.0), 0.1), forward_only) is None


def test_a_dead_end_gets_no_farther_than_its_end():
    """A pocket 1 m deep: the route runs on through its end wall (it is unseen there); the best
    way ends before the wall, its progress what the pocket allows."""
    walls = np.vstack([line((-0.3, -0.3), (1.0, -0.3)), line((-0.3, 0.3), (1.0, 0.3)), line((1.0, -0.3), (1.0, 0.3))])
    found = lattice.search(walls, line((0.0, 0.0), (2.0, 0.0), 0.1), CAR)
    assert found is not None and not body_hits(walls, found.poses, CAR)
    assert found.progress_m < 1.0 - CAR.front_x_m + 0.05
