"""Run logs: an MCAP file of a run that Foxglove opens, and that `smartbsp replay` plans again from.

The API the run loops use (`smartbsp drive`, `hil`, `twin run`, the ROS node)::

    log = RunLog(path, run={"command": "drive", ...}, vehicle=JETRACER, lidar_offset_m=(0.06, 0.0))
    planner = log.watch(planner)   # a stand-in planner: logs every plan() call, inputs and decision
    nav = Navigator(planner, ...)
    every control tick, after nav.update(pose, dt, points, scan_pose) returned cmd:
        log.tick(pose, cmd, nav, points, scan_pose, status={"bridge": dict(bridge.counters), ...})
    log.close(result)              # or `with RunLog(...) as log:`; also on an error: what is there stays

`pose` is the body's (x, y, yaw) in the odometry frame, `points` the new scan in the body frame
(None on ticks without one), `status` any JSON-able dict of counters, logged once a second.
`clock_ns` (default: the monotonic clock, started at the wall-clock time of opening) stamps every
message; the twin passes its simulated time. Messages go into chunks that are closed, written and
flushed at least every `flush_interval_s` of wall time, so a killed process loses at most that much
(a power cut may also lose what the operating system had not yet written out). The file is written
in place, not through a temporary file: a half-written log of a crash is what it is for.

Topics, schemas and frames are in docs/logs.md. Everything a planning decision depends on is
logged (the planner's configuration and models in the metadata, and per cycle the exact float64
points and goal the planner got, in the planning frame), so `deploy.replay` reproduces it.
"""
import base64
import dataclasses
import json
import logging
import math
import os
import struct
import time
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from smartbsp.frames import finite_rows
from smartbsp.grid import RINGS, SECTORS
from smartbsp.vehicle import JETRACER

from . import foxglove_schemas as fx

log = logging.getLogger(__name__)

LOG_NAME = "run.mcap"  # a run folder's log, beside result.json
ODOM, BASE_LINK, LIDAR = "odom", "base_link", "lidar"
META_RUN, META_PLANNER, META_RESULT = "smartbsp.run", "smartbsp.planner", "smartbsp.result"
PATH_STRIDE = 5  # every 5th of the 101 path samples is drawn

# schemas of our own, for what Foxglove has none
PLANNING_CYCLE = fx.object_schema("smartbsp.PlanningCycle", {
    "timestamp": fx.TIME,
    "cycle": fx.UINT,
    "frame": fx.object_schema(None, {"x": fx.NUMBER, "y": fx.NUMBER, "yaw": fx.NUMBER}),
    "goal": {"type": "array", "items": fx.NUMBER, "minItems": 2, "maxItems": 2},
    "points": {"type": "string", "contentEncoding": "base64"},
    "point_count": fx.UINT,
    "remembered": {"type": "string", "contentEncoding": "base64"},  # earlier scans' points (the memory)
    "ok": fx.BOOLEAN,
    "source": fx.STRING,
    "actor": {"type": "integer"},
    "target_sector": {"type": "integer"},
    "control_points": {"type": "array", "items": {"type": "array", "items": fx.NUMBER}},
    "cost": fx.object_schema(None, {k: fx.NUMBER for k in ("dist", "curv", "obs", "total")}),
    "safety_stop": fx.BOOLEAN,
    "grid": {"type": "array", "items": {"type": "array", "items": fx.NUMBER}},
    "candidates": {"type": "array", "items": fx.object_schema(None, {
        "target_sector": fx.UINT, "path_index": fx.UINT, "collides": fx.BOOLEAN,
        "dist": fx.NUMBER, "curv": fx.NUMBER, "total": fx.NUMBER})},
    "latency_ms": fx.NUMBER,
}, description="One planning cycle: the planner's exact inputs (planning frame: the LiDAR's position, the "
               "body's axes; points are little-endian float64 x, y pairs) and its decision")
COMMAND = fx.object_schema("smartbsp.Command", {
    "timestamp": fx.TIME, "speed": fx.NUMBER, "steer": fx.NUMBER, "stop_reason": fx.STRING,
    "replanned": fx.BOOLEAN, "recovering": fx.BOOLEAN, "searching": fx.BOOLEAN,
}, description="The navigator's command of one control tick (steer: rad, or rad/s for a yaw-rate robot)")
STATUS = fx.object_schema("smartbsp.Status", {"timestamp": fx.TIME, "counters": {"type": "object"}},
                    description="Counters of the planner, the navigator and the caller (bridge, LiDAR), once a second")

TOPICS = {  # topic -> schema
    "/tf": fx.FRAME_TRANSFORMS,
    "/scene": fx.SCENE_UPDATE,  # the car (base_link), the goal and, from the twin, the obstacles
    "/scan": fx.POINT_CLOUD,  # every scan the navigator got, whole, placed where it was taken
    "/planner/cycle": PLANNING_CYCLE,
    "/planner/path": fx.POSES_IN_FRAME,  # the chosen path, odometry frame
    "/planner/scene": fx.SCENE_UPDATE,  # the polar grid (occupied cells filled) and the candidate paths
    "/cmd": COMMAND,
    "/status": STATUS,
}
SCHEMAS = {s["title"]: s for s in TOPICS.values()}


def _default_clock() -> Callable[[], int]:
    wall0, mono0 = time.time_ns(), time.monotonic_ns()
    return lambda: wall0 + time.monotonic_ns() - mono0


def encode_points(points: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(points, dtype="<f8").tobytes()).decode("ascii")


def decode_points(text: str) -> np.ndarray:
    return np.frombuffer(base64.b64decode(text), dtype="<f8").reshape(-1, 2).astype(np.float64)


def planner_config_dict(config) -> Dict[str, Any]:
    return dataclasses.asdict(config)


def planner_config_from_dict(data: Dict[str, Any]):
    """The PlannerConfig of `planner_config_dict` (nested dataclasses rebuilt from their defaults' types)."""
    from .planner import PlannerConfig

    kwargs = {}
    for f in dataclasses.fields(PlannerConfig):
        if f.name not in data:
            continue  # logged by an older version: the default
        default = f.default if f.default is not dataclasses.MISSING else None
        value = data[f.name]
        kwargs[f.name] = type(default)(**value) if dataclasses.is_dataclass(default) and value is not None else value
    return PlannerConfig(**kwargs)


class _WatchedPlanner:
    """The planner, unchanged, with each plan() call kept for the log's next tick."""

    def __init__(self, planner, runlog: "RunLog"):
        self._planner = planner
        self._runlog = runlog

    def __getattr__(self, name):  # stats, config, paths, actors ...: the planner's own
        if name.startswith("__") or name in ("_planner", "_runlog"):
            raise AttributeError(name)
        return getattr(self._planner, name)

    def plan(self, points_body, goal_body, remembered=None):
        points = np.array(points_body, dtype=np.float64).reshape(-1, 2)  # a copy: what the planner got
        goal = (float(goal_body[0]), float(goal_body[1]))
        old = np.empty((0, 2)) if remembered is None else np.array(remembered, dtype=np.float64).reshape(-1, 2)
        t0 = time.perf_counter()
        plan = self._planner.plan(points, goal, old) if len(old) else self._planner.plan(points, goal)
        self._runlog._pending.append((points, goal, old, plan, time.perf_counter() - t0))
        return plan


class RunLog:
    """One run's MCAP log (see the module docstring for the calls a loop makes)."""

    def __init__(self, path, run: Optional[Dict[str, Any]] = None, vehicle=JETRACER,
                 lidar_offset_m: Sequence[float] = (0.0, 0.0), clock_ns: Optional[Callable[[], int]] = None,
                 flush_interval_s: float = 1.0):
        from mcap.writer import CompressionType, Writer

        self.path = os.fspath(path)
        folder = os.path.dirname(os.path.abspath(self.path))
        os.makedirs(folder, exist_ok=True)
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="smartbsp")
        self._clock = clock_ns or _default_clock()
        self._flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self._last_ns = 0
        self._channels: Dict[str, int] = {}
        schema_ids = {name: self._writer.register_schema(name, "jsonschema", json.dumps(s).encode("utf-8"))
                      for name, s in SCHEMAS.items()}
        for topic, schema in TOPICS.items():
            self._channels[topic] = self._writer.register_channel(topic, "json", schema_ids[schema["title"]])
        self._vehicle = vehicle
        self._lidar_offset = (float(lidar_offset_m[0]), float(lidar_offset_m[1]))
        self._pending: List[Tuple[np.ndarray, Tuple[float, float], np.ndarray, Any, float]] = []
        self._planner = None
        self._cycles = 0
        self._goal: Optional[Tuple[float, float]] = None
        self._obstacles: List[Dict[str, Any]] = []
        self._status: Dict[str, Any] = {}
        self._scene_due = True
        self.messages = 0
        self._writer.add_metadata(META_RUN, {"json": json.dumps(dict(run or {}, frames={
            "odom": ODOM, "base_link": BASE_LINK, "lidar": LIDAR, "lidar_offset_m": list(self._lidar_offset)}))})
        self._writer.flush()  # the header, schemas and run metadata are on disk before the first tick

    # -- the calls a run loop makes ----------------------------------------------------------------
    def watch(self, planner):
        """A stand-in for `planner` whose plan() calls go into the log; logs the planner's configuration."""
        from .planner import SOURCES

        self._planner = planner
        actors = getattr(planner, "actors", None)
        models = None
        if actors is not None:
            models = {"folder": os.fspath(actors.folder),
                      "sha256": [a.get("sha256") for a in sorted(actors.manifest.get("actors", []),
                                                                 key=lambda a: a.get("target_sector", 0))]}
        self._writer.add_metadata(META_PLANNER, {"json": json.dumps({
            "planner": "smartbsp" if actors is not None else "exact", "models": models,
            "config": planner_config_dict(planner.config), "sources": list(SOURCES)})})
        return _WatchedPlanner(planner, self)

    def obstacles(self, outlines: Sequence[np.ndarray]) -> None:
        """Obstacle outlines ([K, 2] closed polygons, odometry frame) to draw in /scene: the twin's world."""
        grey = fx.color(0.55, 0.55, 0.6)
        self._obstacles = [fx.line(np.vstack([o, o[:1]]), grey, 0.03) for o in outlines if len(o)]
        self._scene_due = True

    def tick(self, pose: Sequence[float], cmd, nav, points_body: Optional[np.ndarray] = None,
             scan_pose: Optional[Sequence[float]] = None, status: Optional[Dict[str, Any]] = None) -> None:
        """One control tick: the pose, a new scan if any, the planning cycle it led to, the command."""
        started = time.monotonic()  # a second between flushes counts from tick start to tick start
        now = self._now()
        x, y, yaw = (float(v) for v in pose[:3])
        if self._goal is None:
            self._goal = (float(nav.goal[0]), float(nav.goal[1]))
            self._scene_due = True
        self._write("/tf", now, {"transforms": [self._transform(now, ODOM, BASE_LINK, x, y, yaw)]})
        taken = (x, y, yaw) if scan_pose is None else tuple(float(v) for v in scan_pose[:3])
        if points_body is not None:
            self._write("/scan", now, _cloud(now, np.asarray(points_body, dtype=np.float64).reshape(-1, 2), taken))
        for points, goal, remembered, plan, latency in self._pending:
            self._cycle(now, nav.planning_pose(taken), points, goal, remembered, plan, latency, nav)
        self._pending.clear()
        self._write("/cmd", now, {"timestamp": fx.time_of(now), "speed": float(cmd.speed), "steer": float(cmd.steer),
                                  "stop_reason": cmd.stop_reason or "", "replanned": bool(cmd.replanned),
                                  "recovering": bool(getattr(cmd, "recovering", False)),
                                  "searching": bool(getattr(cmd, "searching", False))})
        self._status = dict(status or {}, replans=int(nav.replans), recoveries=int(getattr(nav, "recoveries", 0)),
                            searches=int(getattr(nav, "searches", 0)))
        if self._scene_due:
            self._scene(now)
        if started - self._last_flush >= self._flush_interval_s:
            self._write_status(now)
            self._scene(now)  # again every second, so that a viewer that seeks still finds the car
            self.flush(started)

    def flush(self, started: Optional[float] = None) -> None:
        """Close the chunk in progress and write it out (the loop's ticks do this every second)."""
        self._writer.flush()
        self._last_flush = time.monotonic() if started is None else started

    def close(self, result: Optional[Dict[str, Any]] = None) -> None:
        """Write the last status, `result` (result.json's dict) as metadata, the summary, and close."""
        if self._file.closed:
            return
        try:
            now = self._now()
            if self._status:
                self._write_status(now)
            if result is not None:
                self._writer.add_metadata(META_RESULT, {"json": json.dumps(result)})
            self._writer.finish()
        finally:
            self._file.close()
        log.info("run log: %s (%d messages, %d planning cycles)", self.path, self.messages, self._cycles)

    def __enter__(self) -> "RunLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the messages ------------------------------------------------------------------------------
    def _now(self) -> int:
        self._last_ns = max(self._last_ns, int(self._clock()))  # log times never go back
        return self._last_ns

    def _write(self, topic: str, now: int, message: Dict[str, Any], sequence: int = 0) -> None:
        data = json.dumps(message, separators=(",", ":"), allow_nan=False).encode("utf-8")
        self._writer.add_message(self._channels[topic], log_time=now, data=data, publish_time=now, sequence=sequence)
        self.messages += 1

    @staticmethod
    def _transform(now, parent, child, x, y, yaw) -> Dict[str, Any]:
        return {"timestamp": fx.time_of(now), "parent_frame_id": parent, "child_frame_id": child,
                "translation": {"x": x, "y": y, "z": 0.0}, "rotation": fx.yaw_quaternion(yaw)}

    def _write_status(self, now: int) -> None:
        counters = dict(self._status)
        if self._planner is not None:
            stats = self._planner.stats
            counters.update(cycles=stats.cycles, safety_stops=stats.safety_stops, fallbacks=stats.fallbacks,
                            sources=dict(stats.by_source))
        self._write("/status", now, {"timestamp": fx.time_of(now), "counters": counters})

    def _scene(self, now: int) -> None:
        v = self._vehicle
        car = fx.scene_entity(now, BASE_LINK, "car", frame_locked=True, cubes=[{
            "pose": fx.pose2d(v.body_center_x_m, 0.0, 0.0, 0.05),
            "size": {"x": v.length_m, "y": v.width_m, "z": 0.1}, "color": fx.color(0.2, 0.4, 0.9, 0.8)}])
        entities = [car]
        if self._goal is not None:
            entities.append(fx.scene_entity(now, ODOM, "goal", cylinders=[{
                "pose": fx.pose2d(self._goal[0], self._goal[1], 0.0, 0.05), "size": {"x": 0.2, "y": 0.2, "z": 0.1},
                "bottom_scale": 1.0, "top_scale": 1.0, "color": fx.color(0.1, 0.8, 0.2, 0.9)}]))
        if self._obstacles:
            entities.append(fx.scene_entity(now, ODOM, "obstacles", lines=self._obstacles))
        self._write("/scene", now, {"deletions": [], "entities": entities})
        # the LiDAR's mount does not move: with the scene, once a second, not with every tick's pose
        self._write("/tf", now, {"transforms": [
            self._transform(now, BASE_LINK, LIDAR, self._lidar_offset[0], self._lidar_offset[1], 0.0)]})
        self._scene_due = False

    def _cycle(self, now, frame, points, goal, remembered, plan, latency_s, nav) -> None:
        planner = self._planner
        candidates = _candidates(planner, plan)
        self._write("/planner/cycle", now, {
            "timestamp": fx.time_of(now), "cycle": self._cycles,
            "frame": {"x": frame[0], "y": frame[1], "yaw": frame[2]},
            "goal": list(goal), "points": encode_points(points), "point_count": len(points),
            "remembered": encode_points(remembered),
            "ok": bool(plan.ok), "source": plan.source, "actor": int(plan.nearest_actor),
            "target_sector": int(plan.chosen_actor),
            "control_points": np.asarray(plan.control_points, dtype=np.float64).tolist(),
            "cost": {k: float(plan.cost[k]) for k in ("dist", "curv", "obs", "total")},
            "safety_stop": bool(plan.safety_stop), "grid": np.asarray(plan.grid, dtype=np.float64).tolist(),
            "candidates": candidates, "latency_ms": 1000.0 * latency_s}, sequence=self._cycles)
        pose = fx.pose2d(*frame)
        if nav.path_world is not None and plan is nav.plan:
            self._write("/planner/path", now, _poses(now, nav.path_world[::PATH_STRIDE]))
        ok, bad, chosen = fx.color(0.6, 0.6, 0.6, 0.8), fx.color(0.9, 0.2, 0.2, 0.8), fx.color(0.1, 0.8, 0.2)
        lines = [fx.line(planner.paths.points[c["path_index"]][::PATH_STRIDE], bad if c["collides"] else ok, 0.015,
                         pose=pose) for c in candidates]
        lines.append(fx.line(np.asarray(plan.path)[::PATH_STRIDE], chosen if plan.ok else bad, 0.03, pose=pose))
        self._write("/planner/scene", now, {"deletions": [], "entities": [
            _grid_entity(now, pose, np.asarray(plan.grid), planner.config.spec),
            fx.scene_entity(now, ODOM, "paths", lines=lines)]})
        self._cycles += 1


def _candidates(planner, plan) -> List[Dict[str, Any]]:
    """The actors' argmax paths of a cycle in which the actors ran, each with its cost toward its own
    target (the collision term from the grid's cells; the planner also checks the near field)."""
    from smartbsp.paths import choice_index, probs_to_choices

    actors = getattr(planner, "actors", None)
    if actors is None or plan.source not in ("actor", "fallback_target", "exact_fallback"):
        return []
    index = choice_index(probs_to_choices(actors.probs(np.asarray(plan.grid, dtype=np.float32)[None])[0]))
    occupied = np.asarray(plan.grid).reshape(SECTORS * RINGS) < 0.5
    collides = (planner.paths.footprint[index] & occupied).any(axis=1)
    w = planner.config.weights
    out = []
    for k, (i, c) in enumerate(zip(index, collides)):
        dist, curv = float(planner.paths.dist_cost[k, i]), float(planner.paths.curv_cost[i])
        out.append({"target_sector": k, "path_index": int(i), "collides": bool(c), "dist": dist, "curv": curv,
                    "total": w.dist * dist + w.curv * curv + w.obs * float(c)})
    return out


def _cloud(now: int, points: np.ndarray, taken: Sequence[float]) -> Dict[str, Any]:
    finite = finite_rows(points).astype("<f4")
    return {"timestamp": fx.time_of(now), "frame_id": ODOM, "pose": fx.pose2d(*taken), "point_stride": 8,
            "fields": [{"name": "x", "offset": 0, "type": fx.FLOAT32}, {"name": "y", "offset": 4, "type": fx.FLOAT32}],
            "data": base64.b64encode(finite.tobytes()).decode("ascii")}


def _poses(now: int, path: np.ndarray) -> Dict[str, Any]:
    step = np.diff(path, axis=0)
    heading = np.arctan2(step[:, 1], step[:, 0])
    heading = np.append(heading, heading[-1:]) if len(heading) else np.zeros(len(path))
    return {"timestamp": fx.time_of(now), "frame_id": ODOM,
            "poses": [fx.pose2d(round(float(x), 4), round(float(y), 4), float(h)) for (x, y), h in zip(path, heading)]}


def _grid_entity(now: int, pose, grid: np.ndarray, spec) -> Dict[str, Any]:
    """The polar grid in the planning frame: cell borders, occupied cells filled red."""
    edges_r, edges_a = spec.ring_edges, spec.sector_edges_rad
    arc = np.linspace(edges_a[0], edges_a[-1], 4 * SECTORS + 1)
    segments = []
    for r in edges_r:
        pts = np.stack([r * np.cos(arc), r * np.sin(arc)], axis=1)
        segments.extend(p for pair in zip(pts[:-1], pts[1:]) for p in pair)
    for a in edges_a:
        segments.extend([(edges_r[0] * math.cos(a), edges_r[0] * math.sin(a)),
                         (edges_r[-1] * math.cos(a), edges_r[-1] * math.sin(a))])
    triangles = []
    for row, col in zip(*np.nonzero(grid < 0.5)):
        a0, a1, r0, r1 = edges_a[row + 1], edges_a[row], edges_r[col], edges_r[col + 1]
        corners = [(r * math.cos(a), r * math.sin(a)) for r, a in ((r0, a0), (r1, a0), (r1, a1), (r0, a1))]
        triangles.extend(corners[i] for i in (0, 1, 2, 0, 2, 3))
    red = fx.color(0.9, 0.2, 0.2, 0.5)
    prims = {"lines": [fx.line(segments, fx.color(0.8, 0.8, 0.8, 0.6), 0.01, fx.LINE_LIST, pose)]}
    if triangles:
        prims["triangles"] = [{"pose": pose, "points": [{"x": round(px, 4), "y": round(py, 4), "z": 0.0}
                                                         for px, py in triangles],
                               "color": red, "colors": [], "indices": []}]
    return fx.scene_entity(now, ODOM, "grid", **prims)


# -- reading ---------------------------------------------------------------------------------------

class LogMessage:
    __slots__ = ("topic", "schema", "log_time", "sequence", "data")

    def __init__(self, topic: str, schema: str, log_time: int, sequence: int, data: Dict[str, Any]):
        self.topic, self.schema, self.log_time, self.sequence, self.data = topic, schema, log_time, sequence, data


class LogContents:
    """What `read_log` found: messages in file order, metadata by name, and whether the file ended cleanly."""

    def __init__(self, path: str):
        self.path = path
        self.messages: List[LogMessage] = []
        self.metadata: Dict[str, Any] = {}
        self.schemas: Dict[str, Dict[str, Any]] = {}
        self.complete = False  # False: cut short (a crash), read up to the last whole chunk

    def topic(self, name: str) -> List[LogMessage]:
        return [m for m in self.messages if m.topic == name]


def read_log(path) -> LogContents:
    """Every message of a run log, decoded; a log cut short by a crash is read up to where it ends.
    Raises InputError naming the file when it is not an MCAP file or a message is not JSON."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, DataEnd, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    from smartbsp.errors import InputError

    path = os.fspath(path)
    out = LogContents(path)
    schemas: Dict[int, Schema] = {}
    channels: Dict[int, Channel] = {}
    try:
        with open(path, "rb") as f:
            try:
                for record in StreamReader(f, skip_magic=False).records:
                    if isinstance(record, Schema):
                        schemas[record.id] = record
                        out.schemas[record.name] = json.loads(record.data)
                    elif isinstance(record, Channel):
                        channels[record.id] = record
                    elif isinstance(record, Metadata):
                        out.metadata[record.name] = json.loads(record.metadata["json"])
                    elif isinstance(record, Message):
                        channel = channels[record.channel_id]
                        out.messages.append(LogMessage(channel.topic, schemas[channel.schema_id].name, record.log_time,
                                                       record.sequence, json.loads(record.data)))
                    elif isinstance(record, (DataEnd, Footer)):
                        out.complete = True
            except (McapError, struct.error) as exc:  # the reader unpacks a record cut short with struct
                if not out.messages and not out.metadata:
                    raise InputError(f"{path}: not a readable MCAP run log ({exc})") from None
                log.warning("%s ends early (%s): read %d messages, up to the last whole chunk", path, exc,
                            len(out.messages))
    except OSError as exc:
        raise InputError(f"{path}: cannot read the run log ({exc.strerror or exc})") from None
    except InputError:  # an InputError is a ValueError: not to be wrapped again below
        raise
    except (ValueError, KeyError) as exc:
        raise InputError(f"{path}: not a SmartBSP run log ({exc!r})") from None
    return out



# -- the command line ------------------------------------------------------------------------------

def add_log_arguments(parser) -> None:
    """`--log FILE` / `--no-log` for a command that runs the car (drive, hil, twin run)."""
    group = parser.add_mutually_exclusive_group()
    from smartbsp.validate import OUT_FILE

    group.add_argument("--log", metavar="FILE", type=OUT_FILE,
                       help=f"MCAP run log to write (default: {LOG_NAME} in the output folder; docs/logs.md)")
    group.add_argument("--no-log", action="store_true", help="write no run log")


def log_path_for(args, out_dir: Optional[str]) -> Optional[str]:
    """The log file the arguments ask for: --log, else run.mcap in `out_dir`; None with --no-log."""
    if args.no_log:
        return None
    if args.log:
        return args.log
    return os.path.join(out_dir, LOG_NAME) if out_dir is not None else None
