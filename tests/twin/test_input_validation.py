"""Bad world files, maps and map flags through `smartbsp twin run` / `hil` (exit 2, one line naming
the file and field, nothing written), output folders chosen by a world's name, results kept when
the picture fails, and `twin sweep` resuming only a sweep made with the same options."""
import json
import logging
import os

import numpy as np
import pytest
from cli_testing import assert_refused, errors_of

from smartbsp.cli import main
from twin import world as W
from twin.map_server import load_map_world

SMALL = {"name": "small", "start": [0.0, 0.0, 0.0], "goal": [1.5, 0.0], "goal_tolerance": 0.3, "time_limit": 5.0,
         "obstacles": [{"type": "circle", "center": [5.0, 3.0], "radius": 0.2}]}


def with_(**changes):
    return json.dumps({**SMALL, **changes}).encode()


def nested(n):
    return ("[" * n + "]" * n).encode()


def polygon(n, radius=2.0, center=(5.0, 5.0)):
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return [[center[0] + radius * np.cos(t), center[1] + radius * np.sin(t)] for t in a]


WORLD_FILES = [
    ("latin1.json", b'{"name": "caf\xe9", "start": [0, 0, 0], "goal": [1, 0]}', "(file): not UTF-8"),
    ("binary.json", bytes(range(256)) * 4, "(file): binary data"),
    ("binary.yaml", b"start: [0, 0, 0]\x00\x01\x02", "(file): binary data"),
    ("nested.json", nested(100_000), "(file)"),
    ("nested.yaml", nested(100_000), "(file)"),
    ("alias.yaml", b"a: &a [1, 2]\nstart: *a\ngoal: [1, 0]\n", "start: expected 3 numbers"),
    ("list.json", b"[1, 2, 3]", "(top level): expected an object"),
    ("huge.json", b" " * (W.MAX_FILE_BYTES + 1), "(file):"),
    ("goal_far.json", with_(goal=[1e308, 0.0]), "goal[0]: must be within"),
    ("radius.json", with_(obstacles=[{"type": "circle", "center": [5, 5], "radius": 1e308}]),
     "obstacles[0].radius: must be within"),
    ("bigint.json", with_(start=[10**400, 0, 0]), "start[0]"),
    ("time.json", with_(time_limit=1e300), "time_limit"),
    ("string_number.json", with_(goal_tolerance="0.5"), "goal_tolerance: expected a number"),
    ("fov_string.json", with_(sensor={"fov_deg": "100"}), "sensor.fov_deg: expected a number"),
    ("many_points.json", with_(obstacles=[{"type": "polygon", "points": polygon(50_000)}]),
     "obstacles[0].points: 50000 points; at most"),
    ("many_circles.json", with_(obstacles=[{"type": "circle", "center": [5 + i % 100, 5 + i // 100], "radius": 0.1}
                                           for i in range(20_000)]), "obstacles: 20000 obstacles; at most"),
    ("start_inside.json", with_(obstacles=[{"type": "circle", "center": [0.1, 0.0], "radius": 0.3}]),
     "start: [0, 0] is inside obstacles[0] (circle)"),
    ("goal_inside.json",
     with_(obstacles=[SMALL["obstacles"][0], {"type": "polygon", "points": polygon(8, 0.5, (1.5, 0))}]),
     "goal: [1.5, 0] is inside obstacles[1] (polygon)"),
    ("goal_in_box.json", with_(obstacles=[{"type": "box", "center": [1.5, 0.1], "size": [1, 1], "yaw": 0.3}]),
     "goal: [1.5, 0] is inside obstacles[0] (box)"),
]


@pytest.mark.parametrize("name,data,fragment", WORLD_FILES, ids=[w[0] for w in WORLD_FILES])
def test_a_bad_world_file_is_refused_naming_file_and_field(tmp_path, monkeypatch, caplog, capsys, name, data,
                                                           fragment):
    monkeypatch.chdir(tmp_path)
    (tmp_path / name).write_bytes(data)
    before = sorted(os.listdir(tmp_path))
    for command in (["twin", "run"], ["hil"]):
        caplog.clear()
        assert_refused(caplog, capsys, [*command, name, "--max-time", "1"], name + ":", fragment)
    assert sorted(os.listdir(tmp_path)) == before  # no runs/ folder


def test_the_limits_themselves_load(tmp_path):
    """A world at every limit loads (in bounded time: the checks are not the bottleneck)."""
    obstacles = [{"type": "circle", "center": [5 + i % 50, 5 + i // 50], "radius": 0.1}
                 for i in range(W.MAX_OBSTACLES - 1)]
    obstacles.append({"type": "polygon", "points": polygon(W.MAX_POLYGON_POINTS, 1.0, (-5.0, -5.0))})
    path = tmp_path / "limits.json"
    path.write_bytes(with_(obstacles=obstacles, goal=[W.MAX_COORDINATE_M, 0.0], time_limit=W.MAX_TIME_LIMIT_S))
    world = W.load_world(path)
    assert len(world.obstacles) == W.MAX_OBSTACLES and world.goal == (W.MAX_COORDINATE_M, 0.0)


# ---------------------------------------------------------------------------------------------
# map_server maps


def write_map(folder, image: bytes, name="map.pgm", **meta):
    (folder / name).write_bytes(image)
    doc = {"image": name, "resolution": 0.05, "origin": [0.0, 0.0, 0.0], "negate": 0,
           "occupied_thresh": 0.65, "free_thresh": 0.196, **meta}
    (folder / "map.yaml").write_text(json.dumps(doc))  # JSON is YAML
    return "map.yaml"


def p2(width, height, pixels, maxval=255):
    return f"P2\n{width} {height}\n{maxval}\n{pixels}\n".encode()


def checkerboard(n):
    board = ((np.indices((n, n)).sum(axis=0) % 2) * 254).astype(np.uint8)
    return f"P5\n{n} {n}\n255\n".encode() + board.tobytes()


FREE_4x4 = p2(4, 4, " ".join(["254"] * 16))
MAPS = [
    (p2(4, 4, " ".join(["0"] * 16), maxval=0), {}, "maxval must be in 1-65535"),
    (p2(-3, 4, " ".join(["0"] * 12)), {}, "each side must be 1 to"),
    (p2(0, 0, ""), {}, "0 x 0 pixels"),
    (p2(2, 2, "1 2 x 4"), {}, "pixel b'x' is not a non-negative integer"),
    (p2(2, 2, "1 2 3.5 4"), {}, "pixel b'3.5'"),
    (p2(2, 2, "1 2 3 999"), {}, "above maxval"),
    (p2(2, 2, "1 2"), {}, "fewer pixels"),
    (b"P5\n2 2\n", {}, "truncated PGM header"),
    (b"P5\n2 two\n255\n", {}, "bad PGM header"),
    (checkerboard(1000), {}, f"more than {W.MAX_MAP_BOXES} boxes"),
    (f"P5\n{W.MAX_MAP_SIDE + 1} 1\n255\n".encode() + bytes(W.MAX_MAP_SIDE + 1), {}, "each side must be 1 to"),
    (FREE_4x4, {"resolution": -1}, "resolution: must be > 0"),
    (FREE_4x4, {"resolution": 1000.0}, "resolution: 4 x 4 pixels of 1000 m"),
    (FREE_4x4, {"origin": [0, "nan", 0]}, "origin[1]: expected a number"),
    (FREE_4x4, {"free_thresh": 0.9}, "free_thresh: must be in [0, occupied_thresh"),
    (FREE_4x4, {"occupied_thresh": 2}, "occupied_thresh: must be within"),
]


@pytest.mark.parametrize("image,meta,fragment", MAPS, ids=[m[2] for m in MAPS])
def test_a_bad_map_is_refused(tmp_path, monkeypatch, caplog, capsys, image, meta, fragment):
    monkeypatch.chdir(tmp_path)
    yaml_name = write_map(tmp_path, image, **meta)
    assert_refused(caplog, capsys, ["twin", "run", yaml_name, "--start", "0.05", "0.05", "0", "--goal", "0.1", "0.1"],
                   "map.yaml:", fragment)
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("flags,fragment", [
    (["--start", "nan", "0", "0", "--goal", "0.1", "0.1"], "argument --start"),
    (["--start", "0", "0", "0", "--goal", "inf", "0.1"], "argument --goal"),
    (["--start", "0", "0", "0", "--goal", "0.1", "0.1", "--time-limit", "-5"], "argument --time-limit"),
    (["--start", "0", "0", "0", "--goal", "0.1", "0.1", "--goal-tolerance", "-1"], "argument --goal-tolerance"),
    (["--start", "0", "0", "0", "--goal", "0.1", "0.1", "--goal-tolerance", "nan"], "argument --goal-tolerance"),
    (["--start", "0.125", "0.125", "0", "--goal", "0.05", "0.05"], "start: [0.125, 0.125] is inside an occupied map"),
])
def test_map_world_flags(tmp_path, monkeypatch, caplog, capsys, flags, fragment):
    monkeypatch.chdir(tmp_path)
    # 4 x 4 free but for pixel (row 1, column 2): map rows run top down, so cell y 0.10-0.15, x 0.10-0.15
    pixels = ["254"] * 16
    pixels[1 * 4 + 2] = "0"
    yaml_name = write_map(tmp_path, p2(4, 4, " ".join(pixels)))
    for command in (["twin", "run"], ["hil"]):
        caplog.clear()
        assert_refused(caplog, capsys, [*command, yaml_name, *flags], fragment)
    with pytest.raises(W.WorldError, match=r"goal tolerance \(--goal-tolerance\): must be > 0"):
        load_map_world(yaml_name, (0, 0, 0), (0.1, 0.1), goal_tolerance=-1)


# ---------------------------------------------------------------------------------------------
# output folders


def test_a_world_name_never_picks_a_folder_outside_runs_and_a_failed_picture_keeps_the_result(
        tmp_path, monkeypatch, caplog):
    import twin.plot

    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    (work / "w.json").write_bytes(with_(name="../../escape"))

    def broken_plot(*args, **kwargs):
        raise ValueError("the picture broke")

    monkeypatch.setattr(twin.plot, "plot_run", broken_plot)
    status = main(["twin", "run", "w.json", "--planner", "exact", "--max-time", "0.3"])
    assert status == 1  # timeout: not reached
    result = json.loads((work / "runs" / "escape" / "result.json").read_text())
    assert result["outcome"] == "timeout" and result["world"] == "../../escape"
    assert sorted(os.listdir(tmp_path)) == ["work"] and sorted(os.listdir(work)) == ["runs", "w.json"]
    assert os.listdir(work / "runs") == ["escape"]
    assert any("path.png not written" in e and "the picture broke" in e for e in errors_of(caplog))


# ---------------------------------------------------------------------------------------------
# sweep resume


def test_sweep_resumes_only_with_the_same_options(tmp_path, caplog, capsys):
    caplog.set_level(logging.INFO)
    out = str(tmp_path / "sweep")
    base = ["twin", "sweep", "--generator", "car_test1", "--worlds", "1", "--seed", "3", "--planner", "exact",
            "--max-time", "0.3", "--out", out]
    assert main(base) == 0
    result = tmp_path / "sweep" / "exact" / "car_test1_seed3" / "result.json"
    first = result.read_text()
    config = json.loads((tmp_path / "sweep" / "sweep.json").read_text())["config"]
    assert config["tracker"] is None and config["max_time"] == 0.3  # None: the vehicle's default tracker
    caplog.clear()
    assert main(base) == 0  # the same options: resumed, the run skipped
    assert result.read_text() == first and "already finished" in caplog.text
    for extra, fragment in [
            (["--tracker", "pid"], "--tracker (not given), this sweep asks for --tracker pid"),
            (["--max-time", "5"], "--max-time 0.3, this sweep asks for --max-time 5.0"),
            (["--stuck-time", "3"], "--stuck-time"),
            (["--vehicle", "diffdrive"], "--vehicle (not given)")]:
        caplog.clear()
        assert_refused(caplog, capsys, base + extra, out, fragment, "use another --out")
        assert result.read_text() == first
    os.unlink(tmp_path / "sweep" / "sweep.json")  # runs from before the options were kept
    caplog.clear()
    caplog.set_level(logging.WARNING)
    assert_refused(caplog, capsys, base, "no readable sweep.json")
