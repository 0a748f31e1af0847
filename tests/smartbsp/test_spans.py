"""The exact planner by dynamic programming over spans against the enumeration of every path."""
import numpy as np
import pytest

from smartbsp.cost import CostWeights
from smartbsp.grid import GridSpec
from smartbsp.paths import PathSet, all_choices, n_paths
from smartbsp.spans import SpanPaths, paths_for

# every size small enough to enumerate that the tests can afford; 3 rings is the fewest (a cubic
# spline needs four control points), 7 x 4 and 3 x 7 stretch one dimension
SIZES = [(2, 3), (3, 3), (4, 4), (5, 5), (7, 4), (4, 6), (3, 7), (6, 5)]


def random_grids(spec: GridSpec, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    density = rng.uniform(0.0, 0.6, (n, 1, 1))
    return (rng.random((n,) + spec.shape) >= density).astype(np.float32)


@pytest.mark.parametrize("sectors,rings", SIZES)
@pytest.mark.parametrize("cost", ["paper", "authors"])
def test_dp_finds_the_enumerated_optimum(sectors, rings, cost):
    spec = GridSpec(sectors=sectors, rings=rings, fov_deg=120.0, range_m=2.0)
    weights = CostWeights.preset(cost)
    if cost == "authors" and rings > 5:
        with pytest.raises(ValueError, match="couples more than 4 rows"):
            SpanPaths(spec, weights)
        return
    enum, dp = PathSet(spec, weights), SpanPaths(spec, weights)
    grids = random_grids(spec, 150, sectors * 10 + rings)
    np.testing.assert_array_equal(dp.feasible(grids), enum.feasible(grids))
    for k, (a, b) in enumerate(zip(enum.optimal_all(grids, range(sectors)), dp.optimal_all(grids, range(sectors)))):
        np.testing.assert_allclose(b.cost, a.cost, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(b.collides, a.collides)
        # the rows the programme returns are a path of that cost, scored by the enumeration
        cost_b, collides_b = enum.cost_of_choices(grids, b.choices, k)
        np.testing.assert_allclose(cost_b, b.cost, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(collides_b, b.collides)
        one = dp.optimal(grids[3:4], k)  # one grid takes the runtime's sparse path
        assert one.cost[0] == pytest.approx(a.cost[3], abs=1e-9)


@pytest.mark.parametrize("sectors,rings", [(5, 5), (7, 4)])
def test_every_path_scores_the_same_by_spans(sectors, rings):
    spec = GridSpec(sectors=sectors, rings=rings)
    enum, dp = PathSet(spec, inflation=0.05), SpanPaths(spec, inflation=0.05)
    choices = all_choices(spec)
    assert len(choices) == n_paths(spec)
    np.testing.assert_allclose(dp.curv_cost_of(choices), enum.curv_cost, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(dp.footprint_of(choices), enum.footprint)  # inflated footprints too
    for k in range(sectors):
        np.testing.assert_allclose(dp.free_cost_of(choices, k), enum.free_cost[k], rtol=1e-12, atol=1e-9)


def test_extra_collisions_reach_the_optimum():
    """A per-unit mask (the runtime's near-field hits) counts as collisions in both planners alike."""
    spec = GridSpec(sectors=5, rings=5)
    enum, dp = PathSet(spec), SpanPaths(spec)
    grids = random_grids(spec, 20, 3)
    units = dp.unit_points()
    hits = np.hypot(units[..., 0] - 0.9, units[..., 1] - 0.1).min(axis=1) < 0.15  # units passing near a point
    path_hits = dp.unit_hits_of(hits, enum.choices)
    assert 0 < path_hits.sum() < len(path_hits)
    for n in range(len(grids)):
        a = enum.optimal(grids[n:n + 1], 2, path_hits[None])
        b = dp.optimal(grids[n:n + 1], 2, dp.extra_from_hits(hits))
        assert b.cost[0] == pytest.approx(a.cost[0], abs=1e-9) and b.collides[0] == a.collides[0]


def test_paths_for_enumerates_only_small_grids():
    assert isinstance(paths_for(GridSpec()), PathSet)
    big = GridSpec(sectors=9, rings=9)
    assert n_paths(big) == 9 ** 8
    with pytest.raises(ValueError, match="use smartbsp.spans.SpanPaths"):
        PathSet(big)
    dp = paths_for(big)
    assert isinstance(dp, SpanPaths)
    free = np.ones((1, 9, 9), np.float32)
    best = dp.optimal(free, 4)
    assert best.choices[0].tolist() == [4] * 8 and not best.collides[0]  # straight ahead to the centre target
    blocked = free.copy()
    blocked[0, :, 3] = 0.0  # a whole ring: every path crosses it
    assert dp.optimal(blocked, 4).collides[0] and not dp.feasible(blocked)[0]
    blocked = free.copy()
    blocked[0, 4, 1:] = 0.0  # the centre sector beyond ring 0: the best path swerves around it
    best = dp.optimal(blocked, 4)
    assert not best.collides[0] and 4 not in best.choices[0][:-2].tolist()


def test_cells_on_every_path_as_the_enumeration_finds_them():
    spec = GridSpec()
    enum, dp = PathSet(spec, inflation=0.05), SpanPaths(spec, inflation=0.05)
    np.testing.assert_array_equal(dp.on_every_path(), enum.footprint.all(axis=0))
