"""Algorithm 1's branches, each from a hand-made scan, with actors whose choices are known."""
import math

import numpy as np
import pytest

from deploy.planner import NEAR_RASTER_M, Planner, PlannerConfig
from smartbsp.grid import GridSpec, bin_points
from smartbsp.paths import choice_index

SPEC = GridSpec()
CENTRES = SPEC.cell_centers()


class RadialActors:
    """Actor k always picks row k in every ring: the straight radial path to its own target."""

    def __init__(self):
        self.calls = 0

    def probs(self, grids):
        self.calls += 1
        out = np.full((len(grids), 5, 5, 5), 0.01, np.float32)
        for k in range(5):
            out[:, k, k, :] = 0.96
        return out


def radial_index(k):
    return int(choice_index(np.array([k] * 4)))


CELLS = PlannerConfig(inflation=0.0, body=None, max_curvature=0.0)


@pytest.fixture
def planner():
    # cell-exact collisions (no body: the cells decide), so each hand-made grid's free paths are the
    # ones counted in its test
    return Planner(RadialActors(), CELLS)


def test_default_inflation_blocks_paths_grazing_an_occupied_cell():
    """A path whose samples stay out of an occupied cell but pass within 0.05 m of it collides by
    default: the margin the cells alone do not give the car."""
    exact = Planner(None, CELLS)
    inflated = Planner(None, PlannerConfig(body=None))
    assert inflated.config.inflation == 0.05
    grid = bin_points(CENTRES[1, 1][None])  # ring 1, left of centre
    free_exact = ~exact.paths.collisions(grid[None])[0]
    free_inflated = ~inflated.paths.collisions(grid[None])[0]
    assert free_inflated.sum() < free_exact.sum() and not (free_inflated & ~free_exact).any()
    # the paths only the cell-exact check calls free all pass within 0.05 m of the occupied cell
    from smartbsp.grid import distance_to_cells
    for i in np.flatnonzero(free_exact & ~free_inflated)[:20]:
        d = distance_to_cells(exact.paths.points[i], SPEC)[:, 1 * 5 + 1]
        assert 0.0 < d.min() <= 0.05 + 0.01  # samples 3 cm apart: the curve comes nearer than they do


def test_nothing_observed_heads_straight_for_goal(planner):
    plan = planner.plan(np.empty((0, 2)), (1.0, 1.0))
    assert plan.ok and plan.source == "direct" and plan.nearest_actor == -1
    direction = plan.path[-1] / np.linalg.norm(plan.path[-1])
    np.testing.assert_allclose(direction, [math.sqrt(0.5)] * 2, atol=1e-12)
    assert np.linalg.norm(plan.path[-1]) == pytest.approx(math.sqrt(2))  # goal inside range: ends on it
    assert planner.actors.calls == 0
    far = planner.plan(np.array([[-1.0, 0.0], [0.2, 5.0]]), (20.0, 0.0))  # points outside the grid only
    assert far.source == "direct" and far.path[-1, 0] == pytest.approx(2.75)


@pytest.mark.parametrize("goal, actor", [((5, 0), 2), ((1, 1), 0), ((-3, 1), 0), ((1, -0.4), 3), ((0, -4), 4)])
def test_nearest_actor_by_goal_direction(planner, goal, actor):
    assert planner.nearest_actor_to(goal) == actor


def test_free_actor_path_is_taken(planner):
    plan = planner.plan(CENTRES[0, 3][None], (5.0, 0.0))  # an obstacle far left
    assert plan.ok and plan.source == "actor" and plan.chosen_actor == 2
    np.testing.assert_array_equal(plan.path, planner.paths.points[radial_index(2)])
    assert plan.cost["obs"] == 0 and plan.cost["dist"] == pytest.approx(0.0, abs=1e-12)
    assert planner.actors.calls == 1


def test_collision_switches_to_least_curvature_free_actor(planner):
    points = CENTRES[2, 2][None]  # straight ahead, ring 2
    plan = planner.plan(points, (5.0, 0.0))
    grid = bin_points(points)
    free = [k for k in range(5) if not planner.paths.cost_of(grid[None], [radial_index(k)], k)[1][0]]
    assert 2 not in free and free
    expected = min(free, key=lambda k: planner.paths.curv_cost[radial_index(k)])
    assert plan.ok and plan.source == "fallback_target" and plan.nearest_actor == 2 and plan.chosen_actor == expected
    assert plan.cost["obs"] == 0
    assert planner.stats.fallbacks == 1 and planner.stats.by_source["fallback_target"] == 1


def test_all_actors_collide_then_exact_planner(planner):
    # every radial path is blocked, and 46 of the 625 paths are free
    points = CENTRES[[0, 1, 2, 3, 4], [4, 4, 2, 4, 4]]
    grid = bin_points(points)
    assert planner.paths.collisions(grid[None])[0, [radial_index(k) for k in range(5)]].all()
    plan = planner.plan(points, (5.0, 0.0))
    assert plan.ok and plan.source == "exact_fallback" and plan.cost["obs"] == 0
    assert planner.paths.optimal(bin_points(points)[None], 2).cost[0] == pytest.approx(plan.cost["total"])


def test_no_free_path_stops(planner):
    wall = CENTRES[:, 1]  # ring 1 blocked across the whole field of view
    plan = planner.plan(wall, (5.0, 0.0))
    assert not plan.ok and plan.source == "blocked" and plan.cost["obs"] == 1
    assert planner.stats.by_source["blocked"] == 1


@pytest.mark.parametrize("actors", [RadialActors, None])
def test_a_cell_on_every_path_blocks_without_running_the_actors(actors):
    """Ring 0 straight ahead is on all 625 paths: occupied, the plan is what the exact planner finds
    when every path collides, and the actors are not run."""
    planner = Planner(actors and actors(), PlannerConfig(body=None))
    assert np.flatnonzero(planner.paths.footprint.all(axis=0)).tolist() == [2 * 5 + 0]
    rng = np.random.default_rng(4)
    for goal in [(5.0, 0.0), (1.0, 2.0), (2.0, -3.0)]:
        points = np.concatenate([CENTRES[2, 0][None], CENTRES.reshape(-1, 2)[rng.random(25) < 0.3]])
        plan = planner.plan(points, goal)
        nearest = planner.nearest_actor_to(goal)
        best = planner.paths.optimal(bin_points(points)[None], nearest)
        assert not plan.ok and plan.source == "blocked" and plan.cost["obs"] == 1 and best.collides[0]
        np.testing.assert_array_equal(plan.path, planner.paths.points[best.index[0]])
        assert plan.cost["total"] == pytest.approx(best.cost[0])
    assert actors is None or planner.actors.calls == 0


def test_nearest_actor_is_the_nearest_sector_centre(planner):
    bearings = np.random.default_rng(5).uniform(-math.pi, math.pi, 2000)
    half = SPEC.half_fov_rad
    for b in bearings:
        want = int(np.argmin(np.abs(SPEC.sector_centers_rad - np.clip(b, -half, half))))
        assert planner.nearest_actor_to((math.cos(b), math.sin(b))) == want


def test_exact_planner_alone():
    exact = Planner(None)
    plan = exact.plan(CENTRES[2, 2][None], (5.0, 0.0))
    assert plan.ok and plan.source == "exact" and exact.stats.fallbacks == 0


def test_stop_zone():
    planner = Planner(None, PlannerConfig())
    assert planner.plan(np.array([[0.3, 0.0]]), (5, 0)).safety_stop
    assert not planner.plan(np.array([[0.3, 0.5]]), (5, 0)).safety_stop  # beside the car
    assert not planner.plan(np.array([[-0.3, 0.0]]), (5, 0)).safety_stop  # behind
    assert not planner.plan(np.array([[np.nan, 0.0]]), (5, 0)).safety_stop
    assert planner.stats.safety_stops == 1


def test_grid_geometry_follows_the_sensor():
    planner = Planner(RadialActors(), PlannerConfig(spec=GridSpec(fov_deg=120, range_m=0.8)))
    plan = planner.plan(np.array([[0.5, 0.0]]), (3.0, 0.0))
    assert plan.grid[2, 2] == 0 and plan.source != "actor"
    assert np.hypot(*plan.path[-1]) == pytest.approx(0.8 * 5.5 / 6)


def test_a_point_too_close_for_the_grid_rules_out_the_direct_path(planner):
    near = np.array([[0.3, -0.25]])  # inside the inner radius, beside the stop zone: not binned
    plan = planner.plan(near, (1.0, -1.0))
    assert (plan.grid == 1).all() and not plan.safety_stop
    assert plan.source == "actor" and plan.path[1, 1] == pytest.approx(0.0, abs=0.02)  # starts straight ahead
    assert planner.plan(np.array([[-0.3, -0.25]]), (1.0, -1.0)).source == "direct"  # behind: not observed


def test_paths_passing_a_point_too_near_for_the_grid_collide():
    # cell-exact grid collisions: with the default inflation the point's ring-0 cell alone blocks
    # every path, and this test is about the near-field check
    planner = Planner(None, CELLS)
    # inside the near radius, just right of the straight start (outside the ring-0 cell straight
    # ahead, which every path's continuous curve crosses)
    near = np.array([[0.55, -0.11]])
    hits = planner.near_collisions(near)
    # brute force over every sample of every path: the raster lookup never misses a pass within the
    # clearance, and flags nothing farther than two raster half-diagonals beyond it
    d = np.linalg.norm(planner.paths.points - near[0], axis=-1).min(axis=1)
    c = planner.config.near_clearance_m
    assert (hits >= (d <= c)).all() and (hits <= (d <= c + NEAR_RASTER_M * np.sqrt(2))).all()
    assert hits.any() and not hits.all()
    rng = np.random.default_rng(4)
    for point in rng.uniform([0.0, -0.6], [0.6, 0.6], size=(40, 2)):
        d = np.linalg.norm(planner.paths.points - point, axis=-1).min(axis=1)
        hits = planner.near_collisions(point[None])
        assert (hits >= (d <= c)).all() and (hits <= (d <= c + NEAR_RASTER_M * np.sqrt(2))).all()
    clearance = planner.config.near_clearance_m
    plan = planner.plan(near, (1.0, -2.0))  # the goal is on the point's side
    assert plan.ok and np.linalg.norm(plan.path - near[0], axis=1).min() > clearance
    off = Planner(None, PlannerConfig(near_clearance_m=0.0, inflation=0.0, body=None, max_curvature=0.0))
    assert np.linalg.norm(off.plan(near, (1.0, -2.0)).path - near[0], axis=1).min() < clearance
    # behind the LiDAR or beyond the near radius: not near, so the unchecked optimum comes back
    for other in ([[-0.3, -0.12]], [[2.0, -2.0]]):
        np.testing.assert_array_equal(planner.plan(np.array(other), (1.0, -2.0)).path,
                                      off.plan(np.array(other), (1.0, -2.0)).path)


def test_points_decide_what_is_free_the_cells_what_the_actors_see():
    """A point 0.2 m beside the straight path, inside the cell it crosses: the cells call that path
    blocked, the JetRacer's swept body (0.085 m half width + 0.03 m margin) passes it."""
    point = CENTRES[2, 2][None] + np.array([[0.0, 0.2]])
    goal = (5.0, 0.0)
    by_points = Planner(RadialActors()).plan(point, goal)
    by_cells = Planner(RadialActors(), CELLS).plan(point, goal)
    assert by_points.source == "actor" and by_points.chosen_actor == 2
    assert by_cells.source == "fallback_target"
    np.testing.assert_array_equal(by_points.grid, by_cells.grid)  # the same grid for the actors
    # the exact planner: the least-cost path of those the points leave free
    exact = Planner(None)
    plan = exact.plan(point, goal)
    free = ~exact._swept.blocked(point)
    costs = np.where(free, exact.paths.free_cost[2], np.inf)
    assert plan.source == "exact" and plan.cost["total"] == pytest.approx(costs.min())
    # a wall of points across the way: nothing is free, the car stops
    wall = np.stack([np.full(80, 1.0), np.linspace(-2.0, 2.0, 80)], axis=1)
    assert Planner(RadialActors()).plan(wall, goal).source == "blocked"


def test_the_temporary_target_persists_on_its_side_until_the_normalized_target_is_free():
    """Algorithm 1: blocked straight ahead, the paper's least-curvature fallback (radial paths 1 and 3,
    mirror images: whichever rounding favours); blocked there too, a fresh choice swings to the mirror
    side, the persistent temporary target stays on its side; once the straight path is free, the
    normalized target again."""
    planner = Planner(RadialActors(), CELLS)
    goal = (5.0, 0.0)
    ahead = CENTRES[2, 3][None]
    first = planner.plan(ahead, goal)
    k = first.chosen_actor
    assert first.source == "fallback_target" and k in (1, 3) and planner.temporary_target == k
    side = k - 2
    there_too = np.concatenate([ahead, CENTRES[k, 3][None]])
    second = planner.plan(there_too, goal)
    assert second.source == "fallback_target" and second.chosen_actor == k + side
    fresh = Planner(RadialActors(), CELLS).plan(there_too, goal)
    assert fresh.chosen_actor == 4 - k  # deciding afresh every cycle: a swing to the other side
    assert planner.plan(CENTRES[0, 4][None], goal).source == "actor" and planner.temporary_target is None
    # the side flips only when its own targets are all blocked
    planner.plan(ahead, goal)
    k = planner.temporary_target
    side_blocked = CENTRES[[2, k, k + (k - 2)], [3, 3, 3]]
    assert planner.plan(side_blocked, goal).chosen_actor == 4 - k


def test_the_exact_planner_commits_to_a_side_too():
    planner = Planner(None, CELLS)
    goal = (5.0, 0.0)
    wall = CENTRES[[1, 2, 3], [4, 4, 4]]  # rows 1-3 of ring 4: only targets 0 and 4 can be reached
    first = planner.plan(wall, goal)
    assert first.source == "exact" and first.chosen_actor == 0 and planner.temporary_target == 0  # a tie: left
    # the way to target 0 gets dearer (ring 1 row 0 blocked): a fresh choice goes right, the car keeps left
    dearer = np.concatenate([wall, CENTRES[0, 1][None]])
    assert Planner(None, CELLS).plan(dearer, goal).chosen_actor == 4
    assert planner.plan(dearer, goal).chosen_actor == 0


def test_undrivable_paths_count_as_colliding():
    from smartbsp.vehicle import JETRACER

    planner = Planner(RadialActors())
    limit = planner.config.max_curvature
    assert limit == pytest.approx(0.9 / JETRACER.min_turning_radius_m)
    over = np.abs(planner.paths.curvature).max(axis=1) > limit
    np.testing.assert_array_equal(planner.undrivable, over)
    assert over.sum() == 496  # most of the 625 paths: the car cannot drive a wiggle
    rng = np.random.default_rng(3)
    chosen = []
    for _ in range(30):
        points = CENTRES.reshape(-1, 2)[rng.random(25) < 0.25] + rng.normal(0.0, 0.1, (1, 2))
        plan = planner.plan(points, (5.0, rng.uniform(-3, 3)))
        if plan.ok and plan.source != "direct":
            chosen.append(np.abs(plan_curvature(planner, plan)).max())
    assert len(chosen) >= 10 and max(chosen) <= limit
    # a geometry whose paths are all tighter than the car (the 0.8 m car-test sensors) keeps the limit off
    tight = Planner(None, PlannerConfig(spec=GridSpec(fov_deg=120, range_m=0.8)))
    assert tight.undrivable is None


def plan_curvature(planner, plan):
    index = np.flatnonzero((planner.paths.control_points == plan.control_points).all(axis=(1, 2)))[0]
    return planner.paths.curvature[index]


@pytest.mark.parametrize("radius, free_poses", [(2.8, 801), (1.6, 401)])
def test_a_wall_far_ahead_leaves_a_partial_path_and_a_near_wall_none(radius, free_poses):
    """An arc of posts 2.8 m out across the whole view blocks every path of the Jackal's body over
    its whole length, not over its first two spans: the plan is "partial" (ok, the car drives on and
    replans), the path's first two spans clear of every point by the body's margin (brute force
    over the densely sampled path). At 1.6 m the first two spans are blocked too, and the partial
    path is one free over its first span. At 1.2 m no path is free even so: blocked. Off: blocked."""
    from dataclasses import replace

    from deploy.stack import build_planner
    from smartbsp import bspline
    from smartbsp.vehicle import JACKAL

    planner = build_planner("exact", GridSpec(), JACKAL)
    bearings = np.radians(np.linspace(-70.0, 70.0, 141))
    ring = np.stack([np.cos(bearings), np.sin(bearings)], axis=1)
    far = radius * ring
    plan = planner.plan(far, (5.0, 0.0))
    assert plan.ok and plan.source == "partial" and planner._swept.blocked(far).all()
    assert planner._swept.blocked_near(far).all() == (free_poses == 401)
    dense = bspline.sample(plan.control_points[None], 1201)[0][0][:free_poses]  # the first spans
    d = np.diff(dense, axis=0)
    heading = np.arctan2(d[:, 1], d[:, 0])
    body = planner.config.body
    for (x, y), h in zip(dense[:-1], heading):
        u = (far[:, 0] - x) * np.cos(h) + (far[:, 1] - y) * np.sin(h)
        v = -(far[:, 0] - x) * np.sin(h) + (far[:, 1] - y) * np.cos(h)
        du = np.maximum(np.maximum(u - body.front_m, -body.rear_m - u), 0.0)
        dv = np.maximum(np.abs(v) - body.half_width_m, 0.0)
        assert (np.hypot(du, dv) > body.margin_m).all()
    assert planner.plan(1.2 * ring, (5.0, 0.0)).source == "blocked"
    off = build_planner("exact", GridSpec(), JACKAL)
    off.config = replace(off.config, partial_paths=False)  # read per cycle
    assert off.plan(far, (5.0, 0.0)).source == "blocked"


def test_a_goal_before_a_wall_is_reached_by_the_direct_path_when_its_line_is_free():
    """A corridor's dead end: a wall 1.9 m ahead across the whole view blocks every grid path over
    its whole length (each runs on to 2.75 m), with the goal 1.0 m ahead. The direct path to the
    goal is taken (without the rule: a partial path, its first metre free), and the body's front
    at its end keeps the margin from the wall. Off to the side by more than half a sector, or
    beyond `direct_near_goal_m`, or with a post on the line: not direct."""
    from dataclasses import replace

    from deploy.stack import build_planner
    from smartbsp.vehicle import JETRACER

    planner = build_planner("exact", GridSpec(), JETRACER)
    wall = np.stack([np.full(201, 1.9), np.linspace(-3.0, 3.0, 201)], axis=1)
    assert planner._swept.blocked(wall).all()
    plan = planner.plan(wall, (1.0, 0.05))
    assert plan.ok and plan.source == "direct" and np.hypot(*plan.path[-1]) == pytest.approx(np.hypot(1.0, 0.05))
    body = planner.config.body
    u = wall[:, 0] * math.cos(math.atan2(0.05, 1.0)) + wall[:, 1] * math.sin(math.atan2(0.05, 1.0))
    assert (u - (np.hypot(1.0, 0.05) + body.front_m) > body.margin_m).all()  # the front stops short of the wall
    assert planner.plan(wall, (1.0, 0.3)).source != "direct"  # 17 deg off: more than half a sector
    off = build_planner("exact", GridSpec(), JETRACER)
    off.config = replace(off.config, direct_near_goal_m=0.0)
    assert off.plan(wall, (1.0, 0.05)).source == "partial"
    post = np.vstack([wall, [[0.6, 0.0]]])
    assert planner.plan(post, (1.0, 0.05)).source != "direct"
