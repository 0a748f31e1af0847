"""How a twin run ends and what it leaves: one judge and one result for the closed loop
(twin.closed_loop) and hardware in the loop (twin.hil).

Both judge the run on the twin's ground truth at every control tick (`Judge`), never on the car's
belief: "collision" (a PyBullet contact since the last tick), "reached" (within the world's goal
tolerance), "stuck" (for `stuck_time_s` the car has neither got `stuck_progress_m` closer to the goal
than ever before nor entered ground it had not covered, see GROUND_CELL_M); "timeout" is the
caller's, on its own clock (the twin's in the closed loop, the wall clock in HIL). Both then
assemble the same RunResult (result.json, docs/twin.md) from the run's `Record` with `run_result`.
"""
import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from deploy.planner import SOURCES
from twin.metrics import footprint_clearances, latency_percentiles_ms, mean_abs_curvature, path_length
from twin.world import World

OUTCOMES = ("reached", "collision", "timeout", "stuck")
RESULT_KEYS = ("reached", "collided", "outcome", "sim_time_s", "path_length_m", "min_clearance_m",
               "mean_abs_curvature", "replans", "fallbacks", "plan_latency_ms", "real_time_factor")
POINT_CELL_M = 0.01  # observed LiDAR points are de-duplicated on a grid this fine
# The ground the car has covered, in square cells this wide. Entering a new one is progress: round a
# wall across the way the car drives away from the goal for a while (the paper's scenario 2: 9 m
# along the wall, 30 s), while a car that backs up and is blocked again stays on the same few cells.
GROUND_CELL_M = 0.5


class Judge:
    """The outcome at each control tick from the true pose, or None while the run goes on."""

    def __init__(self, world: World, stuck_time_s: float, stuck_progress_m: float, distance_m: float):
        self.goal, self.tolerance = world.goal, world.goal_tolerance
        self.stuck_time_s, self.stuck_progress_m = stuck_time_s, stuck_progress_m
        self._best_distance = distance_m  # the closest to the goal so far
        self._progress_t = 0.0  # the run's time of the last progress
        self._covered = set()  # cells of GROUND_CELL_M the car has been on

    def __call__(self, t: float, pose: Sequence[float], collided: bool) -> Optional[str]:
        if collided:
            return "collision"
        dist = math.hypot(self.goal[0] - pose[0], self.goal[1] - pose[1])
        if dist <= self.tolerance:
            return "reached"
        progress = dist < self._best_distance - self.stuck_progress_m
        if progress:
            self._best_distance = dist
        cell = (math.floor(pose[0] / GROUND_CELL_M), math.floor(pose[1] / GROUND_CELL_M))
        if cell not in self._covered:
            self._covered.add(cell)
            progress = True
        if progress:
            self._progress_t = t
        elif t - self._progress_t >= self.stuck_time_s:
            return "stuck"
        return None


@dataclass(frozen=True)
class Record:
    """What a run leaves for its result: the outcome, the ground truth and what the planner saw."""

    outcome: str  # one of OUTCOMES
    trajectory: np.ndarray  # [T, 4] time, x, y, yaw of the body frame at every control tick
    min_clearance_m: float  # of the body rectangle along the trajectory (inf in an empty world)
    final_distance_m: float
    observed_points: np.ndarray  # [P, 2] world frame, de-duplicated
    planned_paths: Tuple[np.ndarray, ...]  # each [S, 2] world frame
    wall_time_s: float
    part_times_s: Dict[str, float] = field(default_factory=dict)  # the closed loop's wall time per part
    stop_ticks: Dict[str, int] = field(default_factory=dict)  # the closed loop's ticks per stop reason


def record(outcome: str, trajectory: np.ndarray, twin, points_seen: List[np.ndarray], planned_paths,
           wall_time_s: float, final_distance_m: float, **extras) -> Record:
    """The Record of a run on `twin` (its obstacles and car): min clearance along `trajectory`, the
    points the planner saw (world frame, one array per scan) de-duplicated on POINT_CELL_M."""
    v = twin.vehicle.params
    clear = footprint_clearances(twin.geometry, trajectory[:, 1:], v.length_m, v.width_m, v.body_center_x_m)
    pts = np.concatenate(points_seen) if points_seen else np.zeros((0, 2))
    if len(pts):
        pts = np.unique(np.round(pts / POINT_CELL_M).astype(np.int64), axis=0) * POINT_CELL_M
    return Record(outcome, trajectory, float(clear.min()) if len(clear) else math.inf, final_distance_m, pts,
                  tuple(planned_paths), wall_time_s, **extras)


@dataclass(frozen=True)
class RunResult:
    """One run (closed loop or HIL). `to_json()` gives result.json; arrays are for the picture."""

    world: str
    world_file: Optional[str]
    planner: str
    models: Optional[str]
    vehicle: str
    tracker: str
    seed: int
    outcome: str  # one of OUTCOMES
    collided: bool
    sim_time_s: float
    wall_time_s: float
    path_length_m: float
    min_clearance_m: float
    mean_abs_curvature: float
    replans: int
    fallbacks: int
    plan_latency_ms: Dict[str, float]
    safety_stops: int
    blocked: int
    sources: Dict[str, int]
    final_distance_m: float
    trajectory: np.ndarray  # [T, 4] time, x, y, yaw of the body frame at every control tick
    observed_points: np.ndarray  # [P, 2] world frame, the planner's view of every scan (de-duplicated)
    planned_paths: Tuple[np.ndarray, ...]  # each [S, 2] world frame, one per replan with a free path
    world_data: World
    part_times_s: Dict[str, float] = field(default_factory=dict)  # wall time per part of the loop (bench)
    stop_ticks: Dict[str, int] = field(default_factory=dict)  # control ticks per Navigator stop reason
    last_source: Optional[str] = None  # the Algorithm-1 source of the last plan (why a run ended)
    recoveries: int = 0  # times the navigator backed up after a stop with no free path
    sensor: Dict[str, Any] = field(default_factory=dict)  # the LiDAR that ran and the planner's view of it

    @property
    def reached(self) -> bool:
        return self.outcome == "reached"

    @property
    def real_time_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else float("inf")

    def to_json(self) -> Dict[str, Any]:
        """result.json: the contract's keys (docs/twin.md) first, then the extras (docs/twin.md)."""
        return {
            "reached": self.reached, "collided": self.collided, "outcome": self.outcome,
            "sim_time_s": _round(self.sim_time_s), "path_length_m": _round(self.path_length_m),
            "min_clearance_m": _finite_or_none(self.min_clearance_m),
            "mean_abs_curvature": _round(self.mean_abs_curvature),
            "replans": self.replans, "fallbacks": self.fallbacks,
            "plan_latency_ms": {k: _round(v) for k, v in self.plan_latency_ms.items()},
            "real_time_factor": _round(self.real_time_factor, 2),
            "world": self.world, "world_file": self.world_file, "planner": self.planner, "models": self.models,
            "vehicle": self.vehicle, "tracker": self.tracker, "seed": self.seed,
            "goal": list(self.world_data.goal), "goal_tolerance": self.world_data.goal_tolerance,
            "final_distance_m": _round(self.final_distance_m),
            "safety_stops": self.safety_stops, "blocked": self.blocked, "sources": dict(self.sources),
            "stop_ticks": dict(self.stop_ticks), "last_source": self.last_source, "recoveries": self.recoveries,
            "sensor": dict(self.sensor), "wall_time_s": _round(self.wall_time_s, 3),
        }


def run_result(rec: Record, world: World, world_file: Optional[str], planner: str, models: Optional[str],
               vehicle: str, tracker: str, seed: int, stats, replans: int, latencies_s: Sequence[float],
               last_source: Optional[str], recoveries: int, sensor: Optional[Dict[str, Any]] = None) -> RunResult:
    """The RunResult of a run recorded in `rec`; `stats` is the planner's PlannerStats."""
    traj = rec.trajectory
    return RunResult(
        world=world.name, world_file=world_file, planner=planner, models=models, vehicle=vehicle, tracker=tracker,
        seed=seed, outcome=rec.outcome, collided=rec.outcome == "collision",
        sim_time_s=float(traj[-1, 0]) if len(traj) else 0.0, wall_time_s=rec.wall_time_s,
        path_length_m=path_length(traj[:, 1:3]), min_clearance_m=rec.min_clearance_m,
        mean_abs_curvature=mean_abs_curvature(traj[:, 1:3]), replans=replans, fallbacks=stats.fallbacks,
        plan_latency_ms=latency_percentiles_ms(latencies_s), safety_stops=stats.safety_stops,
        blocked=stats.by_source["blocked"], sources={s: int(stats.by_source[s]) for s in SOURCES},
        final_distance_m=rec.final_distance_m, trajectory=traj, observed_points=rec.observed_points,
        planned_paths=rec.planned_paths, world_data=world, part_times_s=rec.part_times_s, stop_ticks=rec.stop_ticks,
        last_source=last_source, recoveries=recoveries, sensor=dict(sensor or {}))


def _round(x: float, nd: int = 6) -> float:
    return float(round(float(x), nd))


def _finite_or_none(x: float) -> Optional[float]:
    return _round(x) if math.isfinite(x) else None  # inf (empty world) is not JSON
