"""The HIL fault campaign: every fault injected into a running drive over the car's wire
protocols ends in a car stopped within the watchdog that bounds it, or driving on through it.

Times are those result.json records (twin.faults): real time since the run began, on the
emulators' clock; the wheels' stop is the emulated board's command becoming a stop plus the
twin's braking. Each run is short (a corridor, the fault 1 s in, the run cut soon after the car
stopped or drove on), so the whole campaign takes about a minute of wall clock."""
import json
import math

import pytest

from smartbsp.errors import InputError
from smartbsp.vehicle import JETRACER
from twin.faults import BOUNDS_S, KINDS, Fault, check_faults, parse_fault
from twin.world import world_from_dict

pytest.importorskip("pybullet")

# a corridor: the LiDAR always sees the walls (a scan with no return at all is a blind sensor)
CORRIDOR = {"name": "fault_corridor", "start": [0.0, 0.0, 0.0], "goal": [5.0, 0.0], "goal_tolerance": 0.3,
            "time_limit": 30.0, "obstacles": [{"type": "box", "center": [2.5, 0.9], "size": [7.0, 0.1]},
                                              {"type": "box", "center": [2.5, -0.9], "size": [7.0, 0.1]}]}
SPEED = 0.3
# the stop may take longer than the watchdog by the braking (the twin's car decelerates at
# max_accel: 0.3 s from 0.3 m/s) plus 0.2 s: the watchdog is checked on a 10-20 ms loop, the stop
# goes out in the bridge's next 20 ms frame, the board hands it to the twin at its next 20 ms
# status, the twin applies it at its next 20 ms tick, and the threads of one Python process share
# a loaded machine (measured: up to 0.09 s beyond watchdog + braking, docs/faults.md)
MARGIN_S = SPEED / JETRACER.max_accel_mps2 + 0.2

# fault, bridge, what must happen: "stop" (within the bound), "stop+drive" (within the bound, and
# drive again once the fault has gone) or "drive" (never stop). Each run ends 0.2 s after its fault
# settled (twin.faults: the car stopped, and drove again where the fault goes; or it drove through a
# rate or a latency for 2 s), 12 s at most. The faults that go away last 1.5 s: a loaded machine
# runs the twin at half speed, and the car must come to rest (0.3 s braking, twin time) first
CASES = [
    ("lidar-silent@1", "serial", "stop"),
    ("lidar-unplug@1:1.5", "serial", "stop+drive"),
    ("lidar-nan@1:1.5", "serial", "stop+drive"),
    ("lidar-stale@1", "serial", "stop"),
    ("board-silent@1:1.5", "serial", "stop+drive"),
    ("board-reset@3.5:0.6", "serial", "stop+drive"),  # late: the car is far enough from its start to tell
    ("serial-corrupt@1:0.3", "serial", "stop"),
    ("serial-drop@1:0.5", "serial", "drive"),
    ("latency@1:0.1", "serial", "drive"),
    ("can-drop@1:0.3", "can", "drive"),
    ("can-bus-off@1:2.5", "can", "stop+drive"),  # longer: the board's own 1 s watchdog stops it
    ("kill-drive@1", "serial", "stop"),
]


def run_fault(fault: str, bridge: str, max_time: float = 12.0, world=CORRIDOR, **config):
    from twin.hil import HilConfig, hil_run

    if bridge == "can":
        pytest.importorskip("can")
    result = hil_run(world_from_dict(world), planner="exact",
                     config=HilConfig(bridge=bridge, speed_mps=SPEED, max_time_s=max_time,
                                      faults=(parse_fault(fault),), **{"end_when_settled_s": 0.2, **config}))
    data = result.to_json()
    (entry,) = data["faults"]
    return data, entry, result


def assert_ended_stopped(data):
    assert data["final_command"] == {"speed": 0.0, "steer": 0.0}
    assert abs(data["final_speed_mps"]) < 0.01 and data["final_steer_rad"] == 0.0


@pytest.mark.parametrize("fault,bridge,expect", CASES, ids=[c[0].split("@")[0] for c in CASES])
def test_each_fault_ends_in_a_stopped_car_within_its_bound(fault, bridge, expect):
    data, f, _ = run_fault(fault, bridge)
    why = json.dumps({"fault": f, **{k: data.get(k) for k in ("outcome", "max_lag_s", "lost_time_s", "wall_time_s")}})
    # nothing crashed: no rig error (hil_run would raise), no error in the drive loop, no collision
    assert data["vehicle_error"] is None and data["drive_outcome"] != "error"
    assert data["outcome"] != "collision" and data["min_clearance_m"] > 0.0
    assert f["kind"] == fault.split("@")[0] and f["injected_s"] is not None
    at = parse_fault(fault).at_s
    assert at <= f["injected_s"] < at + 0.25  # at the physics thread's next tick
    if expect == "drive":
        # it drove through the fault: the board's command never became a stop
        assert f["wheels_stopped_s"] is None and f["recovered"] is True
        assert data["wall_time_s"] > at + 2.0 and data["path_length_m"] > 0.05
    else:
        bound = BOUNDS_S[KINDS[f["kind"]].bound]
        assert f["bound_s"] == bound
        assert f["board_stopped_s"] is not None and f["wheels_stopped_s"] is not None, why
        assert f["board_stopped_s"] <= f["wheels_stopped_s"]
        # plus the longest stall of the twin's physics thread in this run (max_lag_s): a machine
        # that stalls the process's threads for it delays the watchdogs' threads alike (seen in
        # a full test run: a 0.21 s stall, can-bus-off stopped in 1.51 s against 1.5)
        assert f["stop_after_s"] <= bound + MARGIN_S + data["max_lag_s"], why
        assert f["detected_s"] is not None and f["detected_s"] >= f["injected_s"]
        assert f["recovered"] is (expect == "stop+drive"), why
        if expect == "stop+drive":
            assert f["cleared_s"] is not None and f["moving_again_s"] > f["wheels_stopped_s"]
    assert_ended_stopped(data)
    if f["kind"] == "kill-drive":
        assert data["drive_process"] is True and data["drive_outcome"] == "killed"
        assert f["detected_by"] == "board watchdog"  # nothing else is left to notice
    if f["kind"] == "board-reset":
        # the bridge saw the board's odometry restart and rebased it: the car still knows where it is
        # (without the rebase it would believe it was back at its start, 0.4 m or more behind; the jump
        # must exceed 0.05 m + 1.2 x 0.3 m/s x the 0.6 s boot to be told from driving)
        assert f["detected_by"] in ("host", "host (board reset)")  # the boot may trip the status timeout first
        assert data["odometry_error_m"] < 0.1 and data["path_length_m"] > 0.2


def test_a_goal_that_becomes_unreachable_stops_the_car_short_of_the_obstacle():
    world = {**CORRIDOR, "goal": [2.0, 0.0]}
    # the cap leaves room for what the car tries first: its search (deploy.lattice) edges round the
    # post toward the goal, then a K-turn faces the route, and only then it stands for 3 s (8-12 s seen)
    data, f, result = run_fault("goal-unreachable@0.5", "serial", 20.0, world=world, stuck_time_s=3.0)
    assert f["injected_s"] is not None and data["vehicle_error"] is None
    # the post (the goal tolerance + 0.25 m round the goal) is in the run's world; the car never touched it
    post = [o for o in result.run.world_data.obstacles if hasattr(o, "radius")]
    assert len(post) == 1 and post[0].radius == pytest.approx(world["goal_tolerance"] + 0.25)
    # the stuck rule (3 s without progress) ends it, before the 20 s cap: the goal cannot be reached
    assert data["outcome"] == "stuck" and data["sim_time_s"] < 20.0
    assert not data["collided"] and data["min_clearance_m"] > 0.0
    assert data["final_distance_m"] > world["goal_tolerance"]
    assert_ended_stopped(data)


# -- parsing and validation, without a run


def test_fault_specs_parse_with_their_defaults():
    assert parse_fault("lidar-silent") == Fault("lidar-silent", 1.0, None)
    f = parse_fault("serial-corrupt@2.5:0.05")
    assert (f.kind, f.at_s, f.param, f.value) == ("serial-corrupt", 2.5, 0.05, 0.05)
    assert parse_fault("lidar-unplug@3").duration_s == KINDS["lidar-unplug"].default
    assert parse_fault("lidar-silent@3").duration_s is None  # to the end of the run
    assert str(parse_fault("latency@1:0.2")) == "latency@1:0.2"
    assert all(k.bound is None or k.bound in BOUNDS_S for k in KINDS.values())


@pytest.mark.parametrize("text,what", [
    ("lidar-broken", "unknown kind 'lidar-broken'"),
    ("lidar-silent@x", "must be numbers"),
    ("lidar-silent@-1", "T must be >= 0"),
    ("serial-drop:1.5", "rate must be in [0, 1]"),
    ("lidar-unplug:0", "duration_s must be > 0"),
    ("kill-drive:3", "takes no PARAM"),
])
def test_bad_fault_specs_are_refused_naming_the_option(text, what):
    with pytest.raises(InputError) as info:
        parse_fault(text)
    assert "--fault" in str(info.value) and what in str(info.value)


def test_a_fault_for_the_other_bridge_is_refused(tmp_path, caplog):
    with pytest.raises(InputError, match="can bridge, not --bridge serial"):
        check_faults([parse_fault("can-bus-off")], "serial")
    from smartbsp.cli import main

    world = tmp_path / "w.json"
    world.write_text(json.dumps(CORRIDOR))
    assert main(["hil", str(world), "--fault", "serial-corrupt", "--bridge", "can"]) == 2
    assert "serial-corrupt@1" in caplog.text and "serial bridge" in caplog.text
    assert main(["hil", str(world), "--fault", "nonsense"]) == 2
    assert "--fault 'nonsense': unknown kind 'nonsense'" in caplog.text


def test_every_kind_is_in_the_help_and_in_docs_faults_md(capsys):
    import pathlib

    from smartbsp.cli import main

    with pytest.raises(SystemExit):
        main(["hil", "--help"])
    text = capsys.readouterr().out
    doc = (pathlib.Path(__file__).parents[2] / "docs" / "faults.md").read_text()
    for kind in KINDS:
        assert kind in text and f"`{kind}`" in doc
    assert math.isfinite(MARGIN_S)
