"""The BARN benchmark's protocol and metric (the ICRA BARN Navigation Challenge), for `twin barn`.

The challenge's 50 test worlds are Gazebo SDF files `world_K.world` (K = 0, 6, ..., 294) with
reference paths `path_files/path_K.npy`; its protocol (run.py and report_test.py of
Daffan/the-barn-challenge, restated in docs/worlds.md):

- start (-2.25, 3.0), yaw 1.57 rad; goal (-2.25, 13.0); success within 1 m of the goal;
  failure on any collision or after 100 s.
- optimal time = length of the polyline start -> reference path cells (in metres) -> goal, / 2 m/s.
- metric of a run = success * optimal_time / clip(actual_time, 2 * optimal_time, 8 * optimal_time).
"""
import os
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from smartbsp.errors import InputError
from twin.world import World

START = (-2.25, 3.0, 1.57)
GOAL = (-2.25, 13.0)
SUCCESS_RADIUS_M = 1.0
TIME_LIMIT_S = 100.0
OPTIMAL_SPEED_MPS = 2.0
WORLDS = tuple(range(0, 300, 6))  # the challenge's 50 test worlds
CELL_M = 0.15  # the reference paths' grid: cylinders of radius 0.075 m on a 0.15 m lattice


def world_path(directory: str, k: int) -> str:
    return os.path.join(directory, f"world_{k}.world")


def reference_path_m(cells: np.ndarray) -> np.ndarray:
    """Reference path cells [N, 2] (x, y integers) -> metres in the world (the challenge's run.py)."""
    c = np.asarray(cells, dtype=np.float64)
    return np.stack([c[:, 0] * CELL_M - CELL_M / 2 - 30 * CELL_M, c[:, 1] * CELL_M + CELL_M / 2 + 5.0], axis=1)


def optimal_time_s(cells: np.ndarray) -> float:
    """The challenge's optimal time: polyline start -> path -> goal, at 2 m/s."""
    pts = np.concatenate([[START[:2]], reference_path_m(cells), [GOAL]])
    return float(np.sum(np.hypot(*np.diff(pts, axis=0).T)) / OPTIMAL_SPEED_MPS)


def load_optimal_time_s(directory: str, k: int) -> float:
    path = os.path.join(directory, "path_files", f"path_{k}.npy")
    try:
        cells = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot read the reference path of world {k}: {exc}") from exc
    if cells.ndim != 2 or cells.shape[1] != 2 or len(cells) == 0:
        raise InputError(f"{path}: expected [N, 2] path cells, got shape {cells.shape}")
    return optimal_time_s(cells)


def metric(success: bool, actual_time_s: float, optimal_s: float) -> float:
    """success * optimal / clip(actual, 2 optimal, 8 optimal)."""
    return float(success) * optimal_s / min(max(actual_time_s, 2.0 * optimal_s), 8.0 * optimal_s)


def parse_worlds(text: str) -> List[int]:
    """--worlds: "all" (the 50 test worlds) or a comma list of world numbers."""
    if text.strip().lower() == "all":
        return list(WORLDS)
    try:
        ks = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise InputError(f"--worlds: expected 'all' or numbers like 0,6,12, got {text!r}") from None
    if not ks or any(k < 0 for k in ks):
        raise InputError(f"--worlds: expected 'all' or numbers >= 0 like 0,6,12, got {text!r}")
    return list(dict.fromkeys(ks))


def barn_world(directory: str, k: int) -> World:
    """World K with the protocol's start, goal, success radius and time limit."""
    from twin.sdf import load_sdf_world

    return load_sdf_world(world_path(directory, k), START, GOAL, SUCCESS_RADIUS_M, TIME_LIMIT_S)


def _mean(xs: Sequence[Optional[float]]) -> Optional[float]:
    xs = [x for x in xs if x is not None]
    return round(float(np.mean(xs)), 4) if xs else None


def table(rows: Sequence[Dict[str, Any]], worlds: Sequence[int]) -> Dict[str, Any]:
    """Per world and mean over worlds: the challenge's columns (success, collision and timeout
    rates, mean time of all runs, mean metric) and ours (min clearance, blocked plans, recoveries).
    `rows` are result.json dicts carrying `barn_world` and `optimal_time_s`."""
    per_world: Dict[str, Dict[str, Any]] = {}
    for k in worlds:
        runs = [r for r in rows if r["barn_world"] == k]
        if not runs:
            continue
        ok = [r["reached"] and not r["collided"] for r in runs]
        per_world[str(k)] = {
            "runs": len(runs), "optimal_time_s": round(runs[0]["optimal_time_s"], 4),
            "success": _mean(ok), "collision": _mean([r["collided"] for r in runs]),
            "timeout": _mean([not s and not r["collided"] for s, r in zip(ok, runs)]),
            "time_s": _mean([r["sim_time_s"] for r in runs]),
            "metric": _mean([metric(s, r["sim_time_s"], r["optimal_time_s"]) for s, r in zip(ok, runs)]),
            "min_clearance_m": _mean([r["min_clearance_m"] for r in runs]),
            "blocked": _mean([r["blocked"] for r in runs]), "recoveries": _mean([r["recoveries"] for r in runs]),
            "outcomes": sorted({r["outcome"] for r in runs}),
        }
    cols = ("success", "collision", "timeout", "time_s", "metric", "min_clearance_m", "blocked", "recoveries")
    mean = {c: _mean([w[c] for w in per_world.values()]) for c in cols}
    mean["worlds"] = len(per_world)
    mean["runs"] = sum(w["runs"] for w in per_world.values())
    return {"worlds": per_world, "mean": mean}


def markdown(summary: Dict[str, Any]) -> str:
    """The table as the challenge reports it, then this project's columns."""
    def f(x, fmt):
        return "-" if x is None else fmt.format(x)

    head = ("| world | runs | success | collision | timeout | time (s) | metric | optimal (s) | min clearance (m) "
            "| blocked plans | recoveries |")
    lines = [f"BARN: planner {summary['planner']}, vehicle {summary['vehicle']}, sensor {summary['sensor_text']}", "",
             head, "|" + " --- |" * 11]

    def row(name, w, opt):
        return (f"| {name} | {w['runs']} | {f(w['success'], '{:.3f}')} | {f(w['collision'], '{:.3f}')} | "
                f"{f(w['timeout'], '{:.3f}')} | {f(w['time_s'], '{:.2f}')} | {f(w['metric'], '{:.4f}')} | {opt} | "
                f"{f(w['min_clearance_m'], '{:.3f}')} | {f(w['blocked'], '{:.1f}')} | {f(w['recoveries'], '{:.1f}')} |")

    for k, w in summary["table"]["worlds"].items():
        lines.append(row(k, w, f"{w['optimal_time_s']:.2f}"))
    m = summary["table"]["mean"]
    lines.append(row(f"**mean of {m['worlds']}**", m, ""))
    lines.append("")
    lines.append("Avg Time {}, Avg Metric {}, Avg Success {}, Avg Collision {}, Avg Timeout {} (the challenge's "
                 "summary line)".format(
        f(m["time_s"], "{:.2f}"), f(m["metric"], "{:.4f}"), f(m["success"], "{:.3f}"), f(m["collision"], "{:.3f}"),
        f(m["timeout"], "{:.3f}")))
    return "\n".join(lines) + "\n"


def sensor_text(sensor: Dict[str, Any]) -> str:
    if not sensor:
        return "-"
    noise = sensor.get("range_noise_std_m") or 0.0
    return "{lidar} ({beams} beams, {fov_deg:g} deg, {max_range_m:g} m{noise}); planner grid " \
           "{planner_fov_deg:g} deg / {planner_range_m:g} m".format(noise=f", range noise {noise:g} m" if noise else "",
                                                                    **sensor)

