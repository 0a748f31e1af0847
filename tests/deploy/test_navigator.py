"""The navigator against a kinematic bicycle model integrated here: replanning rule, stops, frames."""
import math
from dataclasses import replace

import numpy as np
import pytest

from deploy import navigator
from deploy.navigator import MIN_SEARCH_SPEED_MPS, Navigator, NavigatorConfig, RecoveryConfig
from deploy.planner import Planner
from deploy.route import RouteConfig
from deploy.tracker import PurePursuitTracker
from smartbsp.frames import to_child, to_parent
from smartbsp.grid import GridSpec

L = 0.145
DT = 0.02


# the car's classic recovery (backing up), without what a blocked car tries first (each tested on
# its own): the search of its arcs for a way along the route, and the K-turn toward the route
CLASSIC_CAR = RecoveryConfig(face_legs=0, search_progress_m=0.0)
NO_K_TURN = NavigatorConfig(recovery=CLASSIC_CAR)
# the diffdrive robot's recovery, without the route's own way that it tracks first where its body
# keeps clear along it (tested on its own)
NO_ROUTE_PATH = RecoveryConfig(route_path_m=0.0)


def step(pose, speed, steer):
    x, y, yaw = pose
    return (x + speed * math.cos(yaw) * DT, y + speed * math.sin(yaw) * DT, yaw + speed * math.tan(steer) / L * DT)


class RecordingPlanner(Planner):
    def __init__(self):
        super().__init__(None)
        self.calls = []

    def plan(self, points_body, goal_body, remembered=None):
        self.calls.append((np.array(points_body), tuple(goal_body)))
        return super().plan(points_body, goal_body, remembered)


def test_replans_every_tenth_of_the_path_and_reaches_goal():
    planner = RecordingPlanner()
    nav = Navigator(planner, PurePursuitTracker(), goal_world=(4.0, 0.5), config=NavigatorConfig(goal_tolerance_m=0.2))
    pose = (0.0, 0.0, 0.0)
    driven, at_replan, lengths = 0.0, [], []
    for _ in range(2000):
        cmd = nav.update(pose, DT, np.empty((0, 2)))
        if cmd.replanned:
            at_replan.append(driven)
            lengths.append(nav._path_length)
        if cmd.stop_reason == "goal":
            break
        new = step(pose, cmd.speed, cmd.steer)
        driven += math.hypot(new[0] - pose[0], new[1] - pose[1])
        pose = new
    assert cmd.stop_reason == "goal" and math.hypot(pose[0] - 4.0, pose[1] - 0.5) <= 0.2
    gaps = np.diff(at_replan)
    rule = 0.1 * np.array(lengths[:-1])
    assert (gaps >= rule - 1e-9).all() and (gaps <= rule + 0.3 * DT + 1e-9).all()
    assert len(at_replan) == nav.replans == len(planner.calls) and nav.replans > 10
    assert len(nav.plan_latencies_s) == nav.replans


def test_the_route_map_is_covered_where_the_vehicle_drove():
    """Each tick marks the ground under the vehicle on the route map (`RouteMap.cover`): the cells
    along the way driven, and none off it."""
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(4.0, 0.0),
                    config=NavigatorConfig(goal_tolerance_m=0.2))
    pose, driven = (0.0, 0.0, 0.0), []
    for _ in range(200):
        cmd = nav.update(pose, DT, np.empty((0, 2)))
        driven.append(pose[:2])
        pose = step(pose, cmd.speed, cmd.steer)
    driven = np.array(driven)
    assert driven[:, 0].max() > 1.0
    cells = nav.route._index(driven)
    assert nav.route.covered[cells[:, 0], cells[:, 1]].all()
    assert not nav.route.covered[nav.route.cell((driven[:, 0].max() + 0.5, 0.0))]
    assert not nav.route.covered[nav.route.cell((0.5, 0.5))]


def drive_until_goal(nav, pose, ticks=3000):
    """(stop pose, least distance to the goal on the way)."""
    closest = math.inf
    for _ in range(ticks):
        closest = min(closest, nav.distance_to_goal(pose))
        cmd = nav.update(pose, DT, np.empty((0, 2)))
        if cmd.stop_reason == "goal":
            return pose, closest
        pose = step(pose, cmd.speed, cmd.steer)
    raise AssertionError("never arrived")


def test_inside_the_tolerance_the_car_closes_in_to_half_of_it_and_stays_arrived():
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(3.0, 0.0),
                    config=NavigatorConfig(goal_tolerance_m=0.4))
    pose, _ = drive_until_goal(nav, (0.0, 0.0, 0.0))
    # straight at the goal: on through the tolerance's edge (0.4) to half of it
    assert 0.2 - 0.3 * DT <= nav.distance_to_goal(pose) <= 0.2
    for wobble in (0.0, 0.005, -0.005):  # a pose that jitters while it stands: still arrived
        assert nav.update((pose[0] + wobble, pose[1], pose[2]), DT, np.empty((0, 2))).stop_reason == "goal"


def test_a_car_that_passes_the_goal_inside_the_tolerance_stops_past_its_closest_approach():
    """Heading along y = 0.3, the car can come no closer than 0.3 to a goal at (3, 0.3 + 0.3): with
    a tolerance of 0.4 it stops just past its closest approach, not on the tolerance's edge."""
    from deploy.navigator import ARRIVE_HYSTERESIS_M

    class Straight:  # a tracker that holds the heading: the car cannot turn in to the goal
        def reset(self):
            pass

        def update(self, path, pose, dt):
            return 0.3, 0.0

    nav = Navigator(Planner(None), Straight(), goal_world=(3.0, 0.6), config=NavigatorConfig(goal_tolerance_m=0.4))
    pose, closest = drive_until_goal(nav, (0.0, 0.3, 0.0))
    assert closest == pytest.approx(0.3, abs=0.01)
    assert closest < nav.distance_to_goal(pose) <= closest + ARRIVE_HYSTERESIS_M + 0.3 * DT
    assert nav.distance_to_goal(pose) < 0.4 - 0.05


def test_scan_and_goal_reach_the_planner_in_the_planning_frame():
    planner = RecordingPlanner()
    nav = Navigator(planner, PurePursuitTracker(), goal_world=(0.0, 5.0),  # the goal itself, not a route's point
                    config=NavigatorConfig(planning_origin_m=(0.06, 0.0), route=RouteConfig(enabled=False)))
    pose = (1.0, 1.0, math.pi / 2)  # facing +y
    nav.update(pose, DT, np.array([[0.56, 0.0]]))
    points, goal = planner.calls[0]
    np.testing.assert_allclose(points, [[0.5, 0.0]])
    np.testing.assert_allclose(goal, (4.0 - 0.06, 1.0), atol=1e-12)
    assert nav.plan.grid[2, 0] == 0.0  # 0.5 m straight ahead of the LiDAR: ring 0, centre row


def test_blocked_and_safety_stop_and_silent_lidar():
    from deploy.navigator import MemoryConfig, RecoveryConfig

    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(5.0, 0.0),
                    config=NavigatorConfig(recovery=RecoveryConfig(enabled=False), memory=MemoryConfig(max_age_s=0.0)))
    wall = blocked_scan()
    cmd = nav.update((0, 0, 0), DT, wall)
    assert (cmd.speed, cmd.steer, cmd.stop_reason) == (0.0, 0.0, "blocked")
    cmd = nav.update((0, 0, 0), DT, np.array([[0.2, 0.0]]))  # replans at once: the last plan was blocked
    # a point in the stop zone is also too near for any path: no path is free, the reason it gives
    assert cmd.replanned and cmd.plan.safety_stop and not cmd.plan.ok and cmd.stop_reason == "blocked"
    assert cmd.speed == 0.0
    cmd = nav.update((0, 0, 0), DT, np.empty((0, 2)))
    assert cmd.stop_reason is None and cmd.speed > 0
    for _ in range(24):  # 0.48 s without a scan: keep going
        cmd = nav.update((0, 0, 0), DT, None)
        assert cmd.stop_reason is None
    nav.update((0, 0, 0), DT, None)
    assert nav.update((0, 0, 0), DT, None).stop_reason == "scan_timeout"  # 0.52 s
    assert nav.update((0, 0, 0), DT, np.empty((0, 2))).stop_reason is None


def test_no_scan_yet_means_no_motion():
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(5.0, 0.0))
    assert nav.update((0, 0, 0), DT, None).stop_reason == "no_scan_yet"
    with pytest.raises(ValueError):
        NavigatorConfig(replan_fraction=0)


def blocked_scan():
    """A wall of points on the ring-1 centre arc across the whole field of view: none of the 625
    paths is free, by the cells or by the points."""
    spec = GridSpec()
    angles = np.linspace(-spec.half_fov_rad - 0.3, spec.half_fov_rad + 0.3, 200)
    return spec.ring_centers[1] * np.stack([np.cos(angles), np.sin(angles)], axis=1)


def test_recovery_backs_up_turning_toward_the_goal_then_replans():
    from deploy.navigator import RecoveryConfig

    classic = RecoveryConfig(forward_distance_m=0.3, face_legs=0, search_progress_m=0.0)  # as CLASSIC_CAR
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(3.0, 2.0),
                    config=NavigatorConfig(recovery=classic))
    pose = (0.0, 0.0, 0.0)
    cmd = nav.update(pose, DT, blocked_scan())
    assert cmd.recovering and cmd.speed == 0.0 and cmd.stop_reason is None
    assert cmd.steer < 0  # reversing with the wheels turned right swings the nose left, toward the goal
    backed, forward, ticks = 0.0, 0.0, 0
    standing = {}  # ticks standing while the steering swings to each leg's angle
    while cmd.recovering:
        new = step(pose, cmd.speed, cmd.steer)
        moved = math.hypot(new[0] - pose[0], new[1] - pose[1])
        if cmd.speed < 0:
            assert forward == 0.0  # the reverse leg first
            backed += moved
        elif cmd.speed > 0:
            assert cmd.steer == pytest.approx(0.6)  # then forward at full lock, toward the goal's side
            forward += moved
        else:
            assert moved == 0.0
            standing[cmd.steer] = standing.get(cmd.steer, 0) + 1
        pose = new
        world_scan = to_child(to_parent(blocked_scan(), (0, 0, 0)), pose)  # the static wall
        cmd = nav.update(pose, DT, world_scan if ticks % 5 == 0 else None)
        ticks += 1
    assert nav.recoveries == 1 and nav.replans == 1  # no replanning while backing up
    # the steering from centre to the reverse leg's 0.25 rad, then to full lock the other way
    # (0.85 rad), at 3 rad/s: the wheels roll from within 0.05 rad of the angle
    rate = nav.config.recovery.steer_rate_radps * DT
    assert standing == {-0.25: math.ceil((0.25 - 0.05) / rate), 0.6: math.ceil((0.85 - 0.05) / rate)}
    assert 0.4 <= backed <= 0.4 + 0.15 * DT + 1e-9 and 0.3 <= forward <= 0.3 + 0.15 * DT + 1e-9
    assert pose[0] < -0.1 and pose[2] > 1.2  # a three-point turn: backed up and turned left
    assert cmd.speed == 0.0 and nav.plan is None  # waits for the next scan to plan again
    cmd = nav.update(pose, DT, to_child(to_parent(blocked_scan(), (0, 0, 0)), pose))
    assert cmd.replanned


def test_no_recovery_when_something_is_behind():
    # the route goes round the wall's end; the K-turn toward it is tested on its own
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(3.0, 0.0), config=NO_K_TURN)
    scan = np.vstack([blocked_scan(), [[-0.2, 0.0]]])  # a point just behind the car's back
    cmd = nav.update((0, 0, 0), DT, scan)
    assert cmd.stop_reason == "blocked" and cmd.speed == 0.0 and not cmd.recovering
    assert nav.recoveries == 0


def test_recovery_backs_up_straight_when_the_turning_arc_behind_is_not_clear():
    """A post behind the car's right rear corner: the wanted reverse arc (nose left, toward the goal
    and the freer side, so the back swings right) would reach it within the look-ahead, straight
    back would not. The car backs up straight rather than stand blocked."""
    import math

    from deploy.navigator import RecoveryConfig

    r = RecoveryConfig()
    k = math.tan(-r.turn) / r.wheelbase_m  # the wanted arc: wheels right, reversing
    th = k * -r.look_m  # the heading after backing up look_m along it
    x, y = math.sin(th) / k, (1.0 - math.cos(th)) / k
    # the car's right rear corner, 1 cm inside, at the end of the look-ahead along that arc
    u, v = r.rear_x_m + 0.01, -(r.half_width_m - 0.01)
    post = (x + u * math.cos(th) - v * math.sin(th), y + u * math.sin(th) + v * math.cos(th))
    assert abs(post[1]) > r.half_width_m  # beside the straight sweep
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(3.0, 2.0), config=NO_K_TURN)
    cmd = nav.update((0.0, 0.0, 0.0), DT, np.vstack([blocked_scan(), [post]]))
    assert cmd.recovering and cmd.speed < 0 and cmd.steer == 0.0 and nav.recoveries == 1


def test_a_yaw_rate_robots_reverse_arc_is_checked_on_the_side_it_swings_to():
    """Backing up at yaw rate +w (goal and freer side on the left) the robot's heading grows, so its
    back swings right: a post behind-right within the look-ahead blocks that arc, and the robot
    backs up straight. The check once swept the mirror image of the arc, found it clear and backed
    into the post (BARN's Jackal, nine worlds)."""
    import math

    from deploy.navigator import RecoveryConfig

    r = RecoveryConfig()
    w = r.turn
    th = w * (r.look_m / r.speed_mps)  # the heading after backing up look_m along that arc
    x, y = -r.speed_mps * math.sin(th) / w, -r.speed_mps * (1.0 - math.cos(th)) / w
    u, v = r.rear_x_m + 0.01, -(r.half_width_m - 0.01)  # the right rear corner, 1 cm inside
    post = (x + u * math.cos(th) - v * math.sin(th), y + u * math.sin(th) + v * math.cos(th))
    assert abs(post[1]) > r.half_width_m  # beside the straight sweep
    no_facing = RecoveryConfig(face_route_rad=math.pi, route_path_m=0.0)  # the reverse leg alone
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(3.0, 2.0),
                    config=NavigatorConfig(steering="yaw_rate", recovery=no_facing))
    cmd = nav.update((0.0, 0.0, 0.0), DT, np.vstack([blocked_scan(), [post]]))
    assert cmd.recovering and cmd.speed < 0 and cmd.steer == 0.0


def test_recovery_gives_up_after_max_attempts():
    """A wall that follows the car: the same scan wherever it is. Each `max_attempts` recoveries in a
    row without a free path give up the way ahead on the route map, at most `max_refusals` times;
    then the car stays stopped."""
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(3.0, 0.0), config=NO_K_TURN)
    r = nav.config.recovery
    pose = (0.0, 0.0, 0.0)
    for _ in range(8000):
        cmd = nav.update(pose, DT, blocked_scan())
        pose = step(pose, cmd.speed, cmd.steer)
    assert nav.refusals == r.max_refusals and nav.recoveries == r.max_attempts * (r.max_refusals + 1)
    assert cmd.stop_reason == "blocked" and cmd.speed == 0.0
    off = Navigator(Planner(None), PurePursuitTracker(), goal_world=(3.0, 0.0),
                    config=NavigatorConfig(route=RouteConfig(enabled=False)))
    pose = (0.0, 0.0, 0.0)
    for _ in range(2000):  # no route, no way to give up
        cmd = off.update(pose, DT, blocked_scan())
        pose = step(pose, cmd.speed, cmd.steer)
    assert off.refusals == 0 and off.recoveries == r.max_attempts


def test_a_blocked_car_drives_the_way_its_arcs_find_along_the_route_never_into_a_point():
    """A wall across the car's whole view, the goal off to the left behind its end: no path of the
    grid is free, and the car drives the way deploy.lattice finds along the route (its steering
    moving at the JetRacer's 3 rad/s here as in the search) round the wall's end, its body never
    covering a wall point; a point on the rest of that way makes it search again; the diffdrive
    robot never searches."""
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(0.0, 3.0))
    r = nav.config.recovery
    wall = blocked_scan()  # in the world frame: the car starts at the origin
    pose, steering = (0.0, 0.0, 0.0), 0.0
    cmd = nav.update(pose, DT, wall)
    assert not cmd.plan.ok and not cmd.recovering and cmd.stop_reason is None
    assert 0.0 < abs(cmd.speed) <= r.search_speed_mps and cmd.searching and nav.searches == 1
    ahead = nav._search.poses[len(nav._search.poses) // 2]
    nav._scan_world = np.vstack([nav._scan_world, ahead[:2]])  # a point on the rest of the way
    assert not nav._rest_clear(pose)
    nav._scan_world = nav._scan_world[:-1]
    searched = 0
    for tick in range(1000):
        steering += max(min(cmd.steer - steering, r.steer_rate_radps * DT), -r.steer_rate_radps * DT)
        pose = step(pose, cmd.speed, steering)
        body = to_child(wall, pose)
        inside = (body[:, 0] >= r.rear_x_m) & (body[:, 0] <= r.front_x_m) & (np.abs(body[:, 1]) <= r.half_width_m)
        assert not inside.any()
        cmd = nav.update(pose, DT, body if tick % 5 == 4 else None)
        searched += cmd.searching
        if cmd.plan is not None and cmd.plan.ok and not cmd.searching:
            break
    assert searched > 50 and pose[2] > 1.0 and pose[1] > 0.3  # round the wall's left end, facing the goal
    assert nav.recoveries == 0
    robot = Navigator(Planner(None), PurePursuitTracker(), goal_world=(0.0, 3.0),
                      config=NavigatorConfig(steering="yaw_rate"))
    robot.update((0.0, 0.0, 0.0), DT, wall)
    assert robot._lattice_way((0.0, 0.0, 0.0)) is None and robot._search is None


def test_the_blocked_car_k_turns_to_face_the_route_at_full_lock_never_into_a_point():
    """A wall across the car's whole view, the goal off to the left behind its end: the car turns
    to face the route's point `face_look_m` ahead by legs at full lock (forward turning left, back
    with the nose swinging left), each at most `face_leg_m`, at most `face_legs` of them, and
    stops facing it within `face_route_rad`; the whole turn is one of the bounded attempts."""
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(0.0, 3.0),
                    config=NavigatorConfig(recovery=RecoveryConfig(search_progress_m=0.0)))  # no search first
    r = nav.config.recovery
    wall = blocked_scan()  # in the world frame: the car starts at the origin
    pose = (0.0, 0.0, 0.0)
    bearing = nav.update(pose, DT, wall) and nav._route_bearing(pose)
    assert bearing > r.face_route_rad and nav._k_turn and nav.recoveries == 1
    legs, leg_length, ticks = [], 0.0, 0
    cmd = nav.update(pose, DT, None)
    while cmd.recovering and ticks < 3000:
        forward_leg = cmd.steer > 0  # full lock, the nose turning left: forward to the left, back to the right
        assert abs(cmd.steer) == pytest.approx(0.6)
        assert cmd.speed == 0.0 or (cmd.speed > 0) == forward_leg  # standing while the steering swings
        if not legs or forward_leg != legs[-1]:
            legs.append(forward_leg)
            leg_length = 0.0
        new = step(pose, cmd.speed, cmd.steer)
        leg_length += math.hypot(new[0] - pose[0], new[1] - pose[1])
        assert leg_length <= r.face_leg_m + 0.15 * DT + 1e-9
        pose = new
        body = to_child(wall, pose)
        rear, front, half = r.rear_x_m, r.front_x_m, r.half_width_m
        assert not ((body[:, 0] >= rear) & (body[:, 0] <= front) & (np.abs(body[:, 1]) <= half)).any()
        cmd = nav.update(pose, DT, body if ticks % 5 == 0 else None)
        ticks += 1
    assert cmd.stop_reason == "recovery_done" and 1 <= len(legs) <= r.face_legs
    assert abs(nav._route_bearing(pose)) <= r.face_route_rad + 0.02  # faced it, to within a tick's turn
    assert pose[2] > 0.5 and nav.recoveries == 1 and nav._recovery_attempts == 1


def test_a_way_given_up_is_costly_not_forbidden():
    """`RouteMap.give_up`: the route goes round the cells given up where it can, and through them
    where they close the only way (a corridor), however costly they are."""
    from deploy.route import RouteMap

    def corridor_route(given_up):
        route = RouteMap(RouteConfig(), (0.0, 0.0), (4.0, 0.0))
        walls = np.array([(x, y) for x in np.arange(-4.0, 8.0, 0.05) for y in (-0.5, 0.5)])
        ends = np.array([(x, y) for x in (-4.0, 8.0) for y in np.arange(-0.5, 0.55, 0.05)])
        route.add(np.vstack([walls, ends]), (0.0, 0.0))
        route.give_up(given_up)
        route.waypoint((0.0, 0.0), 0.0)
        return route

    across = np.array([(2.0, y) for y in np.arange(-0.45, 0.5, 0.05)])  # closes the corridor
    closed = corridor_route(across)
    assert closed.given_up.sum() >= 8 and closed.route is not None
    crossing = closed.route[np.abs(closed.route[:, 0] - 2.0) < 0.05]
    assert len(crossing) and (np.abs(crossing[:, 1]) < 0.5).all()  # through the marks, inside the corridor
    beside = np.array([(2.0, y) for y in np.arange(-0.4, 0.01, 0.05)])  # the corridor's right half and middle
    half = corridor_route(beside).route
    assert (half[np.abs(half[:, 0] - 2.0) < 0.05, 1] > 0.0).all()  # round them, on the left


def test_a_way_given_up_is_marked_on_the_route_map_and_the_route_goes_round_it():
    """Blocked with no free path and nothing clear behind (a post at the car's back): the stretch of
    the route 0.5-1.5 m ahead is marked on the route map, with `refuse_radius_m` round each point, and
    the next route keeps out of it; the goal's own cell is never marked."""
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(3.0, 0.0), config=NO_K_TURN)
    r = nav.config.recovery
    scan = np.vstack([blocked_scan(), [[-0.2, 0.0]]])  # a point just behind the car's back
    pose = (0.0, 0.0, 0.0)
    cmd = nav.update(pose, DT, scan)
    before = nav.route.route.copy()
    assert cmd.stop_reason == "blocked" and not cmd.recovering and nav.refusals == 1
    stretch = np.array([nav.route.along(pose, d) for d in (r.refuse_from_m, 1.0, r.refuse_to_m)])
    cells = nav.route._index(stretch)
    assert nav.route.given_up[cells[:, 0], cells[:, 1]].all()
    route_before_stretch = before[np.hypot(*(before - stretch[1]).T) < 0.05]
    assert len(route_before_stretch)  # the old route ran through the stretch's middle
    nav.update(pose, DT, scan)  # the next scan: a new search (the map changed)
    after = nav.route.route
    gap = np.min(np.hypot(*(after[:, None, :] - stretch[None]).transpose(2, 0, 1)), axis=1)
    assert gap.min() >= r.refuse_radius_m - nav.route.cell_m  # round the marked discs
    assert nav.refusals == 1  # not again before the car has moved refuse_travel_m
    goal_cell = nav.route.cell(nav.goal)
    assert not nav.route.given_up[goal_cell]


def _to_and_fro(nav, seconds, amplitude_m, start_t=0.0, scans=True):
    """Poses going to and fro along the x axis (`amplitude_m` each side, one cycle in 2 s), a free
    scan with each when `scans`; the refusals after each tick."""
    refusals = []
    for k in range(round(seconds / DT)):
        t = start_t + (k + 1) * DT
        nav.update((amplitude_m * math.sin(math.pi * t), 0.0, 0.0), DT, np.empty((0, 2)) if scans else None)
        refusals.append(nav.refusals)
    return refusals


def test_a_car_that_stays_near_one_place_gives_up_the_way_ahead():
    """Going to and fro within `stall_radius_m` of one place for `stall_s`: the route's stretch
    ahead is given up, as after `max_attempts` recoveries, and the clock starts again; so not when
    the car keeps leaving the place, when it stands for want of a scan, when the rule is off, or for
    the diffdrive robot (its turns on the spot are part of its way)."""
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(4.0, 0.0))
    r = nav.config.recovery
    before = _to_and_fro(nav, r.stall_s - 0.1, 0.3)
    assert before[-1] == 0
    pose = (0.3 * math.sin(math.pi * (len(before) * DT)), 0.0, 0.0)
    stretch = np.array([nav.route.along(pose, d) for d in (r.refuse_from_m, 1.0, r.refuse_to_m)])
    after = _to_and_fro(nav, r.stall_s + 0.5, 0.3, start_t=len(before) * DT)
    refusals = before + after
    first = refusals.index(1)
    assert first * DT == pytest.approx(r.stall_s, abs=2.5 * DT)
    cells = nav.route._index(stretch)
    assert nav.route.given_up[cells[:, 0], cells[:, 1]].all()  # the way ahead as it was then
    assert refusals.index(2) - first == pytest.approx(r.stall_s / DT, abs=1)

    wider = Navigator(Planner(None), PurePursuitTracker(), goal_world=(4.0, 0.0))
    assert _to_and_fro(wider, 2.0 * r.stall_s, 0.3 + r.stall_radius_m)[-1] == 0  # leaves the place each swing
    off = Navigator(Planner(None), PurePursuitTracker(), goal_world=(4.0, 0.0),
                    config=NavigatorConfig(recovery=replace(r, stall_s=0.0)))
    assert _to_and_fro(off, 2.0 * r.stall_s, 0.3)[-1] == 0
    robot = Navigator(Planner(None), PurePursuitTracker(), goal_world=(4.0, 0.0),
                      config=NavigatorConfig(steering="yaw_rate"))
    assert _to_and_fro(robot, 2.0 * r.stall_s, 0.3)[-1] == 0
    silent = Navigator(Planner(None), PurePursuitTracker(), goal_world=(4.0, 0.0))
    _to_and_fro(silent, 0.1, 0.3)
    assert _to_and_fro(silent, 2.0 * r.stall_s, 0.3, start_t=0.1, scans=False)[-1] == 0  # scan timeout
    assert _to_and_fro(silent, 0.5, 0.3, start_t=0.1 + 2.0 * r.stall_s)[-1] == 0  # the clock started again
    with pytest.raises(ValueError, match="stall_radius_m"):
        RecoveryConfig(stall_radius_m=0.0)
    with pytest.raises(ValueError, match="stall_s"):
        RecoveryConfig(stall_s=-1.0)


def test_recovery_for_yaw_rate_robot_and_disabled():
    from deploy.navigator import RecoveryConfig

    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(3.0, 2.0),
                    config=NavigatorConfig(steering="yaw_rate", recovery=NO_ROUTE_PATH))
    cmd = nav.update((0, 0, 0), DT, blocked_scan())
    assert cmd.recovering and cmd.steer > 0  # a yaw rate toward the goal's side
    off = Navigator(Planner(None), PurePursuitTracker(), goal_world=(3.0, 2.0),
                    config=NavigatorConfig(recovery=RecoveryConfig(enabled=False)))
    assert off.update((0, 0, 0), DT, blocked_scan()).stop_reason == "blocked"


def test_memory_keeps_a_point_that_left_the_view_until_its_age():
    """A point in the stop zone seen once: the next scans do not show it (it is inside the LiDAR's
    blind spot, or the car turned), the memory keeps it for max_age_s, then drops it."""
    from deploy.navigator import MemoryConfig, RecoveryConfig

    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(5.0, 0.0),
                    config=NavigatorConfig(recovery=RecoveryConfig(enabled=False), memory=MemoryConfig(max_age_s=1.0)))
    assert nav.update((0, 0, 0), DT, np.array([[0.2, 0.0]])).plan.safety_stop
    t, stopped = DT, []
    while t < 1.5:
        cmd = nav.update((0, 0, 0), DT, np.empty((0, 2)))
        t += DT
        stopped.append((t, cmd.plan.safety_stop))
    held = [s for tt, s in stopped if tt <= 1.0 - 1e-9]
    after = [s for tt, s in stopped if tt > 1.0 + DT]
    assert all(held) and after and not any(after)


def test_point_memory_is_bounded_in_count_and_age_and_keeps_the_newest():
    from deploy.navigator import MemoryConfig, PointMemory

    memory = PointMemory(MemoryConfig(max_age_s=1.0, max_points=50, cell_m=0.02))
    rng = np.random.default_rng(2)
    memory.add(rng.uniform(-1, 1, (200, 2)), 0.0)
    assert len(memory.points) == 50 and (memory.times == 0.0).all()
    newest = rng.uniform(-1, 1, (30, 2))
    memory.add(newest, 0.5)
    assert len(memory.points) == 50 and (memory.times == 0.5).sum() == 30  # the newest first
    memory.add(np.array([[0.001, 0.001], [0.005, 0.005]]), 0.9)  # one 2 cm cell: one point, the newest kept
    assert ((np.abs(memory.points) < 0.02).all(axis=1)).sum() <= 1 + int((np.abs(newest) < 0.02).all(axis=1).sum())
    memory.add(np.empty((0, 2)), 1.6)  # the points of t = 0 and 0.5 are older than 1 s
    assert (memory.times >= 0.6).all() and len(memory.points) >= 1
    assert len(memory.recent(3.0, (0, 0), 10.0)) == 0  # nothing is younger than 1 s at t = 3


def test_recovery_never_reverses_into_a_remembered_point():
    """A point just behind the car, seen in the first scan only: the blocked car does not back up."""
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(3.0, 0.0), config=NO_K_TURN)
    nav.update((0, 0, 0), DT, np.array([[-0.1, 0.0]]))  # seen behind once (nothing ahead: drives)
    cmd = nav.update((0, 0, 0), DT, blocked_scan())
    assert cmd.stop_reason == "blocked" and not cmd.recovering and nav.recoveries == 0


def test_recovery_turns_toward_the_planners_committed_side():
    """The planner committed to the right of a wall (its temporary target): the three-point turn
    swings the nose right, although the goal lies to the left."""
    planner = Planner(None)
    planner._side = 1  # right: a higher row than the normalized target
    nav = Navigator(planner, PurePursuitTracker(), goal_world=(3.0, 2.0),
                    config=NavigatorConfig(route=RouteConfig(enabled=False)))  # no route to say otherwise
    assert nav._freer_side((0.0, 0.0, 0.0)) == -1.0
    planner.reset()
    assert nav._freer_side((0.0, 0.0, 0.0)) == 1.0  # no commitment, no points: the goal's side


def test_a_blocked_diffdrive_robot_tracks_the_routes_own_way_where_its_body_keeps_clear():
    """A wall across the whole view, the goal beyond its end: no path of the grid is free, and the
    diffdrive robot tracks the route's own way round it, its body never covering a wall point; the
    way is refused when a point lies on it, and the car never takes it."""
    from deploy.tracker import DiffDrivePIDTracker

    wall = blocked_scan()  # world frame: the robot starts at the origin
    nav = Navigator(Planner(None), DiffDrivePIDTracker(), goal_world=(0.5, 3.0),
                    config=NavigatorConfig(steering="yaw_rate"))
    r = nav.config.recovery
    pose = (0.0, 0.0, 0.0)
    cmd = nav.update(pose, DT, wall)
    assert not cmd.plan.ok and cmd.stop_reason is None and not cmd.recovering and cmd.speed > 0
    way = nav._route_path(pose)
    assert way is not None and math.dist(way[0], pose[:2]) < 1e-9 and len(way) > 2
    on_way = way[len(way) // 2]
    nav._scan_world = np.vstack([nav._scan_world, on_way])  # a point on it, seen by the check only
    assert nav._route_path(pose) is None
    nav._scan_world = nav._scan_world[:-1]
    followed = 0
    for tick in range(150):
        pose = (pose[0] + cmd.speed * math.cos(pose[2]) * DT, pose[1] + cmd.speed * math.sin(pose[2]) * DT,
                pose[2] + cmd.steer * DT)
        body = to_child(wall, pose)
        assert not ((body[:, 0] >= r.rear_x_m) & (body[:, 0] <= r.front_x_m)
                    & (np.abs(body[:, 1]) <= r.half_width_m - 0.03)).any()
        cmd = nav.update(pose, DT, body if tick % 5 == 4 else None)
        followed += cmd.plan is not None and not cmd.plan.ok and cmd.speed > 0 and not cmd.recovering
    assert followed > 20 and math.hypot(pose[0], pose[1]) > 0.5
    car = Navigator(Planner(None), PurePursuitTracker(), goal_world=(0.5, 3.0))
    car.update((0.0, 0.0, 0.0), DT, wall)
    assert car._route_path((0.0, 0.0, 0.0)) is None


def test_a_robot_with_a_blind_sector_backs_only_onto_ground_it_has_seen():
    """The Jackal's 270 deg Hokuyo cannot see behind it: blocked at the start, with nothing behind
    ever seen, it does not back up (it backed into posts it never saw, nine BARN worlds); a 360 deg
    LiDAR with the same scan backs up; after a scan from a pose that looked behind, the 270 deg
    robot backs up too."""
    fov = math.radians(270.0)
    blind = Navigator(Planner(None), PurePursuitTracker(), goal_world=(3.0, 0.0),
                      config=NavigatorConfig(steering="yaw_rate", view_fov_rad=fov, recovery=NO_ROUTE_PATH))
    cmd = blind.update((0.0, 0.0, 0.0), DT, blocked_scan())
    assert cmd.stop_reason == "blocked" and not cmd.recovering and blind.recoveries == 0
    full = Navigator(Planner(None), PurePursuitTracker(), goal_world=(3.0, 0.0),
                     config=NavigatorConfig(steering="yaw_rate", recovery=NO_ROUTE_PATH))
    assert full.update((0.0, 0.0, 0.0), DT, blocked_scan()).recovering
    turned = Navigator(Planner(None), PurePursuitTracker(), goal_world=(3.0, 0.0),
                       config=NavigatorConfig(steering="yaw_rate", view_fov_rad=fov))
    turned.update((0.0, 0.0, math.pi), DT, np.empty((0, 2)))  # facing back: the ground behind is in view
    turned.update((0.0, 0.0, 0.0), DT, np.empty((0, 2)))
    assert turned.rear_clear((0.0, 0.0, 0.0)) and not blind.rear_clear((0.0, 0.0, 0.0))


def test_the_ground_a_recovery_leg_covers_counts_as_seen_only_inside_the_view_and_the_travel():
    """`_seen` against the field of view written out: a 90 deg view centred on the heading sees
    points within 45 deg of it; standing still the view stays seen however long; after more than
    `seen_m` of travel without a scan it is forgotten."""
    from deploy.navigator import RecoveryConfig

    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(3.0, 0.0),
                    config=NavigatorConfig(view_fov_rad=math.pi / 2, recovery=RecoveryConfig(seen_m=1.0)))
    nav.update((0.0, 0.0, 0.0), DT, np.empty((0, 2)))
    bearings = np.radians([0.0, 44.0, -44.0, 46.0, -46.0, 180.0])
    pts = 2.0 * np.stack([np.cos(bearings), np.sin(bearings)], axis=1)  # beyond where the body goes
    np.testing.assert_array_equal(nav._seen(pts), [True, True, True, False, False, False])
    for _ in range(500):  # 10 s standing still, scans of nothing
        nav.update((0.0, 0.0, 0.0), DT, np.empty((0, 2)))
    np.testing.assert_array_equal(nav._seen(pts), [True, True, True, False, False, False])
    for i in range(1, 53):  # 1.04 m driven on without a scan
        nav.update((0.02 * i, 0.0, 0.0), DT, None)
    assert not nav._seen(pts).any()


def test_the_ground_the_body_stood_on_counts_as_seen_over_the_same_travel():
    """A 90 deg view that never looked at the ground the robot drove over: that ground is seen
    where the body rectangle covered it (its side clearance included) and nowhere beside it, and
    forgotten after more than `seen_m` of further travel, as a view is."""
    from deploy.navigator import RecoveryConfig

    r = RecoveryConfig(seen_m=1.0)
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(3.0, 0.0),
                    config=NavigatorConfig(view_fov_rad=math.pi / 2, recovery=r))
    for i in range(26):  # 0.5 m forward along +x, then one scan facing +y: the ground driven is behind
        nav.update((0.02 * i, 0.0, 0.0), DT, None)
    nav.update((0.5, 0.0, math.pi / 2), DT, np.empty((0, 2)))
    driven = np.array([[0.2, 0.0], [0.2, r.half_width_m - 0.01], [0.0, -r.half_width_m + 0.01],
                       [0.5 + r.rear_x_m + 0.01, 0.0]])
    beside = np.array([[0.2, -r.half_width_m - 0.01], [0.0 + r.rear_x_m - 0.01, 0.0]])
    assert nav._seen(driven).all() and not nav._seen(beside).any()
    for i in range(1, 56):  # 1.1 m up +y without a scan
        nav.update((0.5, 0.02 * i, math.pi / 2), DT, None)
    assert not nav._seen(driven).any()


def test_a_point_inside_the_clearance_forbids_moves_that_bring_it_deeper_only():
    """A point 1 cm inside the side clearance (outside the body) where the robot stands: backing
    straight away keeps it as deep and is clear, turning on the spot brings it deeper and is not;
    the same point 1 cm outside the clearance lets both pass, and a point behind that the reverse
    leg would reach blocks it either way."""
    from deploy.navigator import RecoveryConfig

    r = RecoveryConfig()
    for lateral, reverse, spin in ((r.half_width_m - 0.01, True, False), (r.half_width_m + 0.05, True, True)):
        nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(3.0, 0.0),
                        config=NavigatorConfig(steering="yaw_rate", recovery=r))
        nav.update((0.0, 0.0, 0.0), DT, np.array([[0.0, lateral]]))
        nav._recovery_turn, nav._side = 0.0, 1.0
        assert nav.rear_clear((0.0, 0.0, 0.0)) is reverse
        assert nav._sweep_clear((0.0, 0.0, 0.0), "forward", 0.5) is spin
    behind = Navigator(Planner(None), PurePursuitTracker(), goal_world=(3.0, 0.0),
                       config=NavigatorConfig(steering="yaw_rate", recovery=r))
    behind.update((0.0, 0.0, 0.0), DT, np.array([[0.0, r.half_width_m - 0.01], [r.rear_x_m - 0.1, 0.0]]))
    behind._recovery_turn = 0.0
    assert not behind.rear_clear((0.0, 0.0, 0.0))


def test_the_planner_aims_at_the_route_around_a_wall_not_at_the_goal_behind_it():
    """A wall across the way with its end to the right: the goal lies straight ahead behind it, the
    route goes round the end, and the planner's target is the route's point 1.5 m along it."""
    planner = RecordingPlanner()
    nav = Navigator(planner, PurePursuitTracker(), goal_world=(6.0, 0.0))
    wall = np.stack([np.full(61, 2.0), np.linspace(-1.0, 5.0, 61)], axis=1)  # x = 2, y from -1 to 5
    nav.update((0.0, 0.0, 0.0), DT, wall)
    _, goal = planner.calls[0]
    # 1.5 m along a route of cell-to-cell steps is a little nearer as the crow flies: the planner
    # gets the route point's bearing at 1.5 m, so that the near-goal direct path never aims at it
    frame = nav.planning_pose((0.0, 0.0, 0.0))
    point = to_child(nav.target[None], frame)[0]
    assert 1.2 <= math.hypot(*point) < 1.5 - 1e-3
    assert math.hypot(*goal) == pytest.approx(1.5) and goal[1] < -0.5  # toward the wall's end
    assert math.atan2(goal[1], goal[0]) == pytest.approx(math.atan2(point[1], point[0]))
    planner_off = RecordingPlanner()
    off = Navigator(planner_off, PurePursuitTracker(), goal_world=(6.0, 0.0),
                    config=NavigatorConfig(route=RouteConfig(enabled=False)))
    off.update((0.0, 0.0, 0.0), DT, wall)
    assert planner_off.calls[0][1] == pytest.approx((6.0, 0.0))


def test_recovery_turns_toward_the_side_the_route_goes():
    """Blocked by a wall whose open end is to the right while the goal lies to the left and a post
    behind on the right puts more points on that side: the route goes round the right end, and the
    recovery swings the nose right, against both the goal's side and the points' rule."""
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(4.0, 1.0),
                    config=NavigatorConfig(recovery=RecoveryConfig(search_progress_m=0.0)))  # no search first
    wall = np.stack([np.full(141, 0.3), np.linspace(-0.95, 6.0, 141)], axis=1)  # x = 0.3: blocks every path
    post = (-0.6, -0.7) + 0.05 * np.stack([np.cos(np.arange(40)), np.sin(np.arange(40))], axis=1)
    cmd = nav.update((0.0, 0.0, 0.0), DT, np.vstack([wall, post]))
    pts = nav._obstacles_body((0.0, 0.0, 0.0), 1.0)
    near = pts[np.hypot(pts[:, 0], pts[:, 1]) <= 1.0]
    assert (near[:, 1] < 0).sum() > (near[:, 1] > 0).sum()  # the points' rule alone would pick the left
    assert nav.target[1] < -0.1 and cmd.recovering and nav._side == -1.0


def test_a_blocked_diffdrive_robot_turns_on_the_spot_to_face_the_route_then_plans_again():
    """A wall across the way, its open end to the right: every path is blocked, the route goes round
    the right end, and the diffdrive robot turns right on the spot (no reversing) until it faces the
    route's point, then plans again. The car (Ackermann) cannot turn on the spot: it backs up."""
    wall = np.stack([np.full(141, 0.6), np.linspace(-0.95, 6.0, 141)], axis=1)
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(4.0, 1.0),
                    config=NavigatorConfig(steering="yaw_rate"))
    pose = (0.0, 0.0, 0.0)
    cmd = nav.update(pose, DT, wall)
    rate = nav.config.recovery.spin_rate_radps
    assert not nav.plan.ok and cmd.recovering and cmd.speed == 0.0 and cmd.steer == pytest.approx(-rate)
    ahead = to_child(nav.route.along(pose, nav.config.recovery.face_look_m)[None], pose)[0]
    bearing = math.atan2(ahead[1], ahead[0])  # of the route's point face_look_m ahead: the way into the gap
    assert bearing < -nav.config.recovery.face_route_rad
    ticks = 0
    while cmd.recovering:
        assert cmd.speed == 0.0
        pose = (pose[0], pose[1], pose[2] + cmd.steer * DT)
        cmd = nav.update(pose, DT, to_child(wall, pose) if ticks % 5 == 0 else None)
        ticks += 1
    assert cmd.stop_reason == "recovery_done" and nav.recoveries == 1
    assert nav._recovery_attempts == 0  # a turn on the spot is not one of the bounded attempts
    assert pose[2] == pytest.approx(bearing, abs=rate * DT + 1e-9)  # faces the route's point
    assert ticks == pytest.approx(abs(bearing) / (rate * DT), abs=1)  # at the spin's rate all the way
    car = Navigator(Planner(None), PurePursuitTracker(), goal_world=(4.0, 1.0), config=NO_K_TURN)
    cmd = car.update((0.0, 0.0, 0.0), DT, wall)
    for _ in range(20):  # standing while its steering swings to the reverse leg's angle
        if cmd.speed != 0.0:
            break
        cmd = car.update((0.0, 0.0, 0.0), DT, None)
    assert cmd.recovering and cmd.speed < 0.0


def test_a_diffdrive_robot_turns_on_the_spot_no_faster_than_it_can():
    """The turns on the spot run at `spin_rate_radps`, capped at the robot's own yaw rate limit."""
    from deploy.stack import navigator_config
    from smartbsp.vehicle import JACKAL, JETRACER

    assert navigator_config(JACKAL, (0.12, 0.0), 0.5).recovery.spin_rate_radps == RecoveryConfig.spin_rate_radps
    slow = replace(JACKAL, max_yaw_rate_radps=0.5)
    assert navigator_config(slow, (0.12, 0.0), 0.5).recovery.spin_rate_radps == 0.5
    assert navigator_config(JETRACER, (0.0, 0.0), 0.5).recovery.spin_rate_radps == RecoveryConfig.spin_rate_radps
    with pytest.raises(ValueError, match="spin_rate_radps"):
        RecoveryConfig(spin_rate_radps=0.0)


def test_the_car_alone_gets_the_routes_costly_soft_band_and_covered_ground():
    """The car's route keeps off narrow gaps (soft band 20 per cell) and its own track (3); a robot
    that turns on the spot keeps session 18's 3 and 1 (deploy.stack, docs/planner.md "Route")."""
    from deploy.stack import navigator_config
    from smartbsp.vehicle import JACKAL, JETRACER, PAPER_DIFFDRIVE

    car = navigator_config(JETRACER, (0.0, 0.0), 0.5).route
    assert (car.soft_cost, car.covered_cost) == (RouteConfig.soft_cost, RouteConfig.covered_cost) == (20.0, 3.0)
    for robot in (JACKAL, PAPER_DIFFDRIVE):
        route = navigator_config(robot, (0.12, 0.0), 0.5).route
        assert (route.soft_cost, route.covered_cost) == (3.0, 1.0)


def test_a_diffdrive_robot_with_nothing_clear_behind_turns_on_the_spot():
    """Blocked ahead with a post just behind: no reverse leg is clear, so the diffdrive robot turns on
    the spot through `spin_rad` (one of the bounded attempts), then plans again; the car, which
    cannot, stays stopped and gives the way up instead."""
    from deploy.navigator import RecoveryConfig

    scan = np.vstack([blocked_scan(), [[-0.2, 0.0]]])  # a point just behind the back
    no_facing = RecoveryConfig(face_route_rad=math.pi, route_path_m=0.0)  # not the turn toward the route
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(3.0, 2.0),
                    config=NavigatorConfig(steering="yaw_rate", recovery=no_facing))
    pose = (0.0, 0.0, 0.0)
    cmd = nav.update(pose, DT, scan)
    assert cmd.recovering and cmd.speed == 0.0 and abs(cmd.steer) == pytest.approx(no_facing.spin_rate_radps)
    assert nav._recovery_attempts == 1 and nav.refusals == 0
    turned, ticks = 0.0, 0
    while cmd.recovering:
        pose = (pose[0], pose[1], pose[2] + cmd.steer * DT)
        turned += abs(cmd.steer) * DT
        cmd = nav.update(pose, DT, to_child(to_parent(scan, (0, 0, 0)), pose) if ticks % 5 == 0 else None)
        ticks += 1
    assert cmd.stop_reason == "recovery_done"
    assert no_facing.spin_rad <= turned <= no_facing.spin_rad + no_facing.spin_rate_radps * DT + 1e-9
    car = Navigator(Planner(None), PurePursuitTracker(), goal_world=(3.0, 2.0), config=NO_K_TURN)
    cmd = car.update((0.0, 0.0, 0.0), DT, scan)
    assert cmd.stop_reason == "blocked" and not cmd.recovering and car.refusals == 1


def test_with_the_route_behind_the_car_turns_round_by_its_arcs_and_the_robot_on_the_spot():
    """The goal behind, nothing in the way (the ground all round seen, as by a 360 deg LiDAR): every path
    of the grid is free but drives away from the route's point behind. The car searches its arcs
    along the route and turns round by them, its first command already one of the search's; the
    diffdrive robot turns on the spot to face it; with the rule off (`search_behind_rad` = pi) the
    car takes the grid's path forward, away from the goal."""
    goal, empty = (-3.0, 0.4), np.empty((0, 2))
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=goal)
    r = nav.config.recovery
    pose, steering = (0.0, 0.0, 0.0), 0.0
    cmd = nav.update(pose, DT, empty)
    assert nav.plan.ok and not nav.plan.safety_stop and cmd.searching and nav.searches == 1
    for tick in range(3000):
        steering += max(min(cmd.steer - steering, r.steer_rate_radps * DT), -r.steer_rate_radps * DT)
        pose = step(pose, cmd.speed, steering)
        cmd = nav.update(pose, DT, empty if tick % 5 == 4 else None)
        if not cmd.searching:
            break
    ahead = to_child(np.array([goal]), pose)[0]
    assert abs(math.atan2(ahead[1], ahead[0])) < r.search_behind_rad and nav.recoveries == 0
    # the way's end: the grid's plan of the next scan, not one made where the way began
    assert nav.plan is None and cmd.speed == 0.0 and cmd.stop_reason == "recovery_done"
    cmd = nav.update(pose, DT, empty)
    assert cmd.replanned and nav.plan.ok and cmd.speed > 0.0 and not cmd.searching  # on toward the goal

    robot = Navigator(Planner(None), PurePursuitTracker(), goal_world=goal,
                      config=NavigatorConfig(steering="yaw_rate"))
    cmd = robot.update((0.0, 0.0, 0.0), DT, empty)
    assert robot.plan.ok and cmd.recovering and cmd.speed == 0.0 and cmd.steer > 0.0  # left: the goal's side

    off = NavigatorConfig(recovery=RecoveryConfig(search_behind_rad=math.pi))
    car = Navigator(Planner(None), PurePursuitTracker(), goal_world=goal, config=off)
    cmd = car.update((0.0, 0.0, 0.0), DT, empty)
    assert car.plan.ok and not cmd.searching and not cmd.recovering and cmd.speed > 0.0


def _back_and_round_by_arcs(config: RecoveryConfig):
    """The car (braking and accelerating at the JetRacer's 1 m/s^2) 0.4 m from a wall across its way,
    the goal behind it to the left: it searches its arcs, backs up and drives forward round. Its true
    speed at each tick where a searched way's command stops or changes direction, the fastest it
    drove, and the most its steering lay off a searched way's angle when a command set off the
    other way."""
    wall = np.stack([np.full(81, 0.4), np.linspace(-1.0, 1.0, 81)], axis=1)  # world frame
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=(-2.0, 2.0),
                    config=NavigatorConfig(recovery=config))
    pose, steering, speed = (0.0, 0.0, 0.0), 0.0, 0.0
    cmd = nav.update(pose, DT, wall)
    at_turns, fastest, off_angle, direction = [], 0.0, 0.0, 1.0
    for tick in range(3000):
        if cmd.searching and cmd.speed * direction < 0.0:  # sets off the other way
            off_angle = max(off_angle, abs(cmd.steer - steering))
        direction = math.copysign(1.0, cmd.speed) if cmd.speed else direction
        steering += max(min(cmd.steer - steering, config.steer_rate_radps * DT), -config.steer_rate_radps * DT)
        speed += max(min(cmd.speed - speed, 1.0 * DT), -1.0 * DT)
        pose = step(pose, speed, steering)
        fastest = max(fastest, abs(speed))
        last = cmd
        cmd = nav.update(pose, DT, to_child(wall, pose) if tick % 5 == 4 else None)
        if last.searching and cmd.speed * last.speed <= 0.0:
            at_turns.append(abs(speed))
        if not cmd.searching and not last.searching:
            break
    return at_turns, fastest, off_angle


def test_the_car_slows_to_stop_where_its_searched_way_ends_or_turns_back():
    """On a way searched the car drives at `search_speed_mps` and slows at `search_brake_mps2` for
    each change of direction and for the way's end, so that it is nearly stopped there (a car that
    braked only there would coast 3 cm on at 0.25 m/s and 1 m/s^2); without the slowing it is not."""
    r = RecoveryConfig()
    at_turns, fastest, _ = _back_and_round_by_arcs(r)
    assert len(at_turns) >= 2 and fastest == pytest.approx(r.search_speed_mps, abs=1e-6)
    assert max(at_turns) <= MIN_SEARCH_SPEED_MPS + 1.0 * DT + 1e-9
    at_turns, _, _ = _back_and_round_by_arcs(replace(r, search_brake_mps2=1e6))  # no slowing
    assert max(at_turns) > 0.8 * r.search_speed_mps
    with pytest.raises(ValueError, match="search_brake_mps2"):
        RecoveryConfig(search_brake_mps2=0.0)


def test_at_a_change_of_direction_on_a_searched_way_the_car_stands_while_its_steering_swings():
    """deploy.lattice plans a change of direction with the steering swung standing (within a
    direction it models the swing while driving): the car sets off the other way only once its
    steering (3 rad/s here, as the navigator follows it) is within 0.05 rad of the arc's angle."""
    r = RecoveryConfig()
    _, _, off_angle = _back_and_round_by_arcs(r)
    assert off_angle <= navigator.STEER_TOL_RAD + r.steer_rate_radps * DT + 1e-9


def test_with_the_route_behind_and_no_way_by_its_arcs_the_car_k_turns_to_face_it():
    """The goal behind, nothing in the way, and the car's search along the route off (as when its
    arcs find no way): every path of the grid is free but drives away from the route's point. The
    car K-turns to face it at full lock, never forward by the grid's path, and plans again facing
    it; the K-turn is one of the bounded attempts."""
    goal, empty = (-3.0, 0.4), np.empty((0, 2))
    nav = Navigator(Planner(None), PurePursuitTracker(), goal_world=goal,
                    config=NavigatorConfig(recovery=RecoveryConfig(search_progress_m=0.0)))
    r = nav.config.recovery
    pose = (0.0, 0.0, 0.0)
    cmd = nav.update(pose, DT, empty)
    assert nav.plan.ok and cmd.recovering and nav._k_turn and not cmd.searching
    assert nav.recoveries == 1 and nav._recovery_attempts == 1
    ticks = 0
    while cmd.recovering and ticks < 3000:
        assert abs(cmd.steer) == pytest.approx(r.forward_steer_rad)
        pose = step(pose, cmd.speed, cmd.steer)
        cmd = nav.update(pose, DT, empty if ticks % 5 == 4 else None)
        ticks += 1
    assert cmd.stop_reason == "recovery_done"
    assert abs(nav._route_bearing(pose)) <= r.face_route_rad + 0.02  # faces it, to within a tick's turn
    cmd = nav.update(pose, DT, empty)
    assert cmd.replanned and nav.plan.ok and cmd.speed > 0.0 and not cmd.recovering  # on toward the goal
