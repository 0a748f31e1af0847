"""World files, map_server maps, geometry, generators, and obstacles as PyBullet bodies."""
import json
import math
import os

import numpy as np
import pytest

from smartbsp.errors import InputError
from smartbsp.grid import GridSpec
from twin.generators import (
    CLUTTER_CELL_M,
    FOOTPRINT_CLEARANCE_M,
    GENERATORS,
    SHIPPED_SEEDS,
    SOLVABLE_CLEARANCE,
    SOLVABLE_CLEARANCE_M,
    WORLDS_DIR,
    generate,
    scenario2_paper,
    shipped_world_path,
)
from twin.geometry import WorldGeometry, footprint_path_exists, free_path_exists
from twin.map_server import load_map_world
from twin.polygon import triangulate
from twin.world import Box, Circle, Polygon, World, WorldError, load_world, world_from_dict

VALID = {"name": "wall", "start": [0.0, 0.0, 0.0], "goal": [20.0, 0.0], "goal_tolerance": 0.5,
         "time_limit": 120.0,
         "obstacles": [{"type": "circle", "center": [5, 0.2], "radius": 0.3},
                       {"type": "box", "center": [10, 0], "size": [0.2, 4.0], "yaw": 0.0},
                       {"type": "polygon", "points": [[12, 1], [13, 1], [13, 2], [12.5, 1.5], [12, 2]]}],
         "sensor": {"fov_deg": 120, "range_m": 0.8}, "vehicle": "jetracer"}

U_SHAPE = [[0, 0], [1, 0], [1, 1], [0.8, 1], [0.8, 0.2], [0.2, 0.2], [0.2, 1], [0, 1]]


def test_json_and_yaml_load_the_same(tmp_path):
    yaml = pytest.importorskip("yaml")
    j, y = tmp_path / "w.json", tmp_path / "w.yaml"
    j.write_text(json.dumps(VALID))
    y.write_text(yaml.safe_dump(VALID))
    wj, wy = load_world(j), load_world(y)
    assert wj == wy
    assert wj.obstacles[0] == Circle((5.0, 0.2), 0.3)
    assert wj.obstacles[1] == Box((10.0, 0.0), (0.2, 4.0), 0.0)
    assert isinstance(wj.obstacles[2], Polygon) and wj.sensor.fov_deg == 120.0
    assert world_from_dict(wj.to_dict()) == wj  # round trip


def _broken(**changes):
    d = json.loads(json.dumps(VALID))
    for key, value in changes.items():
        target, parts = d, key.split(".")
        for p in parts[:-1]:
            target = target[int(p)] if p.isdigit() else target[p]
        if value is _DELETE:
            del target[parts[-1]]
        else:
            target[int(parts[-1]) if parts[-1].isdigit() else parts[-1]] = value
    return d


_DELETE = object()


@pytest.mark.parametrize("changes, field", [
    ({"goal": _DELETE}, "goal: missing required field"),
    ({"start": "origin"}, "start: expected a list of 3 numbers"),
    ({"start": [0, 0]}, "start: expected 3 numbers"),
    ({"goal_tolerance": "0.5"}, "goal_tolerance: expected a number"),
    ({"obstacles.0.radius": -1}, "obstacles[0].radius: must be > 0"),
    ({"obstacles.0.center": [5, True]}, "obstacles[0].center[1]: expected a number"),
    ({"obstacles.1.size": [0.2, 0]}, "obstacles[1].size[1]: must be > 0"),
    ({"obstacles.2.points": [[0, 0], [1, 1]]}, "obstacles[2].points: a polygon needs at least 3 points"),
    ({"obstacles.2.points": [[0, 0], [2, 2], [2, 0], [0, 1]]}, "obstacles[2].points: polygon edges cross"),
    ({"obstacles.1.type": "sphere"}, "obstacles[1].type: expected circle|box|polygon"),
    ({"obstacles.1.type": _DELETE}, "obstacles[1].type: missing required field"),
    ({"sensor.fov_deg": 400}, "sensor.fov_deg: must be <= 360"),
    ({"sensor.rings": 2}, "sensor.rings: expected an integer >= 3"),
    ({"sensor.sectors": 7.5}, "sensor.sectors: expected an integer >= 2"),
    ({"vehicle": "truck"}, "vehicle: expected one of jetracer|diffdrive"),
])
def test_malformed_worlds_name_the_file_and_field(tmp_path, changes, field):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(_broken(**changes)))
    with pytest.raises(WorldError) as err:
        load_world(path)
    assert str(err.value).startswith(str(path) + ": ")
    assert field in str(err.value)
    assert isinstance(err.value, InputError)  # the CLI maps it to exit status 2


def test_a_worlds_sensor_sets_the_planner_grid_size():
    from twin.closed_loop import planner_spec

    doc = _broken()
    doc["sensor"] = {"fov_deg": 120, "range_m": 0.8, "sectors": 7, "rings": 9}
    world = world_from_dict(doc)
    assert planner_spec(world) == GridSpec(fov_deg=120.0, range_m=0.8, sectors=7, rings=9)
    assert world_from_dict(world.to_dict()) == world
    del doc["sensor"]
    assert planner_spec(world_from_dict(doc)) == GridSpec()


def test_bad_json_and_yaml_and_missing_file(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text('{"start": [0, 0, 0], "goal": [1, 0],')
    with pytest.raises(WorldError, match=r"bad\.json: \(file\): invalid JSON"):
        load_world(path)
    ypath = tmp_path / "bad.yaml"
    ypath.write_text("start: [0, 0\n")
    with pytest.raises(WorldError, match=r"bad\.yaml: \(file\): invalid YAML"):
        load_world(ypath)
    with pytest.raises(WorldError, match="cannot read"):
        load_world(tmp_path / "nope.json")


def _write_pgm(path, pixels):
    h, w = pixels.shape
    path.write_bytes(b"P5\n# test map\n%d %d\n255\n" % (w, h) + pixels.astype(np.uint8).tobytes())


def test_map_server_world_from_a_pgm(tmp_path):
    # 20 x 10 cells at 0.1 m; origin (-1, -0.5). Black = occupied (map_server, negate 0).
    img = np.full((10, 20), 254, dtype=np.uint8)
    img[0, :] = 0  # top row of the image: y in [0.4, 0.5)
    img[3:7, 12:14] = 0  # a 0.2 x 0.4 m block
    img[8, 2] = 205  # unknown: free by default
    _write_pgm(tmp_path / "map.pgm", img)
    (tmp_path / "map.yaml").write_text("image: map.pgm\nresolution: 0.1\norigin: [-1.0, -0.5, 0.0]\n"
                                       "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    w = load_map_world(tmp_path / "map.yaml", start=(-0.5, 0.0, 0.0), goal=(0.5, 0.0))
    assert all(isinstance(o, Box) for o in w.obstacles)
    # the top image row is one merged box; image rows 3-6 are y in [-0.2, 0.2)
    centers = {tuple(np.round(o.center, 6)): tuple(np.round(o.size, 6)) for o in w.obstacles}
    assert centers == {(0.0, 0.45): (2.0, 0.1), (0.3, 0.0): (0.2, 0.4)}
    assert w.start == (-0.5, 0.0, 0.0) and w.goal == (0.5, 0.0)
    w2 = load_map_world(tmp_path / "map.yaml", (-0.5, 0.0, 0.0), (0.5, 0.0), unknown_is_occupied=True)
    assert len(w2.obstacles) == 3
    (tmp_path / "bad.yaml").write_text("image: map.pgm\norigin: [0, 0, 0]\n")
    with pytest.raises(WorldError, match=r"bad\.yaml: resolution: missing required field"):
        load_map_world(tmp_path / "bad.yaml", (0, 0, 0), (1, 0))


def test_map_server_world_from_a_png(tmp_path):
    Image = pytest.importorskip("PIL.Image")
    img = np.full((5, 5), 255, dtype=np.uint8)
    img[2, 2] = 0
    Image.fromarray(img).save(tmp_path / "m.png")
    (tmp_path / "m.yaml").write_text("image: m.png\nresolution: 0.5\norigin: [0, 0, 0]\n")
    w = load_map_world(tmp_path / "m.yaml", (0.2, 0.2, 0.0), (2.2, 2.2))
    assert [(o.center, o.size) for o in w.obstacles] == [((1.25, 1.25), (0.5, 0.5))]


def test_geometry_distances_and_clearance():
    w = World(name="g", start=(0, 0, 0), goal=(5, 0),
              obstacles=(Circle((2.0, 0.0), 0.5), Box((0.0, 3.0), (2.0, 1.0), math.pi / 2), Polygon(tuple(
                  (x + 4.0, y - 3.0) for x, y in U_SHAPE))))
    g = WorldGeometry(w)
    np.testing.assert_allclose(g.distance(np.array([[0.0, 0.0], [2.0, 0.2], [0.0, 1.0], [4.5, -2.5]])),
                               [1.5, 0.0, 1.0, 0.3], atol=1e-12)  # (4.5, -2.5) is inside the U's notch
    car = np.array([[0.0, 0.1], [-0.2, 0.1], [-0.2, -0.1], [0.0, -0.1]])
    assert g.polygon_clearance(car) == pytest.approx(1.5)
    assert g.polygon_clearance(car + [1.6, 0.0]) == 0.0  # overlaps the circle
    assert g.polygon_clearance(car + [4.6, -2.6]) == pytest.approx(0.1)  # in the notch: walls 0.1 away


def test_triangulation_of_a_non_convex_polygon():
    tris = triangulate(U_SHAPE)
    assert len(tris) == len(U_SHAPE) - 2
    pts = np.asarray(U_SHAPE, dtype=float)
    def tri_area(a, b, c):
        (x1, y1), (x2, y2) = pts[b] - pts[a], pts[c] - pts[a]
        return abs(x1 * y2 - x2 * y1) / 2

    area = sum(tri_area(*t) for t in tris)
    assert area == pytest.approx(1.0 - 0.6 * 0.8)
    assert len(triangulate(U_SHAPE[::-1])) == 6  # clockwise input too


@pytest.mark.parametrize("name", sorted(GENERATORS))
def test_generators_are_deterministic_solvable_and_shipped(name):
    a, b, c = generate(name, 11), generate(name, 11), generate(name, 12)
    assert a == b
    assert a != c
    clearance = SOLVABLE_CLEARANCE[name]
    check = free_path_exists if clearance == SOLVABLE_CLEARANCE_M else footprint_path_exists
    assert check(a, clearance)
    geom = WorldGeometry(a)
    # start and goal are clear of obstacles: 0.5 m (the car's half-length plus margin), in a
    # corridor at least the solvability clearance
    assert geom.distance(np.array([a.start[:2], a.goal])).min() > (clearance if name == "corridor" else 0.5)
    for seed in SHIPPED_SEEDS:
        assert load_world(shipped_world_path(name, seed)) == generate(name, seed)


def test_footprint_path_check_against_a_gap_computed_by_hand():
    # a wall across the way with a 0.6 m gap: passable for clearances below 0.3 m less one 5 cm
    # cell (the check is conservative by a cell), closed above 0.3 m
    wall = (Box((2.0, 2.8), (0.2, 5.0)), Box((2.0, -2.8), (0.2, 5.0)))
    sides = (Box((2.0, 5.4), (6.0, 0.2)), Box((2.0, -5.4), (6.0, 0.2)),  # a closed room around it
             Box((-1.0, 0.0), (0.2, 11.0)), Box((5.0, 0.0), (0.2, 11.0)))
    w = World(name="gap", start=(0.0, 0.0, 0.0), goal=(4.0, 0.0), obstacles=wall + sides)
    assert footprint_path_exists(w, 0.2) and footprint_path_exists(w, 0.24)
    assert not footprint_path_exists(w, 0.31) and not footprint_path_exists(w, 0.5)
    assert FOOTPRINT_CLEARANCE_M == pytest.approx(math.hypot(0.24, 0.17) / 2 + 0.05, abs=1e-3)


def test_new_generators_settings():
    paper = scenario2_paper()
    assert load_world(os.path.join(WORLDS_DIR, "scenario2_paper.json")) == paper
    assert paper.obstacles == (Box((10.0, 0.0), (4.0, 20.0), 0.0),) and paper.goal_tolerance == 3.0
    assert (paper.start, paper.goal) == ((0.0, 0.0, 0.0), (20.0, 0.0))
    dense = generate("scenario1_dense", 0)
    assert 18 <= len(dense.obstacles) <= 26
    for seed in range(3):
        wall = generate("long_wall", seed).obstacles[0]
        assert 5.0 <= wall.size[0] <= 20.0
        assert math.radians(30) <= wall.yaw <= math.radians(150)
        # the straight line y = 0 crosses the wall's centreline within its length
        t = -wall.center[1] / math.sin(wall.yaw)
        assert abs(t) <= wall.size[0] / 2.0
        clutter = generate("clutter", seed)
        cells = sum(o.size[0] * o.size[1] for o in clutter.obstacles[:-2]) / CLUTTER_CELL_M ** 2
        assert 0.10 * 44 * 20 - 30 <= cells <= 0.35 * 44 * 20 + 1  # 10-35% fill, less what start/goal cleared
        walls = [o for o in generate("corridor", seed).obstacles if isinstance(o, Polygon)]
        assert len(walls) == 2


def test_generated_worlds_have_the_papers_settings():
    s1 = generate("scenario1", 0)
    assert len(s1.obstacles) >= 8 and all(1.0 < o.center[0] < 9.0 for o in s1.obstacles)
    s2 = generate("scenario2", 0)
    wall = s2.obstacles[0]
    assert wall.size[1] >= 3.0 and abs(wall.center[1]) < wall.size[1] / 2  # blocks the straight line
    t1, t2 = generate("car_test1", 0), generate("car_test2", 0)
    assert (t1.sensor.fov_deg, t1.sensor.range_m) == (120.0, 0.8)
    assert t1.obstacles[0].center[0] < t1.goal[0]  # the goal is behind the wall
    assert t2.sensor.fov_deg == 180.0 and isinstance(t2.obstacles[0], Polygon)
    assert not free_path_exists(World(name="closed", start=(0, 0, 0), goal=(3, 0),
                                      obstacles=(Circle((3.0, 0.0), 0.5), Circle((0, 0), 0.1))), 0.3)


def test_obstacles_in_pybullet_are_hit_by_lidar_and_contacts(client):
    from smartbsp.lidar import LidarParams
    from twin.sim import Twin

    # a U opening toward the sensor: beams into the notch must reach its back wall (non-convex)
    u = Polygon(tuple((2.0 - y, x - 0.5) for x, y in U_SHAPE))  # notch x in [1.0, 1.8], opens toward -x
    world = World(name="u", start=(0.0, 0.0, 0.0), goal=(3.0, 0.0), obstacles=(u,))
    lidar = LidarParams(beams=8, fov_deg=360, mount_x_m=0.0, mount_yaw_rad=0.0)
    from twin.sim import TwinConfig

    with Twin(world, TwinConfig(lidar=lidar), client=client) as twin:
        ranges = twin.scan().ranges
        assert ranges[4] == pytest.approx(1.8, abs=5e-3)  # beam 0 deg: the notch's back wall at x = 1.8
        twin.vehicle.set_pose((0.8, 0.0, 0.0))  # nose in the notch
        twin.command(0.3, 0.0)
        hit = False
        for _ in range(250):
            twin.step_control()
            if twin.collided():
                hit = True
                break
        assert hit and twin.clearance() < 0.01


def test_many_circles_become_compound_bodies_that_rays_and_contacts_still_see(client):
    from smartbsp.lidar import LidarParams
    from twin.bullet_world import COMPOUND_ABOVE
    from twin.sim import Twin, TwinConfig

    # a BARN-like row of 100 pillars (r 0.1 m) along y = 1, every 0.5 m, and one dead ahead at x = 2
    pillars = tuple(Circle((0.5 * i - 20.0, 1.0), 0.1) for i in range(100)) + (Circle((2.0, 0.0), 0.1),)
    assert len(pillars) > COMPOUND_ABOVE
    world = World(name="pillars", start=(0.0, 0.0, 0.0), goal=(3.0, 0.0), obstacles=pillars)
    lidar = LidarParams(beams=4, fov_deg=360, mount_x_m=0.0, mount_yaw_rad=0.0)  # beams -180, -90, 0, 90 deg
    with Twin(world, TwinConfig(lidar=lidar), client=client) as twin:
        assert len(twin.obstacle_ids) == 7  # 101 circles in compounds of at most 16
        twin.vehicle.set_pose((0.5, 0.0, 0.0))  # the pillar at x = 0.5 is straight to the left
        ranges = twin.scan().ranges
        assert ranges[3] == pytest.approx(0.9, abs=5e-3) and ranges[2] == pytest.approx(1.4, abs=5e-3)
        for x in (-20.0, -5.0, 10.0, 29.5):  # every pillar is there, first to last
            hit = twin.client.rayTest([x, 0.0, 0.2], [x, 2.0, 0.2])[0]
            assert hit[0] >= 0 and hit[2] * 2.0 == pytest.approx(0.9, abs=5e-3)
        twin.command(0.3, 0.0)
        hit = False
        for _ in range(500):
            twin.step_control()
            if twin.collided():
                hit = True
                break
        assert hit and twin.pose()[0] > 1.5 and twin.clearance() < 0.01


@pytest.mark.parametrize("vehicle", ["jetracer", "jackal"])
def test_obstacles_and_the_ground_are_never_a_contact_pair(client, vehicle):
    from twin.sim import Twin, TwinConfig

    # capsules stick out below the ground (bullet_world): with PyBullet's default "either mask" filter,
    # every obstacle and the ground made a pair whose contacts Bullet computed each step
    pillars = tuple(Circle((0.5 * i - 20.0, 1.0), 0.1) for i in range(100))
    world = World(name="pillars", start=(0.0, 0.0, 0.0), goal=(3.0, 0.0), obstacles=pillars)
    with Twin(world, TwinConfig(vehicle=vehicle), client=client) as twin:
        twin.command(0.3, 0.0)
        for _ in range(25):
            twin.step_control()
        assert twin.client.getContactPoints(bodyA=twin.ground_id, bodyB=twin.vehicle.body_id)  # the wheels
        for oid in twin.obstacle_ids:
            assert not twin.client.getContactPoints(bodyA=twin.ground_id, bodyB=oid)
