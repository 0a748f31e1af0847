"""Replay a run log: plan again from every logged cycle's inputs and compare with the logged decision.

A run log (deploy/runlog.py) holds, per planning cycle, the exact float64 points, remembered points
and goal the planner got (planning frame) and what it decided, and in its metadata the planner's configuration
and models. `replay` builds a planner from that configuration, with the logged models, other
models, or the exact planner, plans every cycle again and compares, cycle by cycle:

- source: the Algorithm-1 branch (actor, fallback_target, exact_fallback, blocked, ...)
- path: the chosen path (its target sector, or its control points beyond 1e-9 m)
- collision: whether the chosen path collides (the cost's obstacle term)
- cost: the chosen path's total cost (beyond 1e-9 relative)
- grid / safety_stop: the grid binned from the points, the stop zone (differ only when the
  planner's configuration does, never between model sets)

The planner is deterministic for the same inputs, configuration and models, so a replay with the
run's own models differs in no cycle: a difference then means the planner or the log changed.
"""
import logging
import math
import os
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from smartbsp.errors import InputError

from .runlog import META_PLANNER, LogContents, decode_points, planner_config_from_dict, read_log

log = logging.getLogger(__name__)

FIELDS = ("source", "path", "collision", "cost", "grid", "safety_stop")
# a run logged on the car (numpy 1.19) and replayed on a workstation (numpy 2) differs by rounding
# alone (1e-18 m in a direct path's control points): below these, a decision is the same
COST_RTOL = 1e-9
PATH_TOL_M = 1e-9


@dataclass(frozen=True)
class CycleResult:
    cycle: int
    time_s: float  # log time of the cycle, seconds from the log's first message
    differs: Tuple[str, ...]  # the FIELDS in which the replayed decision differs from the logged one
    logged: Dict[str, Any]
    replayed: Dict[str, Any]
    frame: Tuple[float, float, float]  # planning frame in the odometry frame (for the picture)


@dataclass(frozen=True)
class ReplayReport:
    log_path: str
    planner: str  # "smartbsp" or "exact"
    models: Optional[str]
    logged_planner: str
    logged_models: Optional[str]
    cycles: Tuple[CycleResult, ...]
    complete: bool  # the log ended cleanly (False: cut short by a crash, replayed up to where it ends)
    trajectory: np.ndarray  # [T, 3] base_link in the odometry frame, for the picture
    obstacles: Tuple[np.ndarray, ...]  # outlines [K, 2] in the odometry frame (twin runs), for the picture

    @property
    def differing(self) -> List[CycleResult]:
        return [c for c in self.cycles if c.differs]

    def summary(self) -> Dict[str, Any]:
        diff = self.differing
        changes: Dict[str, int] = {}
        for c in diff:
            if "source" in c.differs:
                key = f"{c.logged['source']} -> {c.replayed['source']}"
                changes[key] = changes.get(key, 0) + 1
        deltas = [c.replayed["cost"]["total"] - c.logged["cost"]["total"] for c in self.cycles]
        return {
            "log": self.log_path, "log_complete": self.complete,
            "logged_planner": self.logged_planner, "logged_models": self.logged_models,
            "planner": self.planner, "models": self.models,
            "cycles": len(self.cycles), "differing_cycles": len(diff),
            "by_field": {f: sum(f in c.differs for c in diff) for f in FIELDS},
            "source_changes": dict(sorted(changes.items())),
            "collisions_logged": sum(c.logged["cost"]["obs"] > 0.5 for c in self.cycles),
            "collisions_replayed": sum(c.replayed["cost"]["obs"] > 0.5 for c in self.cycles),
            "mean_cost_delta": round(float(np.mean(deltas)), 6) if deltas else 0.0,
        }

    def to_json(self) -> Dict[str, Any]:
        data = self.summary()
        data["differences"] = [{"cycle": c.cycle, "time_s": round(c.time_s, 3), "fields": list(c.differs),
                                "logged": c.logged, "replayed": c.replayed} for c in self.differing]
        return data


def _decision(source, target_sector, control_points, cost, grid, safety_stop, ok) -> Dict[str, Any]:
    return {"source": source, "target_sector": int(target_sector), "ok": bool(ok), "safety_stop": bool(safety_stop),
            "cost": {k: float(cost[k]) for k in ("dist", "curv", "obs", "total")},
            "control_points": np.asarray(control_points, dtype=np.float64).tolist(),
            "grid": np.asarray(grid, dtype=np.float64).tolist()}


def compare(logged: Dict[str, Any], replayed: Dict[str, Any]) -> Tuple[str, ...]:
    """The FIELDS in which two decisions differ."""
    out = []
    if logged["source"] != replayed["source"]:
        out.append("source")
    a, b = np.asarray(logged["control_points"]), np.asarray(replayed["control_points"])
    if logged["target_sector"] != replayed["target_sector"] or a.shape != b.shape or np.abs(a - b).max() > PATH_TOL_M:
        out.append("path")
    if (logged["cost"]["obs"] > 0.5) != (replayed["cost"]["obs"] > 0.5):
        out.append("collision")
    a, b = logged["cost"]["total"], replayed["cost"]["total"]
    if abs(a - b) > COST_RTOL * max(1.0, abs(a), abs(b)):
        out.append("cost")
    if not np.array_equal(np.asarray(logged["grid"]), np.asarray(replayed["grid"])):
        out.append("grid")
    if logged["safety_stop"] != replayed["safety_stop"]:
        out.append("safety_stop")
    return tuple(out)


def replay_planner(contents: LogContents, models: Optional[str] = None, exact: bool = False, providers=None):
    """(planner, kind, models folder) for replaying `contents`: the logged configuration with `models`,
    the exact planner, or (neither given) what the run used."""
    from .planner import Planner

    meta = contents.metadata.get(META_PLANNER)
    if meta is None:
        raise InputError(f"{contents.path}: no planner metadata ({META_PLANNER}): not a SmartBSP run log, "
                         "or it was cut off before the run started")
    try:
        config = planner_config_from_dict(meta["config"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{contents.path}: {META_PLANNER}.config is not a planner configuration ({exc})") from None
    if exact or (models is None and meta.get("planner") == "exact"):
        return Planner(None, config), "exact", None
    if models is None:
        models = _runs_models(contents, meta.get("models") or {})
    from .actors import load_actors

    return Planner(load_actors(models, config.spec, providers), config), "smartbsp", os.fspath(models)


def _runs_models(contents: LogContents, logged: Dict[str, Any]) -> str:
    """The run's models folder: as logged when it is here, else the shipped folder with the same
    actor files (a log from the car names the car's install)."""
    import json

    from .actors import SHIPPED_MODELS

    folder = logged.get("folder")
    if folder and os.path.isdir(folder):
        return folder
    for shipped in SHIPPED_MODELS:
        try:
            with open(shipped / "manifest.json", encoding="utf-8") as f:
                actors = sorted(json.load(f)["actors"], key=lambda a: a["target_sector"])
        except (OSError, ValueError, KeyError):
            continue
        if [a.get("sha256") for a in actors] == logged.get("sha256"):
            log.info("the run's models %s are not here: the shipped %s has the same actor files", folder, shipped)
            return os.fspath(shipped)
    raise InputError(f"{contents.path}: the run's models folder {folder!r} is not here, nor a shipped one with "
                     "its actor files; give --models DIR or --planner exact")


def replay(path, models: Optional[str] = None, exact: bool = False, providers=None) -> ReplayReport:
    """Plan every logged cycle of the run log at `path` again and compare (see the module docstring)."""
    contents = read_log(path)
    planner, kind, folder = replay_planner(contents, models, exact, providers)
    meta = contents.metadata[META_PLANNER]
    cycles = [m for m in contents.messages if m.topic == "/planner/cycle"]
    t0 = contents.messages[0].log_time if contents.messages else 0
    results = []
    for m in cycles:
        d = m.data
        try:
            points, goal = decode_points(d["points"]), (float(d["goal"][0]), float(d["goal"][1]))
            remembered = decode_points(d.get("remembered", ""))  # absent in logs of older versions
            logged = _decision(d["source"], d["target_sector"], d["control_points"], d["cost"], d["grid"],
                               d["safety_stop"], d["ok"])
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{contents.path}: /planner/cycle {d.get('cycle')} is malformed ({exc!r})") from None
        # in order, with one planner: its temporary target carries over from cycle to cycle as it did
        plan = planner.plan(points, goal, remembered) if len(remembered) else planner.plan(points, goal)
        replayed = _decision(plan.source, plan.chosen_actor, plan.control_points, plan.cost, plan.grid,
                             plan.safety_stop, plan.ok)
        frame = (float(d["frame"]["x"]), float(d["frame"]["y"]), float(d["frame"]["yaw"]))
        results.append(CycleResult(int(d["cycle"]), (m.log_time - t0) * 1e-9, compare(logged, replayed), logged,
                                   replayed, frame))
    return ReplayReport(os.fspath(path), kind, folder, meta.get("planner", "?"),
                        (meta.get("models") or {}).get("folder"), tuple(results), contents.complete,
                        trajectory(contents), obstacles(contents))


def trajectory(contents: LogContents) -> np.ndarray:
    """[T, 3] x, y, yaw of base_link in the odometry frame, from /tf."""
    rows = []
    for m in contents.messages:
        if m.topic == "/tf":
            for tf in m.data["transforms"]:
                if tf["child_frame_id"] == "base_link":
                    q = tf["rotation"]
                    rows.append((tf["translation"]["x"], tf["translation"]["y"], 2.0 * math.atan2(q["z"], q["w"])))
    return np.array(rows, dtype=np.float64).reshape(-1, 3)


def obstacles(contents: LogContents) -> Tuple[np.ndarray, ...]:
    """The obstacle outlines a twin run drew in /scene (odometry frame); none from the car."""
    for m in contents.messages:
        if m.topic == "/scene":
            for e in m.data["entities"]:
                if e["id"] == "obstacles":
                    return tuple(np.array([(p["x"], p["y"]) for p in line["points"]]) for line in e["lines"])
    return ()


def plot_replay(report: ReplayReport, path: str, dpi: int = 120) -> str:
    """replay.png: the driven path with the logged and replayed paths of the cycles that differ, and
    the source of every cycle, logged against replayed, over time."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from smartbsp import bspline
    from smartbsp.files import atomic_path
    from smartbsp.frames import to_parent

    from .planner import SOURCES

    fig = Figure(figsize=(10.0, 8.0))
    ax, tl = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)
    for outline in report.obstacles:
        ax.fill(outline[:, 0], outline[:, 1], color="0.6", zorder=1)
    traj = report.trajectory
    if len(traj):
        ax.plot(traj[:, 0], traj[:, 1], color="k", lw=1.5, label="driven", zorder=5)
    for c in report.cycles:
        for decision, style in ((c.logged, dict(color="tab:red", lw=1.2)),
                                (c.replayed, dict(color="tab:blue", lw=1.2, ls="--"))):
            if not c.differs and decision is c.replayed:
                continue
            world = to_parent(bspline.points(np.asarray(decision["control_points"])), c.frame)
            kw = style if c.differs else dict(color="0.7", lw=0.6)
            ax.plot(world[:, 0], world[:, 1], zorder=2 if not c.differs else 4, **kw)
    ax.plot([], [], color="tab:red", label="logged (cycles that differ)")
    ax.plot([], [], color="tab:blue", ls="--", label="replayed")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, odometry frame)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="best", fontsize=8)
    s = report.summary()
    ax.set_title(f"replay of {os.path.basename(report.log_path)} with {report.planner}"
                 f"{' ' + os.path.basename(os.path.normpath(report.models)) if report.models else ''}: "
                 f"{s['differing_cycles']} of {s['cycles']} cycles differ", fontsize=10)
    level = {name: i for i, name in enumerate(SOURCES)}
    t = [c.time_s for c in report.cycles]
    tl.plot(t, [level.get(c.logged["source"], -1) for c in report.cycles], "o", color="tab:red", ms=5,
            label="logged", mfc="none")
    tl.plot(t, [level.get(c.replayed["source"], -1) for c in report.cycles], "x", color="tab:blue", ms=5,
            label="replayed")
    for c in report.differing:
        tl.axvline(c.time_s, color="tab:orange", alpha=0.3, lw=1)
    tl.set_yticks(range(len(SOURCES)))
    tl.set_yticklabels(SOURCES, fontsize=8)
    tl.set_xlabel("time (s); orange: cycles that differ")
    tl.legend(loc="best", fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    return path


def write_replay(report: ReplayReport, out_dir: str) -> Dict[str, Any]:
    """replay.json (summary and every differing cycle) and replay.png in `out_dir`; returns the JSON."""
    from smartbsp.files import write_json_atomic

    os.makedirs(out_dir, exist_ok=True)
    data = report.to_json()
    try:
        plot_replay(report, os.path.join(out_dir, "replay.png"))
    except ImportError:
        log.warning("matplotlib is not installed: no replay.png (pip install matplotlib)")
    write_json_atomic(os.path.join(out_dir, "replay.json"), data)
    return data
