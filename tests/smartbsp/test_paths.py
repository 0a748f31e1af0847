import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.interpolate import BSpline

from smartbsp import bspline
from smartbsp.cost import CostWeights
from smartbsp.datasets import make_grids
from smartbsp.grid import GridSpec
from smartbsp.paths import PathSet, all_choices, choice_index, control_points, probs_to_choices

SPEC = GridSpec()


@pytest.fixture(scope="module")
def paths():
    return PathSet(SPEC)


def naive_cell(x, y):
    """Cell of a point by the plain definition (None when it is not in the grid)."""
    r, a = math.hypot(x, y), math.degrees(math.atan2(y, x))
    if r < 0.5 or r > 3.0 or abs(a) > 50:
        return None
    return min(int((50 - a) // 20), 4), min(int(r // 0.5) - 1, 4)


def naive_cost(grid, choice, target, weights, samples=101):
    """One path scored with scipy's BSpline and plain loops: the oracle for the PathSet tables."""
    theta = [math.radians(40 - 20 * c) for c in choice]
    ctrl = [(0, 0), (0.75, 0)] + [(r * math.cos(t), r * math.sin(t)) for r, t in zip([1.25, 1.75, 2.25, 2.75], theta)]
    spline = BSpline(bspline.KNOTS, np.array(ctrl, float), 3)
    pts = spline(np.linspace(0, 3, samples))
    collides = any(c is not None and grid[c] == 0 for c in (naive_cell(x, y) for x, y in pts))
    tx, ty = 2.75 * math.cos(math.radians(40 - 20 * target)), 2.75 * math.sin(math.radians(40 - 20 * target))
    dist = math.hypot(pts[-1][0] - tx, pts[-1][1] - ty)
    return dist, collides, pts, spline


def test_choice_index_roundtrip():
    ch = all_choices()
    assert ch.shape == (625, 4)
    np.testing.assert_array_equal(choice_index(ch), np.arange(625))
    assert len({tuple(c) for c in ch}) == 625


def test_probs_to_choices_ignores_column_0():
    probs = np.full((5, 5), 0.2)
    probs[4, 0] = 0.9  # column 0 is not used
    probs[[1, 0, 3, 2], [1, 2, 3, 4]] = 0.5
    np.testing.assert_array_equal(probs_to_choices(probs), [1, 0, 3, 2])


def test_control_points_contract():
    cp = control_points(np.array([2, 2, 2, 2]), SPEC)
    np.testing.assert_allclose(cp, [[0, 0], [0.75, 0], [1.25, 0], [1.75, 0], [2.25, 0], [2.75, 0]], atol=1e-12)
    cp = control_points(np.array([0, 1, 3, 4]), SPEC)
    np.testing.assert_allclose(cp[2], [1.25 * math.cos(math.radians(40)), 1.25 * math.sin(math.radians(40))])
    np.testing.assert_allclose(cp[5], [2.75 * math.cos(math.radians(-40)), 2.75 * math.sin(math.radians(-40))])


def test_costs_match_oracles(paths):
    rng = np.random.default_rng(5)
    authors = PathSet(SPEC, CostWeights.preset("authors"))
    for idx in rng.choice(625, 25, replace=False):
        choice = paths.choices[idx]
        dist, _, pts, spline = naive_cost(np.ones((5, 5)), choice, 1, paths.weights)
        assert paths.dist_cost[1, idx] == pytest.approx(dist, abs=1e-12)
        d1, d2 = spline.derivative(1), spline.derivative(2)

        def integrand(u, d1=d1, d2=d2):
            a, b = d1(u), d2(u)
            return (a[0] * b[1] - a[1] * b[0]) ** 2 / np.hypot(*a) ** 5

        exact, _ = quad(integrand, 0, 3, points=[1, 2], limit=200)
        assert paths.curv_cost[idx] == pytest.approx(exact, rel=2e-3, abs=1e-9)
        menger = 0.0
        for p, q, s in zip(pts[:-2], pts[1:-1], pts[2:]):
            area2 = abs((q[0] - p[0]) * (s[1] - q[1]) - (q[1] - p[1]) * (s[0] - q[0]))
            sides = math.dist(p, q) * math.dist(q, s) * math.dist(p, s)
            menger += 2 * area2 / sides if sides > 0 else 0.0
        assert authors.curv_cost[idx] == pytest.approx(menger, rel=1e-9, abs=1e-9)


def dense_curvature_integral(spline, samples=4001):
    """The integral of squared curvature over arc length, by the trapezoid rule on a dense sampling."""
    u = np.linspace(0, 3, samples)
    d1, d2 = spline.derivative(1)(u), spline.derivative(2)(u)
    speed = np.hypot(d1[:, 0], d1[:, 1])
    integrand = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) ** 2 / speed ** 5  # kappa^2 ds/du
    return float(np.sum((integrand[1:] + integrand[:-1]) / 2 * np.diff(u)))


def test_exact_planner_agrees_with_plain_loop(paths):
    w = paths.weights
    grids = make_grids("density:0.25", 6, seed=11)
    curv = [dense_curvature_integral(naive_cost(grids[0], c, 0, w)[3]) for c in paths.choices]
    for grid in grids:
        for target in (0, 2, 4):
            oracle = []
            table = paths.collisions(grid[None])[0]
            for idx, choice in enumerate(paths.choices):
                dist, collides, _, _ = naive_cost(grid, choice, target, w)
                # the footprint follows the continuous curve: a superset of the 101 samples' cells
                # (equal to 20,001 samples', test_footprints_follow_the_continuous_curve)
                assert table[idx] or not collides
                oracle.append(w.dist * dist + w.curv * curv[idx] + w.obs * table[idx])
            plan = paths.optimal(grid[None], target)
            # the tables' curvature is within 0.2% of the integral (test_costs_match_oracles)
            assert plan.cost[0] == pytest.approx(min(oracle), rel=2e-3, abs=1e-6)
            assert oracle[int(choice_index(plan.choices)[0])] == pytest.approx(min(oracle), rel=4e-3, abs=1e-6)


def test_every_authors_grid_has_a_free_path(paths):
    grids = make_grids("authors", 5000, seed=3)
    assert (~paths.collisions(grids)).any(axis=1).all()
    for k in range(5):
        assert not paths.optimal(grids, k).collides.any()


def test_free_grid_optimum_goes_to_own_target(paths):
    free = np.ones((1, 5, 5), np.float32)
    for k in range(5):
        plan = paths.optimal(free, k)
        assert plan.choices[0, -1] == k and not plan.collides[0]
    assert paths.optimal(free, 2).choices[0].tolist() == [2, 2, 2, 2]


def test_collision_dominates_and_blocked_grid_collides(paths):
    assert paths.free_cost.max() < paths.weights.obs
    full = np.zeros((1, 5, 5), np.float32)
    assert paths.optimal(full, 0).collides[0]


def test_inflation_footprint_against_brute_force():
    inflated = PathSet(SPEC, inflation=0.1)
    base = PathSet(SPEC)
    assert (inflated.footprint >= base.footprint).all() and inflated.footprint.sum() > base.footprint.sum()
    decided = {True: 0, False: 0}  # cells the brute force decides, touched or not
    for idx in (0, 312, 624, 100):
        # a cell is touched when some sample lies within 0.1 m of a dense sampling of the cell
        rr, tt = np.meshgrid(np.linspace(0, 1, 60), np.linspace(0, 1, 60))
        for cell in range(25):
            row, col = divmod(cell, 5)
            r = SPEC.ring_edges[col] + rr * SPEC.ring_width
            t = SPEC.sector_edges_rad[row + 1] + tt * SPEC.sector_width_rad
            pts = np.stack([r * np.cos(t), r * np.sin(t)], -1).reshape(-1, 2)
            d = np.min(np.linalg.norm(inflated.points[idx][:, None] - pts[None], axis=-1))
            if d < 0.09:
                assert inflated.footprint[idx, cell]
                decided[True] += 1
            elif d > 0.12:
                assert not inflated.footprint[idx, cell]
                decided[False] += 1
    # the check decided most of the 4 x 25 cells, both ways (not only cells in the 0.09-0.12 m band)
    assert decided[True] >= 10 and decided[False] >= 10 and sum(decided.values()) >= 80, decided
    with pytest.raises(ValueError):
        PathSet(SPEC, inflation=-1)


def test_footprints_follow_the_continuous_curve():
    """The cells the B-spline passes through, against 20,001 samples per path: the 101 samples miss
    a cell corner on 182 paths of the paper grid; the footprint from the curve misses none."""
    from smartbsp import bspline
    from smartbsp.paths import footprint

    spec = GridSpec()
    paths = PathSet(spec)
    oracle = footprint(bspline.sample(paths.control_points, 20001)[0], spec)
    assert int((footprint(paths.points, spec) != oracle).any(axis=1).sum()) == 182
    np.testing.assert_array_equal(paths.footprint, oracle)
