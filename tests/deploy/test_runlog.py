"""Run logs (deploy/runlog.py): the drive loop's MCAP log (a kinematic car and an analytic LiDAR on a
fake clock) read back with the mcap library's own reader, its messages checked against their JSON
schemas and the schemas against Foxglove's published definitions (the required fields below are
written from those definitions), and a writer killed with SIGKILL mid-run leaves a log that reads
up to its last second."""
import argparse
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys

import numpy as np
import pytest
from test_drive import ANGLES, GOAL, OBSTACLE, OFFSET, ray_circle  # the post and the analytic LiDAR

from deploy.actors import DEFAULT_MODELS, load_actors
from deploy.bridge import BridgeDisconnectedError
from deploy.bridge.base import Odometry
from deploy.drive import DriveConfig, drive
from deploy.lidar.scan import make_scan
from deploy.navigator import NavigatorConfig
from deploy.planner import Planner
from deploy.runlog import LOG_NAME, RunLog, add_log_arguments, decode_points, log_path_for, read_log
from deploy.stack import build_tracker
from smartbsp.errors import InputError
from smartbsp.grid import GridSpec
from smartbsp.vehicle import JETRACER

jsonschema = pytest.importorskip("jsonschema")
mcap_reader = pytest.importorskip("mcap.reader")

FOXGLOVE_TOPICS = {"/tf": "foxglove.FrameTransforms", "/scan": "foxglove.PointCloud", "/scene": "foxglove.SceneUpdate",
                   "/planner/path": "foxglove.PosesInFrame", "/planner/scene": "foxglove.SceneUpdate"}
OWN_TOPICS = {"/planner/cycle": "smartbsp.PlanningCycle", "/cmd": "smartbsp.Command", "/status": "smartbsp.Status"}
FRAMES = {"odom", "base_link", "lidar"}


class Recorder:
    """The planner, with a copy of every input it got (to compare with what the log holds)."""

    def __init__(self, planner):
        self.planner, self.inputs = planner, []

    def __getattr__(self, name):
        return getattr(self.__dict__["planner"], name)

    def plan(self, points, goal, remembered=None):
        old = np.empty((0, 2)) if remembered is None else np.array(remembered, dtype=np.float64)
        self.inputs.append((np.array(points, dtype=np.float64), (float(goal[0]), float(goal[1])), old))
        return self.planner.plan(points, goal, remembered)


@pytest.fixture(scope="module")
def actors():
    return load_actors(DEFAULT_MODELS, GridSpec())


def frame_ids(message):
    """Every frame id a message names."""
    if isinstance(message, dict):
        for key, value in message.items():
            if key in ("frame_id", "parent_frame_id", "child_frame_id"):
                yield value
            else:
                yield from frame_ids(value)
    elif isinstance(message, list):
        for item in message:
            yield from frame_ids(item)


class FakeCar:
    """The motor bridge of a kinematic bicycle on a fake clock: commands steer it, `advance` moves it."""

    name = "fake car"

    def __init__(self):
        self.t, self.x, self.y, self.yaw, self.speed, self.steer = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        self.counters = {"commands": 0}

    def wait_ready(self, timeout):
        pass

    def check(self):
        if 1.0 <= self.t < 1.3:  # the motor link is down for 0.3 s
            raise BridgeDisconnectedError("fake car: link down")

    @property
    def odometry(self):
        return Odometry(self.x, self.y, self.yaw, self.speed, 0.0, self.t)

    def send_command(self, speed, steer):
        self.speed, self.steer = speed, steer
        self.counters["commands"] += 1

    def stop(self):
        self.speed = self.steer = 0.0

    def advance(self, seconds):
        for _ in range(max(1, int(round(seconds / 0.002)))):
            dt = seconds / max(1, int(round(seconds / 0.002)))
            self.x += self.speed * math.cos(self.yaw) * dt
            self.y += self.speed * math.sin(self.yaw) * dt
            self.yaw += self.speed / JETRACER.wheelbase_m * math.tan(self.steer) * dt
        self.t += seconds


class FakeScans:
    """A 360-beam scan of the post every 0.1 s (body frame's axes, centred on the LiDAR)."""

    name = "fake lidar"
    error = None

    def __init__(self, car):
        self.car, self.last = car, None

    @property
    def latest_scan(self):
        stamp = math.floor(self.car.t / 0.1 + 1e-9) * 0.1
        if self.last is None or self.last.timestamp != stamp:
            c = self.car
            origin = (c.x + math.cos(c.yaw) * OFFSET[0], c.y + math.sin(c.yaw) * OFFSET[0])
            ranges = ray_circle(origin, ANGLES + c.yaw, OBSTACLE)
            self.last = make_scan(ANGLES, np.where(np.isfinite(ranges), ranges, np.nan), timestamp=stamp,
                                  counters={"scans": int(round(stamp / 0.1))})
        return self.last


def test_the_drive_loops_log_reads_back_with_foxglove_schemas(actors, tmp_path):
    car = FakeCar()
    planner = Recorder(Planner(actors))
    path = tmp_path / LOG_NAME
    with RunLog(path, run={"command": "drive"}, vehicle=JETRACER, lidar_offset_m=OFFSET,
                clock_ns=lambda: int(round(car.t * 1e9))) as runlog:
        result = drive(car, FakeScans(car), planner, build_tracker("pure_pursuit", JETRACER, 0.3), GOAL,
                       DriveConfig(time_limit_s=20.0, lidar_offset_m=OFFSET),
                       NavigatorConfig(goal_tolerance_m=0.15, planning_origin_m=OFFSET),
                       clock=lambda: car.t, sleep=car.advance, runlog=runlog)
        runlog.close(dataclasses.asdict(result))  # as `smartbsp drive` does
    assert result.outcome == "reached" and result.replans == len(planner.inputs) >= 5
    assert result.link_outage_ticks == 15  # 0.3 s at 50 Hz

    with open(path, "rb") as f:
        reader = mcap_reader.make_reader(f)
        summary = reader.get_summary()
        assert summary is not None  # a cleanly closed log has its summary and index
        topics = {c.topic: (c.message_encoding, summary.schemas[c.schema_id]) for c in summary.channels.values()}
        assert {t: s.name for t, (_, s) in topics.items()} == {**FOXGLOVE_TOPICS, **OWN_TOPICS}
        assert {enc for enc, _ in topics.values()} == {"json"}
        assert {s.encoding for _, s in topics.values()} == {"jsonschema"}
        validators = {t: jsonschema.Draft202012Validator(json.loads(s.data)) for t, (_, s) in topics.items()}
        counts = {t: 0 for t in topics}
        times, cycles, names = [], [], set()
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert schema.name == {**FOXGLOVE_TOPICS, **OWN_TOPICS}[channel.topic]
            data = json.loads(message.data)
            validators[channel.topic].validate(data)
            counts[channel.topic] += 1
            times.append(message.log_time)
            names.update(frame_ids(data))
            if channel.topic == "/planner/cycle":
                cycles.append(data)
    stats = summary.statistics.channel_message_counts
    assert {summary.channels[i].topic: n for i, n in stats.items()} == counts
    assert all(a <= b for a, b in zip(times, times[1:]))  # in file order, never back in time
    assert names == FRAMES
    # one pose and one command per control tick (and the LiDAR's mount with each scene), a cycle per
    # replan, a scan at least per replan
    assert counts["/tf"] == counts["/cmd"] + counts["/scene"] and counts["/cmd"] > counts["/scan"]
    assert counts["/scan"] >= counts["/planner/cycle"] == result.replans
    assert counts["/planner/path"] == counts["/planner/scene"] == result.replans and counts["/status"] >= 1
    # the planner's exact inputs, bit for bit, and its decisions
    for (points, goal, remembered), logged in zip(planner.inputs, cycles):
        assert np.array_equal(decode_points(logged["points"]), points)
        assert np.array_equal(decode_points(logged["remembered"]), remembered)
        assert tuple(logged["goal"]) == goal
    assert any(len(old) for _, _, old in planner.inputs)  # the memory was in use, and logged
    assert [c["cycle"] for c in cycles] == list(range(result.replans))
    assert {c["source"] for c in cycles} <= {"direct", "actor", "fallback_target", "exact_fallback", "blocked"}
    assert any(c["candidates"] for c in cycles)  # the actors ran: their five paths are drawn
    assert any(c["source"] in ("actor", "fallback_target") for c in cycles)
    for c in cycles:
        if c["source"] in ("actor", "fallback_target"):  # an actor's path was taken: its candidate, free
            taken = c["candidates"][c["target_sector"]]
            assert not taken["collides"] and taken["total"] == pytest.approx(c["cost"]["total"], abs=1e-9)
    contents = read_log(path)
    stops = [m.data["stop_reason"] for m in contents.topic("/cmd")]
    assert stops.count("link_down") == result.link_outage_ticks  # each tick with the link down, logged
    assert contents.complete and contents.metadata["smartbsp.planner"]["planner"] == "smartbsp"
    assert contents.metadata["smartbsp.result"]["replans"] == result.replans
    assert contents.metadata["smartbsp.run"]["frames"]["lidar_offset_m"] == list(OFFSET)
    last = contents.topic("/status")[-1].data["counters"]
    assert last["replans"] == result.replans and last["bridge"]["commands"] > 0
    assert last["link_outage_ticks"] == result.link_outage_ticks


# Written from Foxglove's published schema definitions: each schema's required fields, and the
# enum values the logs use.
PUBLISHED_REQUIRED = {
    "foxglove.FrameTransforms": ["transforms"],
    "foxglove.FrameTransform": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
    "foxglove.PointCloud": ["timestamp", "frame_id", "pose", "point_stride", "fields", "data"],
    "foxglove.PackedElementField": ["name", "offset", "type"],
    "foxglove.PosesInFrame": ["timestamp", "frame_id", "poses"],
    "foxglove.Pose": ["position", "orientation"],
    "foxglove.Quaternion": ["x", "y", "z", "w"],
    "foxglove.SceneUpdate": ["deletions", "entities"],
    "foxglove.SceneEntity": ["timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata", "arrows",
                             "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"],
    "foxglove.LinePrimitive": ["type", "pose", "thickness", "scale_invariant", "points", "color", "colors", "indices"],
    "foxglove.TriangleListPrimitive": ["pose", "points", "color", "colors", "indices"],
    "foxglove.CubePrimitive": ["pose", "size", "color"],
    "foxglove.CylinderPrimitive": ["pose", "size", "bottom_scale", "top_scale", "color"],
    "foxglove.ModelPrimitive": ["pose", "scale", "color", "override_color", "url", "media_type", "data"],
}


def titled(schema, found=None):
    """Every sub-schema with a title, by title."""
    found = {} if found is None else found
    if isinstance(schema, dict):
        if "title" in schema:
            found.setdefault(schema["title"], schema)
        for value in schema.values():
            titled(value, found)
    elif isinstance(schema, list):
        for value in schema:
            titled(value, found)
    return found


def test_schemas_follow_foxglove_published_definitions():
    from deploy.runlog import SCHEMAS

    found = {}
    for schema in SCHEMAS.values():
        titled(schema, found)
    for title, required in PUBLISHED_REQUIRED.items():
        assert sorted(found[title]["required"]) == sorted(required), title
    numeric = {o["title"]: o["const"] for o in found["foxglove.NumericType"]["oneOf"]}
    assert (numeric["FLOAT32"], numeric["FLOAT64"], numeric["UNKNOWN"]) == (7, 8, 0)
    lines = {o["title"]: o["const"] for o in found["foxglove.LineType"]["oneOf"]}
    assert lines == {"LINE_STRIP": 0, "LINE_LOOP": 1, "LINE_LIST": 2}
    assert found["time"]["properties"]["nsec"]["maximum"] == 999_999_999


WRITER = r"""
import sys, time
from types import SimpleNamespace
from deploy.runlog import RunLog
log = RunLog(sys.argv[1], run={"command": "test"})
nav = SimpleNamespace(goal=(3.0, 0.0), replans=0, recoveries=0, planning_pose=lambda p: p)
cmd = SimpleNamespace(speed=0.3, steer=0.0, stop_reason=None, replanned=False)
for tick in range(100000):
    log.tick((0.01 * tick, 0.0, 0.0), cmd, nav, status={"tick": tick})
    print(log._last_ns, flush=True)  # this tick's log time, once it is written
    time.sleep(0.02)
"""


def test_a_killed_writer_loses_at_most_the_last_second(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True,
                            env=dict(os.environ))
    try:
        stamps = []
        for line in proc.stdout:
            stamps.append(int(line))
            if len(stamps) >= 150:  # about 3 s of 50 Hz ticks
                break
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    contents = read_log(path)
    assert not contents.complete  # no summary, no footer: it was cut off
    tf = [m for m in contents.topic("/tf") if m.data["transforms"][0]["child_frame_id"] == "base_link"]
    assert len(tf) >= 100 and contents.metadata["smartbsp.run"]["command"] == "test"
    # everything up to a second before the last tick the writer reported is in the file (the 10 ms:
    # a tick reads its log time just after the clock that spaces the flushes)
    assert tf[-1].log_time >= stamps[-1] - 1_010_000_000
    ticks = [m.data["transforms"][0]["translation"]["x"] for m in tf]
    assert np.allclose(np.diff(ticks), 0.01)  # whole, in order, none missing before the cut
    assert contents.topic("/status")  # the once-a-second status made it too


def test_a_file_that_is_not_a_run_log_is_an_input_error_naming_it(tmp_path):
    bad = tmp_path / "notes.mcap"
    bad.write_text("not an mcap file\n")
    with pytest.raises(InputError, match="notes.mcap"):
        read_log(bad)
    with pytest.raises(InputError, match="missing.mcap"):
        read_log(tmp_path / "missing.mcap")


def test_log_flags_default_into_the_run_folder():
    parser = argparse.ArgumentParser()
    add_log_arguments(parser)
    assert log_path_for(parser.parse_args([]), "runs/x") == os.path.join("runs/x", LOG_NAME)
    assert log_path_for(parser.parse_args(["--log", "a.mcap"]), "runs/x") == "a.mcap"
    assert log_path_for(parser.parse_args(["--no-log"]), "runs/x") is None
    with pytest.raises(SystemExit):
        parser.parse_args(["--log", "a.mcap", "--no-log"])
