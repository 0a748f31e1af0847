"""The route over the map of what was seen (deploy.route) against scipy's Dijkstra and by hand."""
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from deploy.route import RouteConfig, RouteMap


def route_cost(m: RouteMap, route: np.ndarray) -> float:
    costs = np.asarray(m._cell_costs()).reshape(m.shape[0] + 2, m.shape[1] + 2)[1:-1, 1:-1]
    ij = np.floor((route - m.origin) / m.cell_m).astype(int)
    steps = np.hypot(*np.diff(ij, axis=0).T)
    assert (np.abs(np.diff(ij, axis=0)) <= 1).all() and (steps > 0).all()  # 8-connected steps
    return float((steps * costs[ij[1:, 0], ij[1:, 1]]).sum())


def dijkstra_cost(m: RouteMap, start, goal) -> float:
    return float(dijkstra_costs(m, start).reshape(m.shape)[goal])


def dijkstra_costs(m: RouteMap, start) -> np.ndarray:
    """The same graph for scipy: an edge onto every cell that is not marked, length x its cost, and
    no diagonal edge past a marked cell; the cost from `start` to every cell, flat (inf: unreachable)."""
    costs = np.asarray(m._cell_costs()).reshape(m.shape[0] + 2, m.shape[1] + 2)[1:-1, 1:-1]
    nx, ny = m.shape
    rows, cols, weights = [], [], []
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if not (di or dj):
                continue
            i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
            a, b = i + di, j + dj
            ok = (a >= 0) & (a < nx) & (b >= 0) & (b < ny)
            i, j, a, b = i[ok], j[ok], a[ok], b[ok]
            c = costs[a, b]
            finite = np.isfinite(c) & np.isfinite(costs[a, j]) & np.isfinite(costs[i, b])
            rows.append((i * ny + j)[finite])
            cols.append((a * ny + b)[finite])
            weights.append(math.hypot(di, dj) * c[finite])
    graph = coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(nx * ny, nx * ny)).tocsr()
    return dijkstra(graph, indices=start[0] * ny + start[1])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_route_is_as_cheap_as_dijkstras_and_never_crosses_a_marked_cell(seed):
    rng = np.random.default_rng(seed)
    m = RouteMap(RouteConfig(margin_m=1.0), (0.0, 0.0), (3.0, 2.0))
    m.add(rng.uniform((-0.5, -0.5), (3.5, 2.5), (60, 2)), (1.5, 1.0))
    start, goal = m.cell((0.0, 0.0)), m.cell((3.0, 2.0))
    m.occupied[start] = m.occupied[goal] = False
    m._costs = m._cell_costs()
    route = m._search(start, goal)
    expected = dijkstra_cost(m, start, goal)
    assert route is not None and route_cost(m, route) == pytest.approx(expected, rel=1e-9)
    ij = np.floor((route - m.origin) / m.cell_m).astype(int)
    assert not m.occupied[ij[:, 0], ij[:, 1]].any()


def test_on_an_empty_map_the_waypoint_is_on_the_line_to_the_goal():
    m = RouteMap(RouteConfig(), (0.0, 0.0), (5.0, 0.0))
    np.testing.assert_allclose(m.waypoint((0.0, 0.0), 0.0), (1.5, 0.0), atol=1e-9)
    np.testing.assert_allclose(m.waypoint((4.0, 0.0), 0.1), (5.0, 0.0))  # the goal within the look-ahead


def test_points_beyond_the_mapping_range_and_outside_the_map_are_not_marked():
    m = RouteMap(RouteConfig(max_range_m=2.0, margin_m=1.0), (0.0, 0.0), (2.0, 0.0))
    m.add(np.array([[1.95, 0.0], [2.05, 0.0], [50.0, 0.0]]), (0.0, 0.0))
    assert m.occupied.sum() == 1 and m.occupied[m.cell((1.95, 0.0))]


def test_the_cells_just_behind_a_point_along_its_beam_are_costly_never_forbidden():
    """A wall seen from the origin: the cells up to `behind_m` beyond each point, along the beam from
    the LiDAR (straight on and slanting), cost `behind_cost`; the cells before the wall, or farther
    behind, do not; a goal in that band is still reached."""
    c = RouteConfig()
    m = RouteMap(c, (0.0, 0.0), (4.0, 0.0))
    m.add(np.stack([np.full(81, 1.0), np.linspace(-1.0, 1.0, 81)], axis=1), (0.0, 0.0))
    slant = (1.0, 0.8) + (c.behind_m - 0.02) * np.array([1.0, 0.8]) / math.hypot(1.0, 0.8)
    for behind in ((1.1, 0.0), (1.0 + c.behind_m - 0.02, 0.0), tuple(slant)):
        assert m.behind[m.cell(behind)] and not m.occupied[m.cell(behind)]
    for clear in ((0.85, 0.0), (1.0 + c.behind_m + 0.15, 0.0), (1.2, 1.3)):
        assert not m.behind[m.cell(clear)]
    costs = np.asarray(m._cell_costs()).reshape(m.shape[0] + 2, m.shape[1] + 2)[1:-1, 1:-1]
    far = m.cell((1.0 + c.behind_m - 0.02, 0.0))  # beyond the wall's clearance band
    assert costs[far] == c.behind_cost
    walled = RouteMap(c, (0.0, 0.0), (1.15, 0.0))  # the goal in the band
    walled.add(np.array([[1.0, y] for y in np.linspace(-3.0, 3.0, 241)]), (0.0, 0.0))
    assert walled.waypoint((0.0, 0.0), 0.0) is not None


def test_a_car_beside_an_obstacle_still_gets_a_route_and_a_walled_in_goal_its_nearest_reachable_cell():
    m = RouteMap(RouteConfig(), (0.0, 0.0), (3.0, 0.0))
    m.add(np.array([[0.0, 0.12]]), (0.0, 0.0))  # inside the car's clearance: costly, not forbidden
    assert m.waypoint((0.0, 0.0), 0.0) is not None
    ring = 0.5 * np.stack([np.cos(np.linspace(0, 2 * math.pi, 200)), np.sin(np.linspace(0, 2 * math.pi, 200))], 1)
    closed = RouteMap(RouteConfig(), (0.0, 0.0), (3.0, 0.0))
    closed.add(ring + (3.0, 0.0), (3.0, 0.0))  # the goal inside a closed wall
    assert closed.waypoint((0.0, 0.0), 0.0) is not None
    # the route ends outside the wall at the cell nearest the goal among those scipy's Dijkstra
    # reaches from the start
    end = closed.route[-1]
    centres = closed.origin + (np.argwhere(np.ones(closed.shape)) + 0.5) * closed.cell_m
    reached = np.isfinite(dijkstra_costs(closed, closed.cell((0.0, 0.0))))
    nearest = np.hypot(*(centres[reached] - (3.0, 0.0)).T).min()
    assert math.dist(end, (3.0, 0.0)) == pytest.approx(nearest, abs=1e-9) and math.dist(end, (3.0, 0.0)) > 0.5
    # walled in where it stands, with no cell nearer the goal: no route
    boxed = RouteMap(RouteConfig(), (0.0, 0.0), (3.0, 0.0))
    boxed.occupied[:] = True
    boxed.occupied[boxed.cell((0.0, 0.0))] = False
    boxed._costs = None
    assert boxed.waypoint((0.0, 0.0), 0.0) is None


def test_the_route_is_searched_again_once_its_period_is_over():
    m = RouteMap(RouteConfig(period_s=0.5), (0.0, 0.0), (5.0, 0.0))
    first = m.waypoint((0.0, 0.0), 0.0)
    m.add(np.array([[1.0, 0.0]]), (0.0, 0.0))  # on the line: the route must bend round it
    np.testing.assert_array_equal(m.waypoint((0.0, 0.0), 0.4), first)  # not yet searched again
    assert abs(first[1]) < 1e-9 and abs(m.waypoint((0.0, 0.0), 0.5)[1]) > 0.05


def test_a_search_out_of_work_heads_for_the_cell_nearest_the_goal():
    """A long wall across the way and only 50 expansions: the route ends short of the goal, on the
    near side of the wall, where the search got to; with the work to go round, it reaches the goal."""
    m = RouteMap(RouteConfig(max_expansions=50, margin_m=3.0), (0.0, 0.0), (4.0, 0.0))
    m.add(np.stack([np.full(41, 2.0), np.linspace(-2.0, 2.0, 41)], axis=1), (0.0, 0.0))
    m._costs = m._cell_costs()
    route = m._search(m.cell((0.0, 0.0)), m.cell((4.0, 0.0)))
    assert route is not None and np.hypot(*(route[-1] - (4.0, 0.0))) > 1.0
    assert route[-1][0] < 2.0  # it stopped on the near side of the wall
    full = RouteMap(RouteConfig(margin_m=3.0), (0.0, 0.0), (4.0, 0.0))
    full.occupied = m.occupied
    full._costs = full._cell_costs()
    np.testing.assert_allclose(full._search(full.cell((0.0, 0.0)), full.cell((4.0, 0.0)))[-1], (4.0, 0.0), atol=1e-9)


@pytest.mark.parametrize("max_expansions", [3, 10 ** 6])
def test_a_search_that_finds_no_cell_nearer_the_goal_than_the_start_gives_no_route(max_expansions):
    """Only the start's cell and a line of cells leading away from the goal are free: whether the
    search runs out of work or of cells, nothing nearer the goal than the start is found, and
    there is no route (not the start's own one-cell route)."""
    m = RouteMap(RouteConfig(max_expansions=max_expansions), (0.0, 0.0), (3.0, 0.0))
    m.occupied[:] = True
    i, j = m.cell((0.0, 0.0))
    m.occupied[i, j - 10:j + 1] = False  # 1 m of cells west of the start, the goal east
    m._costs = m._cell_costs()
    assert m._search((i, j), m.cell((3.0, 0.0))) is None


def test_a_background_search_gives_the_same_route_once_it_is_done():
    """On the car the search runs in a thread: the first call has no route yet (None: the planner
    aims at the goal), a call after the thread is done has the route the search in the loop finds."""
    rng = np.random.default_rng(4)
    points = rng.uniform((0.5, -1.5), (4.5, 1.5), (80, 2))
    here = RouteMap(RouteConfig(), (0.0, 0.0), (5.0, 0.0))
    here.add(points, (0.0, 0.0))
    expected = here.waypoint((0.0, 0.0), 0.0)
    behind = RouteMap(RouteConfig(background=True), (0.0, 0.0), (5.0, 0.0))
    behind.add(points, (0.0, 0.0))
    first = behind.waypoint((0.0, 0.0), 0.0)
    behind._worker.join(timeout=30.0)
    assert first is None and not behind._worker.is_alive()
    np.testing.assert_array_equal(behind.waypoint((0.0, 0.0), 0.1), expected)
    np.testing.assert_array_equal(behind.route, here.route)


def test_a_wall_across_the_way_as_long_as_the_trip_is_rounded():
    """The paper's scenario 2: a 20 m wall across the way to a goal 20 m off. The map's margin grows
    with the trip (`margin_fraction`), so the route goes round the wall's end (|y| > 10 m) rather than
    stopping at the map's edge."""
    m = RouteMap(RouteConfig(max_expansions=10 ** 6), (0.0, 0.0), (20.0, 0.0))
    ys = np.linspace(-10.0, 10.0, 401)
    for y in (-8.0, -4.0, 0.0, 4.0, 8.0):  # the whole face, seen from within the mapping range
        m.add(np.stack([np.full_like(ys, 8.0), ys], axis=1), (7.0, y))
    assert m.waypoint((7.0, 0.0), 0.0) is not None
    route = m.route
    np.testing.assert_allclose(route[-1], (20.0, 0.0), atol=m.cell_m)
    assert np.abs(route[:, 1]).max() > 10.0
    # with a fixed 4 m margin the wall closes the map from edge to edge: no way round, and the route
    # ends on the wall's near face, at the cell nearest the goal
    narrow = RouteMap(RouteConfig(margin_fraction=0.0), (0.0, 0.0), (20.0, 0.0))
    for y in (-8.0, -4.0, 0.0, 4.0, 8.0):
        narrow.add(np.stack([np.full_like(ys, 8.0), ys], axis=1), (7.0, y))
    assert narrow.waypoint((7.0, 0.0), 0.0) is not None
    assert 7.5 < narrow.route[-1][0] < 8.0 and abs(narrow.route[-1][1]) < 0.2



@pytest.mark.parametrize("radius", [0.0, 1.0, 1.4, 1.5, 2.0, 2.7, 4.4, 5.0])
def test_the_cost_maps_dilation_is_every_cell_within_the_radius_of_a_marked_one(radius):
    """Against the brute force: a cell is dilated when some marked cell's centre lies within
    `radius` cells of its own (the disc of the vehicle's clearance and the soft band)."""
    from deploy.route import dilate

    mask = np.random.default_rng(int(radius * 10)).random((23, 31)) < 0.04
    marked = np.argwhere(mask)
    cells = np.argwhere(np.ones_like(mask))
    d2 = ((cells[:, None, :] - marked[None, :, :]) ** 2).sum(axis=-1)
    expected = (d2 <= radius * radius).any(axis=1).reshape(mask.shape)
    np.testing.assert_array_equal(dilate(mask, radius), expected)


def test_a_gap_narrower_than_the_vehicles_lane_is_rounded_where_a_way_round_is_not_too_long():
    """A wall across the way with a 0.25 m gap in it (the clutter generator's narrowest, which the
    JetRacer with 3 cm kept each side passes only dead straight) and its ends 8 m off the line: the
    route goes round a wall's end, some 13 m longer, at the default lane cost (300 per cell), and
    through the gap at the old 25 (with session 18's soft band at 3), where that detour costs more
    than the gap (its one costly cell and the two behind the wall's points, 25 each)."""
    def crossing(config):
        m = RouteMap(config, (0.0, 0.0), (4.0, 0.0))
        ys = np.arange(-8.0, 8.0 + 1e-9, 0.02)
        wall = np.stack([np.full_like(ys, 2.0), ys], axis=1)
        for y in (-7.0, -5.0, -3.0, -1.0, 0.0, 1.0, 3.0, 5.0, 7.0):
            m.add(wall[np.abs(wall[:, 1]) >= 0.125], (1.0, y))
        assert m.waypoint((0.0, 0.0), 0.0) is not None
        np.testing.assert_allclose(m.route[-1], (4.0, 0.0), atol=m.cell_m)
        at_wall = m.route[np.abs(m.route[:, 0] - 2.0) < 0.05]
        return np.abs(at_wall[:, 1]).min()

    config = RouteConfig(margin_m=10.0, max_expansions=10 ** 6, clearance_m=0.135)
    assert crossing(config) > 8.0  # round an end
    assert crossing(replace(config, blocked_cost=25.0, soft_cost=3.0)) < 0.1  # through the gap


def test_a_gap_in_the_soft_band_is_rounded_where_the_way_round_is_short_and_taken_at_the_old_cost():
    """A wall across the way 2.5 m each side of the line, with a 0.6 m gap in it: every cell of the
    gap lies in the soft band (within 0.435 m of a point), none in the lane. At the default soft cost
    (20) the route goes round a wall's end, about 3 m longer; at session 18's 3 it goes through."""
    def crossing(config):
        m = RouteMap(config, (0.0, 0.0), (4.0, 0.0))
        ys = np.arange(-2.5, 2.5 + 1e-9, 0.02)
        m.add(np.stack([np.full_like(ys, 2.0), ys], axis=1)[np.abs(ys) >= 0.3], (1.0, 0.0))
        assert m.waypoint((0.0, 0.0), 0.0) is not None
        at_wall = m.route[np.abs(m.route[:, 0] - 2.0) < 0.05]
        assert route_cost(m, m.route) == pytest.approx(dijkstra_cost(m, m.cell((0.0, 0.0)), m.cell((4.0, 0.0))))
        return np.abs(at_wall[:, 1]).min()

    config = RouteConfig(margin_m=4.0, clearance_m=0.135)
    assert config.soft_cost == 20.0
    assert crossing(config) > 2.5  # round an end
    assert crossing(replace(config, soft_cost=3.0)) < 0.1  # through the gap


def test_ground_driven_over_costs_more_and_the_route_takes_new_ground_beside_it():
    """`cover`: every cell within `covered_radius_m` of a place driven over costs `covered_cost`
    (brute force over cell centres, give or take half a cell's diagonal), and a route along a line
    driven end to end keeps off it where new ground beside it is cheaper; with the cost at 1 it runs
    on the line."""
    c = RouteConfig(margin_m=1.0)
    m = RouteMap(c, (0.0, 0.0), (4.0, 0.0))
    rng = np.random.default_rng(3)
    places = rng.uniform((0.0, -0.5), (4.0, 0.5), (5, 2))
    for xy in places:
        m.cover(xy)
    centres = m.origin + (np.argwhere(np.ones(m.shape)) + 0.5) * m.cell_m
    d = np.hypot(*(centres[:, None, :] - places[None]).transpose(2, 0, 1)).min(axis=1).reshape(m.shape)
    half_diagonal = m.cell_m / math.sqrt(2.0)
    assert m.covered[d <= c.covered_radius_m - half_diagonal].all()
    assert not m.covered[d > c.covered_radius_m + half_diagonal].any()
    costs = np.asarray(m._cell_costs()).reshape(m.shape[0] + 2, m.shape[1] + 2)[1:-1, 1:-1]
    assert (costs[m.covered] == c.covered_cost).all() and (costs[~m.covered] == 1.0).all()

    def off_line(config):
        driven = RouteMap(config, (0.0, 0.0), (4.0, 0.0))
        for x in np.arange(0.0, 4.0 + 1e-9, 0.05):
            driven.cover((x, 0.0))
        assert driven.waypoint((0.0, 0.0), 0.0) is not None
        middle = driven.route[np.abs(driven.route[:, 0] - 2.0) < 1.0]
        return np.abs(middle[:, 1]).min()

    assert off_line(c) > c.covered_radius_m
    assert off_line(replace(c, covered_cost=1.0)) < 0.05


def test_the_default_search_finishes_a_route_that_crosses_lane_cells_far_from_the_start():
    """The goal inside a ring of points with one gap 0.25 m wide, narrower than the vehicle's lane:
    the cheapest route crosses lane cells (300 each) only at its end, so A* first expands every
    cheaper cell, most of the map's 26,000. With the default bound it still ends at the goal, as
    cheap as scipy's Dijkstra; session 13's bound of 6,000 stopped short of the ring."""
    start, goal = (0.0, 0.0), (10.0, 0.0)
    half_gap = math.asin(0.125 / 0.6)
    angles = np.linspace(-math.pi, math.pi, 400, endpoint=False)
    angles = angles[np.abs(np.abs(angles) - math.pi) > half_gap]  # the gap faces the car
    ring = np.asarray(goal) + 0.6 * np.stack([np.cos(angles), np.sin(angles)], axis=1)

    def route_of(config):
        m = RouteMap(config, start, goal)
        m.add(ring, goal)  # seen from inside: the cells behind the points lie outside the ring
        assert m.waypoint(start, 0.0) is not None
        return m

    m = route_of(RouteConfig(clearance_m=0.135))
    np.testing.assert_allclose(m.route[-1], goal, atol=m.cell_m)
    assert route_cost(m, m.route) == pytest.approx(dijkstra_cost(m, m.cell(start), m.cell(goal)), rel=1e-9)
    short = route_of(RouteConfig(clearance_m=0.135, max_expansions=6000))
    assert math.dist(short.route[-1], goal) > 0.6  # out of work before the ring


@pytest.mark.parametrize("distance", [0.5, 7.0, 30.0, 120.0, 600.0])
def test_the_default_bound_covers_every_cell_of_a_map(distance):
    """`max_expansions` exceeds the cells of any map a RouteMap makes (at most `max_cells` and its
    edge rows), along an axis and diagonally, so that the default search always finishes."""
    config = RouteConfig()
    for angle in (0.0, 0.4, math.pi / 4):
        m = RouteMap(config, (0.0, 0.0), (distance * math.cos(angle), distance * math.sin(angle)))
        assert m.shape[0] * m.shape[1] < config.max_expansions


@pytest.mark.parametrize("field, value", [("covered_cost", 0.5), ("covered_radius_m", -0.1), ("soft_cost", 0.9)])
def test_a_cost_below_one_or_a_negative_radius_is_refused_by_name(field, value):
    with pytest.raises(ValueError, match=field):
        RouteConfig(**{field: value})
