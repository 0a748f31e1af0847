"""Point-exact collisions against brute force: the body swept along each path, densely sampled."""
import math

import numpy as np
import pytest

from smartbsp import bspline
from smartbsp.grid import GridSpec, bin_points
from smartbsp.paths import PathSet
from smartbsp.swept import RASTER_M, BodyFootprint, line_blocks, swept_table_for
from smartbsp.vehicle import JETRACER, PAPER_DIFFDRIVE

SPEC = GridSpec()
PATHS = PathSet(SPEC)
JET = BodyFootprint.of_vehicle(JETRACER, JETRACER.lidar_mount_x_m)
JACKAL = BodyFootprint(front_m=0.254, rear_m=0.254, half_width_m=0.215)
DIFF = BodyFootprint.of_vehicle(PAPER_DIFFDRIVE, PAPER_DIFFDRIVE.lidar_mount_x_m)
# a tenth of the paths, densely sampled, for the brute force (all 625 would take a minute)
SOME = np.arange(0, 625, 10)
DENSE = bspline.sample(PATHS.control_points[SOME], 1201)[0]  # [63, 1201, 2]


def brute_distance(points: np.ndarray, body: BodyFootprint, upto: int = len(DENSE[0])) -> np.ndarray:
    """[63, K] distance from each point to the body at the nearest of 1201 poses of each path of
    SOME (heading from the polyline), or of its first `upto` poses."""
    d = np.diff(DENSE, axis=1)
    heading = np.arctan2(d[..., 1], d[..., 0])
    heading = np.concatenate([heading, heading[:, -1:]], axis=1)
    c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]
    c, s, dense = c[:, :upto], s[:, :upto], DENSE[:, :upto]
    rel = points[None, None, :, :] - dense[:, :, None, :]  # [625, S, K, 2]
    u = rel[..., 0] * c + rel[..., 1] * s
    v = -rel[..., 0] * s + rel[..., 1] * c
    du = np.maximum(np.maximum(u - body.front_m, -body.rear_m - u), 0.0)
    dv = np.maximum(np.abs(v) - body.half_width_m, 0.0)
    return np.sqrt(du * du + dv * dv).min(axis=1)


def test_vehicle_bodies():
    # the JetRacer's body spans "rear axle on the path" and "LiDAR on the path": 0.0725 +- 0.12 m
    # around the rear axle, the LiDAR 0.06 m ahead of it
    assert JET.front_m == pytest.approx(0.1925) and JET.rear_m == pytest.approx(0.0475 + 0.06)
    assert JET.half_width_m == pytest.approx(0.085)
    assert DIFF.front_m == pytest.approx(0.1) and DIFF.rear_m == pytest.approx(0.1)
    with pytest.raises(ValueError, match="margin_m"):
        BodyFootprint(0.1, 0.1, 0.1, margin_m=-0.01)


@pytest.mark.parametrize("body", [JET, DIFF, JACKAL], ids=["jetracer", "diffdrive", "jackal"])
def test_table_matches_brute_force_within_its_stated_bound(body):
    """Never free with a point within the margin; blocked by a point beyond it only within one raster
    diagonal plus the sweep's inflation between samples (drivable paths: under 1.5 cm)."""
    table = swept_table_for(PATHS, body)
    rng = np.random.default_rng(11)
    # points anywhere around the paths, and points on the borders between the grid's cells
    anywhere = rng.uniform([table.x0, -2.5], [3.0, 2.5], (24, 2))
    theta = SPEC.sector_edges_rad[rng.integers(1, 5, 8)]
    r = rng.uniform(SPEC.inner_radius, SPEC.range_m, 8)
    borders = np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1)
    points = np.concatenate([anywhere, borders])
    got = np.stack([table.blocked(p[None]) for p in points], axis=1)  # [625, K]
    np.testing.assert_array_equal(table.blocked(points), got.any(axis=1))  # all points at once: the OR
    got = got[SOME]
    distance = brute_distance(points, body)
    must = distance <= body.margin_m
    assert must.any() and not (must & ~got).any()
    excess = table.excess[SOME]
    drivable = np.abs(PATHS.curvature[SOME]).max(axis=1) <= 1.0 / JETRACER.min_turning_radius_m
    assert (excess >= RASTER_M * math.sqrt(2.0)).all() and drivable.sum() >= 10
    assert excess[drivable].max() < 0.05 if body is not JACKAL else excess[drivable].max() < 0.06
    assert not (got & (distance > body.margin_m + excess[:, None])).any()


def test_a_point_in_a_cell_blocks_only_the_paths_whose_body_it_touches():
    """One point in the middle of the ring-2 cell straight ahead: the cells call every path through
    that cell blocked; the points only those that pass it within the body's margin."""
    point = SPEC.cell_centers()[2, 2][None]
    through_cell = PATHS.collisions(bin_points(point)[None])[0]
    blocked = swept_table_for(PATHS, JET).blocked(point)
    assert blocked.any() and not (blocked & ~through_cell).any()  # the point is 0.3 m inside the cell
    assert (through_cell & ~blocked).sum() >= 10  # paths through the cell the car can drive past the point
    assert not ((brute_distance(point, JET)[:, 0] <= JET.margin_m) & ~blocked[SOME]).any()


def test_points_outside_the_raster_and_non_finite_points_block_nothing():
    table = swept_table_for(PATHS, JET)
    away = np.array([[-1.0, 0.0], [0.0, 5.0], [10.0, 0.0], [np.nan, 1.0], [np.inf, 0.0]])
    assert not table.blocked(away).any() and not table.blocked(np.empty((0, 2))).any()
    assert table.blocked(np.array([[0.0, JET.half_width_m + 0.01]])).all()  # beside the car: every path


def test_line_blocks_is_the_body_driven_along_the_segment():
    end = (2.0, 0.0)
    points = np.array([[1.0, JET.half_width_m + JET.margin_m - 1e-6], [1.0, JET.half_width_m + JET.margin_m + 1e-6],
                       [2.0 + JET.front_m + 0.02, 0.0], [2.0 + JET.front_m + 0.04, 0.0], [-JET.rear_m - 0.05, 0.0]])
    np.testing.assert_array_equal(line_blocks(end, points, JET), [True, False, True, False, False])


@pytest.mark.parametrize("lookup, upto, wider",
                         [("blocked_near", 801, "blocked"), ("blocked_first", 401, "blocked_near")])
def test_the_partial_tables_are_the_body_swept_along_the_first_spans_only(lookup, upto, wider):
    """`blocked_near` (`blocked_first`) against the brute force over the parameter range [0, 2]
    ([0, 1]) of the three spans, the first 801 (401) of 1201 poses, within the table's bound; a
    point that blocks fewer spans also blocks more of them."""
    table = swept_table_for(PATHS, JACKAL)
    rng = np.random.default_rng(5)
    points = rng.uniform([table.x0, -2.5], [3.0, 2.5], (24, 2))
    got = np.stack([getattr(table, lookup)(p[None]) for p in points], axis=1)
    assert not (got & ~np.stack([getattr(table, wider)(p[None]) for p in points], axis=1)).any()
    got = got[SOME]
    distance = brute_distance(points, JACKAL, upto=upto)
    must = distance <= JACKAL.margin_m
    assert must.any() and not (must & ~got).any()
    assert not (got & (distance > JACKAL.margin_m + table.excess[SOME][:, None])).any()


def test_a_point_past_the_first_spans_blocks_the_whole_path_only():
    table = swept_table_for(PATHS, JACKAL)
    straight = int(np.flatnonzero((PATHS.choices == 2).all(axis=1))[0])  # straight ahead, 3 m
    ahead = np.array([[2.9, 0.0]])
    assert table.blocked(ahead)[straight] and not table.blocked_near(ahead)[straight]
    middle = np.array([[1.9, 0.0]])
    assert table.blocked_near(middle)[straight] and not table.blocked_first(middle)[straight]
