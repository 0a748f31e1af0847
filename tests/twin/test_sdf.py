"""Gazebo SDF worlds: hand-written snippets whose obstacle positions are worked out by hand."""
import json
import logging
import math
import os
import re

import pytest

from smartbsp.cli import main
from twin.sdf import load_sdf_world
from twin.world import Box, Circle, WorldError

BARN_DIR = os.path.join(os.path.dirname(os.path.dirname(__file__)), "data", "barn")
START, GOAL = (0.0, 0.0, 0.0), (5.0, 0.0)


def _sdf(body: str, version: str = "1.6") -> str:
    return f"<?xml version='1.0'?>\n<sdf version='{version}'><world name='default'>\n{body}\n</world></sdf>\n"


def _model(name: str, pose: str, geometry: str, static: str = "1", link_pose: str = "0 0 0 0 0 0",
           col_pose: str = "0 0 0 0 0 0", pose_attrs: str = "") -> str:
    return (f"<model name='{name}'><static>{static}</static><pose{pose_attrs}>{pose}</pose>"
            f"<link name='link'><pose>{link_pose}</pose><collision name='collision'><pose>{col_pose}</pose>"
            f"<geometry>{geometry}</geometry></collision><visual name='v'><geometry>{geometry}</geometry></visual>"
            "</link></model>")


CYL = "<cylinder><radius>0.1</radius><length>1</length></cylinder>"
GROUND = ("<model name='ground_plane'><static>1</static><link name='link'><collision name='collision'>"
          "<geometry><plane><normal>0 0 1</normal><size>100 100</size></plane></geometry></collision></link></model>")
LIGHT = "<light name='sun' type='directional'><pose>0 0 10 0 0 0</pose></light>"
VISUAL_ONLY = ("<model name='marker'><static>1</static><link name='link'><visual name='v'><geometry>"
               f"{CYL}</geometry></visual></link></model>")


def _load(tmp_path, text, **kw):
    path = tmp_path / "w.world"
    path.write_text(text)
    return load_sdf_world(path, START, GOAL, **kw)


def test_poses_compose_model_link_collision(tmp_path):
    # model at (1, 2) turned +90 deg: the link's +0.5 m along its x goes to +y -> (1, 2.5); the
    # collision's +0.2 m along the (still turned) link's y goes to -x -> (0.8, 2.5)
    w = _load(tmp_path, _sdf(_model("c", f"1 2 0 0 0 {math.pi / 2}", CYL, link_pose="0.5 0 0 0 0 0",
                                    col_pose="0 0.2 0 0 0 0")))
    (c,) = w.obstacles
    assert isinstance(c, Circle) and c.radius == pytest.approx(0.1)
    assert c.center == pytest.approx((0.8, 2.5), abs=1e-9)
    assert (w.start, w.goal, w.name) == (START, GOAL, "w")


def test_box_yaws_add_and_a_box_on_its_side_is_still_upright(tmp_path):
    box = "<box><size>1 0.4 0.5</size></box>"
    w = _load(tmp_path, _sdf(
        _model("b", "3 0 0.25 0 0 0.3", box, col_pose="0 0 0 0 0 0.2")
        # rolled 90 deg: the box's y (0.4) points up, its z (0.5) lies along -y on the ground
        + _model("side", f"-2 1 0.2 {math.pi / 2} 0 0", box)
        + _model("deg", "0 -3 0 0 0 90", box, pose_attrs=" degrees='true'")))
    b, side, deg = w.obstacles
    assert isinstance(b, Box) and b.center == pytest.approx((3.0, 0.0)) and b.yaw == pytest.approx(0.5)
    assert b.size == pytest.approx((1.0, 0.4))
    assert side.center == pytest.approx((-2.0, 1.0)) and side.size == pytest.approx((1.0, 0.5))
    assert side.yaw == pytest.approx(0.0, abs=1e-9)
    assert deg.yaw == pytest.approx(math.pi / 2) and deg.center == pytest.approx((0.0, -3.0))


def test_sphere_nested_model_and_skipped_ground_lights_visuals(tmp_path):
    nested = ("<model name='outer'><static>1</static><pose>10 0 0 0 0 3.141592653589793</pose>"
              + _model("inner", "1 0 0 0 0 0", CYL) + "</model>")
    quat = _model("q", "0 4 0 0 0 0.7071067811865476 0.7071067811865476", "<box><size>2 1 1</size></box>",
                  pose_attrs=" rotation_format='quat_xyzw'")
    w = _load(tmp_path, _sdf(LIGHT + GROUND + VISUAL_ONLY + _model("s", "-1 -1 0.3 0 0 0",
                                                                    "<sphere><radius>0.3</radius></sphere>")
                             + nested + quat, version="1.9"))
    s, inner, q = w.obstacles
    assert s == Circle((-1.0, -1.0), 0.3)
    assert inner.center == pytest.approx((9.0, 0.0), abs=1e-9)  # parent turned 180 deg: +1 m -> -1 m
    assert q.yaw == pytest.approx(math.pi / 2) and q.size == pytest.approx((2.0, 1.0))


@pytest.mark.parametrize("body, problem", [
    (_model("rock", "0 0 0 0 0 0", "<mesh><uri>model://rock/mesh.dae</uri></mesh>"), "<mesh> geometry"),
    ("<include><uri>model://cafe_table</uri><name>table1</name></include>", "<include> 'table1'"),
    (_model("cart", "0 0 0 0 0 0", CYL, static="0"), "not <static>"),
    (_model("leaning", "0 0 0 0.3 0 0", CYL), "tilted by 17.2 deg"),
    (_model("wedge", "0 0 0 0 0.2 0", "<box><size>1 1 1</size></box>"), "box tilted"),
    (_model("other", "0 0 0 0 0 0", CYL, pose_attrs=" relative_to='ground_plane'"), "relative_to"),
])
def test_unsupported_models_are_refused_naming_file_and_model(tmp_path, body, problem):
    with pytest.raises(WorldError) as exc:
        _load(tmp_path, _sdf(GROUND + body))
    msg = str(exc.value)
    assert msg.startswith(str(tmp_path / "w.world") + ": model '")
    assert problem in msg and "--skip-unsupported" in msg


def test_skip_unsupported_keeps_the_rest_and_warns(tmp_path, caplog):
    text = _sdf(_model("rock", "0 0 0 0 0 0", "<mesh><uri>m.dae</uri></mesh>") + _model("c", "2 0 0 0 0 0", CYL))
    with caplog.at_level(logging.WARNING, logger="twin.sdf"):
        w = _load(tmp_path, text, skip_unsupported=True)
    assert w.obstacles == (Circle((2.0, 0.0), 0.1),)
    assert any("skipped model 'rock'" in r.getMessage() for r in caplog.records)


def test_bad_files(tmp_path):
    with pytest.raises(WorldError, match="invalid XML"):
        _load(tmp_path, "<sdf><world>")
    with pytest.raises(WorldError, match="no <world>"):
        _load(tmp_path, "<sdf version='1.6'><model name='m'/></sdf>")


def test_cli_needs_start_and_goal_and_exits_2_on_refused_models(tmp_path):
    path = tmp_path / "w.sdf"
    path.write_text(_sdf(_model("rock", "0 0 0 0 0 0", "<mesh><uri>m.dae</uri></mesh>")))
    assert main(["twin", "run", str(path), "--planner", "exact"]) == 2  # no --start/--goal
    assert main(["twin", "run", str(path), "--planner", "exact", "--start", "0", "0", "0",
                 "--goal", "3", "0"]) == 2


def test_barn_world_loads_every_cylinder():
    path = os.path.join(BARN_DIR, "world_0.world")
    text = open(path, encoding="utf-8").read()
    world_part = text.split("<state")[0]  # the state section repeats every model's pose
    expected = re.findall(r"<model name='unit_cylinder_\d+'>\s*<static>1</static>\s*<pose frame=''>(\S+) (\S+) ",
                          world_part)
    w = load_sdf_world(path, (-2.25, 3.0, 1.57), (-2.25, 13.0))
    assert len(w.obstacles) == len(expected) == 209
    assert all(isinstance(o, Circle) and o.radius == 0.075 for o in w.obstacles)
    assert [o.center for o in w.obstacles] == [(float(x), float(y)) for x, y in expected]


def test_sweep_takes_sdf_worlds(tmp_path):
    path = tmp_path / "pillar.sdf"
    path.write_text(_sdf(GROUND + _model("pillar", "1.5 0.6 0.5 0 0 0", CYL)))
    out = tmp_path / "sweep"
    assert main(["twin", "sweep", "--world", str(path), "--start", "0", "0", "0", "--goal", "3", "0",
                 "--planner", "exact", "--max-time", "1", "--out", str(out)]) == 0
    res = json.loads((out / "exact" / "pillar" / "result.json").read_text())
    assert res["world_file"] == str(path) and res["outcome"] == "timeout"
    assert main(["twin", "sweep", "--world", str(path), "--planner", "exact", "--out", str(out / "x")]) == 2
