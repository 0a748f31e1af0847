"""Measure planning-cycle latency on this machine: 360-point scan in, planned path out, p50 and p99.

One cycle is what the car does per replan: the LaserScan ranges to body-frame points, then
Algorithm 1 (`deploy.planner.Planner.plan`: grid, stop zone, one onnxruntime call for all the
actors, argmax paths, collision check, fallbacks) to the sampled path. Scans are synthetic: 360
beams over 360 degrees, each scan with 0 to 4 round obstacles (radius 0.1 to 0.4 m) placed at
random 0.6 to 3.5 m ahead (for a sensor of another range, distances and radii scaled by range / 3 m),
so the planner's branches (direct, actor, fallback target, exact fallback, blocked) all occur; the
counts and each branch's p50 are printed. Runs, for every shipped grid size of the sensor (5 x 5
and 7 x 7 for the default 100 deg / 3 m; `--sectors`/`--rings` pick one), the onnxruntime planner
and the exact planner (all 625 paths on 5 x 5, the dynamic programme over spans on finer grids),
side by side in one run; bench/plan_latency.py adds the same pipeline with PyTorch eager actors,
bench/grid_sizes.py the exact planner's latency against grid size.

Examples:
  smartbsp bench
  smartbsp bench --fov-deg 120 --range-m 0.8          # the shipped models for that sensor
  smartbsp bench --sectors 7 --rings 7                # one grid size
  smartbsp bench --models deploy/models --cycles 10000 --cpu 0 --json bench.json
"""
import logging
import math
import os
import platform
import time
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence

import numpy as np

from smartbsp import validate as v
from smartbsp.errors import InputError
from smartbsp.grid import scan_to_points

log = logging.getLogger("smartbsp.bench")

BEAMS = 360
ANGLE_MIN = -math.pi
ANGLE_INCREMENT = 2.0 * math.pi / BEAMS
GOAL = (6.0, 0.8)
WARMUP = 300
BLOCK = 250  # cycles per pipeline turn in `measure`
BLOCK_WARMUP = 20  # untimed cycles at the start of each turn


def make_scans(n: int, seed: int = 0, beams: int = BEAMS, scale: float = 1.0) -> np.ndarray:
    """[n, beams] ranges of scans with 0-4 circular obstacles ahead; NaN where nothing is hit, as the
    RPLIDAR driver reports a missing return (deploy/lidar). `scale` multiplies every distance and
    radius: 1 for the paper's 3 m grid, range / 3 m for another sensor's, so that the same scene
    falls in its grid."""
    rng = np.random.default_rng(seed)
    angles = ANGLE_MIN + ANGLE_INCREMENT * np.arange(beams)
    d = np.stack([np.cos(angles), np.sin(angles)], axis=1)  # [beams, 2]
    scans = np.full((n, beams), np.inf)
    for i in range(n):
        for _ in range(rng.integers(0, 5)):
            r, bearing = scale * rng.uniform(0.6, 3.5), rng.uniform(-0.9, 0.9)
            centre = r * np.array([math.cos(bearing), math.sin(bearing)])
            radius = scale * rng.uniform(0.1, 0.4)
            along = d @ centre
            disc = along**2 - (centre @ centre - radius**2)
            with np.errstate(invalid="ignore"):
                hit = np.where((disc >= 0) & (along > 0), along - np.sqrt(np.maximum(disc, 0.0)), np.inf)
            scans[i] = np.minimum(scans[i], hit)
    scans[~np.isfinite(scans)] = np.nan
    return scans


def plan_cycle(planner, ranges, goal=GOAL):
    """One planning cycle: LaserScan ranges -> body-frame points -> Algorithm 1 -> Plan."""
    return planner.plan(scan_to_points(ranges, ANGLE_MIN, ANGLE_INCREMENT), goal)


@dataclass(frozen=True)
class Latency:
    name: str
    cycles: int
    p50_us: float
    p99_us: float
    mean_us: float
    max_us: float
    sources: Dict[str, int]
    p50_by_source_us: Dict[str, float]  # the cycles that ended in each planner branch

    def to_dict(self) -> dict:
        return {"name": self.name, "cycles": self.cycles, "p50_us": self.p50_us, "p99_us": self.p99_us,
                "mean_us": self.mean_us, "max_us": self.max_us, "sources": dict(self.sources),
                "p50_by_source_us": dict(self.p50_by_source_us)}


def measure(pipelines: Sequence[tuple], scans: np.ndarray, cycles: int, warmup: int = WARMUP,
            block: int = BLOCK, block_warmup: int = BLOCK_WARMUP) -> List[Latency]:
    """Time each pipeline (name, cycle(ranges)) over `cycles` cycles, after `warmup` untimed ones.

    The pipelines take turns in blocks of `block` cycles, so a slow spell of a shared machine hits
    them all alike and their ratios stay fair. Each block starts with `block_warmup` untimed cycles
    (the scans before the block's), so that within a block each pipeline runs with its own data in
    the caches, as it would alone on the car, and not with what the pipeline before it left there.
    Branch counts are the sources of the timed cycles' Plans (pipelines that return one)."""
    n = len(scans)
    for i in range(warmup):
        for _, cycle in pipelines:
            cycle(scans[i % n])
    times = np.empty((len(pipelines), cycles))
    branch = [[""] * cycles for _ in pipelines]  # the Plan's source, when a cycle returns a Plan
    clock = time.perf_counter
    for lo in range(0, cycles, block):
        for j, (_, cycle) in enumerate(pipelines):
            for i in range(lo - block_warmup, lo):
                cycle(scans[i % n])
            for i in range(lo, min(lo + block, cycles)):
                ranges = scans[i % n]
                t0 = clock()
                result = cycle(ranges)
                times[j, i] = clock() - t0
                branch[j][i] = getattr(result, "source", "")
    results = []
    for (name, _), us, ends in zip(pipelines, times * 1e6, branch):
        ends = np.array(ends)
        kinds = sorted(set(ends) - {""})
        counts = {k: int((ends == k).sum()) for k in kinds}
        by_source = {k: float(np.percentile(us[ends == k], 50)) for k in kinds}
        results.append(Latency(name, cycles, float(np.percentile(us, 50)), float(np.percentile(us, 99)),
                               float(us.mean()), float(us.max()), counts, by_source))
    return results


def planner_pipeline(name: str, actors, spec) -> tuple:
    """(name, cycle function) for a Planner on `actors` (None: exact planner)."""
    from .planner import Planner, PlannerConfig

    planner = Planner(actors, PlannerConfig(spec=spec))
    return name, (lambda ranges: plan_cycle(planner, ranges))


def actors_pipeline(name: str, actors, spec, scans: np.ndarray) -> tuple:
    """(name, cycle): the actors' call alone, on the scans' grids in turn (binned beforehand)."""
    from smartbsp.grid import bin_scan

    grids = [bin_scan(r, ANGLE_MIN, ANGLE_INCREMENT, spec)[None] for r in scans]
    base, stride = scans.ctypes.data, scans.strides[0]

    def cycle(ranges):  # `ranges` is a row of `scans`: its address gives its grid
        return actors.probs(grids[(ranges.ctypes.data - base) // stride])

    return name, cycle


def machine() -> dict:
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    usable = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {"nproc": os.cpu_count(), "cpus_used": usable, "cpu": cpu, "python": platform.python_version(),
            "load_average": [round(x, 2) for x in load]}


def pin_cpu(cpu: Optional[int]) -> None:
    if cpu is None:
        return
    if not hasattr(os, "sched_setaffinity"):
        raise InputError("--cpu needs os.sched_setaffinity (Linux)")
    try:
        os.sched_setaffinity(0, {cpu})
    except OSError as exc:
        raise InputError(f"--cpu {cpu}: {exc}") from None


def table(results: Sequence[Latency], baseline: str) -> List[str]:
    """Lines of a side-by-side table; ratios are each row's time over the baseline row's."""
    base = next(r for r in results if r.name == baseline)
    lines = [f"{'pipeline':<26} {'p50 us':>9} {'p99 us':>9} {'mean us':>9} {'p50 x':>7} {'p99 x':>7}"]
    for r in results:
        lines.append(f"{r.name:<26} {r.p50_us:9.1f} {r.p99_us:9.1f} {r.mean_us:9.1f} "
                     f"{r.p50_us / base.p50_us:7.2f} {r.p99_us / base.p99_us:7.2f}")
    return lines


def report(results: Sequence[Latency], baseline: str, cycles: int) -> None:
    info = machine()
    log.info("machine: nproc %s, CPU %s, pinned to %s, load average %s", info["nproc"], info["cpu"],
             info["cpus_used"], info["load_average"])
    log.info("%d cycles per pipeline, %d-beam scans, goal %s", cycles, BEAMS, GOAL)
    for line in table(results, baseline):
        log.info("%s", line)
    for r in results:
        if r.sources:
            log.info("%s branches: %s", r.name, ", ".join(
                f"{k} {v} (p50 {r.p50_by_source_us[k]:.1f} us)" for k, v in r.sources.items()))


def add_arguments(parser):
    parser.add_argument("--models", metavar="DIR", default=None,
                        help="models folder, benched for the grid it was trained for (default: every shipped "
                             "models folder trained for --fov-deg/--range-m, each grid size)")
    parser.add_argument("--fov-deg", type=v.FOV_DEG, default=100.0,
                        help="sensor field of view without --models (default 100)")
    parser.add_argument("--range-m", type=v.POSITIVE, default=3.0, help="sensor range without --models (default 3.0)")
    parser.add_argument("--sectors", type=v.integer(2, 64), default=None,
                        help="without --models: only the shipped models of this many sectors (default: all)")
    parser.add_argument("--rings", type=v.integer(3, 64), default=None,
                        help="without --models: only the shipped models of this many rings (default: all)")
    parser.add_argument("--cycles", type=v.integer(1, 10_000_000), default=10000,
                        help="timed cycles per pipeline (default 10000)")
    parser.add_argument("--scans", type=v.integer(1, 100_000), default=500,
                        help="distinct synthetic scans, used in turn (default 500)")
    parser.add_argument("--seed", type=v.SEED, default=0, help="seed of the synthetic scans")
    parser.add_argument("--cpu", type=v.integer(0), default=None, help="pin to this CPU (one core)")
    parser.add_argument("--providers", default="CPUExecutionProvider",
                        help="onnxruntime providers, comma-separated, in priority order")
    parser.add_argument("--json", metavar="FILE", type=v.OUT_FILE, help="write the figures here")


def shipped_grids(spec, sectors: Optional[int], rings: Optional[int]) -> list:
    """The shipped models folders trained for the sensor of `spec` (any grid size, or the size asked
    for), smallest grid first; ModelsError as from shipped_models_for when there is none."""
    from .actors import SHIPPED_MODELS, ModelsError, models_grid, shipped_models_for

    found = []
    for folder in SHIPPED_MODELS:
        try:
            grid = models_grid(folder)
        except ModelsError:
            continue
        if (grid.replace(sectors=spec.sectors, rings=spec.rings).matches(spec.to_dict())
                and sectors in (None, grid.sectors) and rings in (None, grid.rings)):
            found.append((grid.cells, folder, grid))
    if not found:
        want = spec.replace(sectors=sectors or spec.sectors, rings=rings or spec.rings)
        return [(shipped_models_for(want), want)]  # raises, naming what is shipped
    return [(folder, grid) for _, folder, grid in sorted(found)]


def run(args) -> int:
    from smartbsp.grid import GridSpec
    from smartbsp.paths import MAX_ENUMERATED, n_paths

    from .actors import load_actors, models_grid

    if args.cycles < 1 or args.scans < 1:
        raise InputError("--cycles and --scans must be >= 1")
    pin_cpu(args.cpu)
    if args.models:
        folders = [(args.models, models_grid(args.models))]
    else:
        try:
            spec = GridSpec(fov_deg=args.fov_deg, range_m=args.range_m)
        except ValueError as exc:
            raise InputError(f"--fov-deg/--range-m: {exc}") from None
        folders = shipped_grids(spec, args.sectors, args.rings)
    pipelines, loaded = [], []
    scans = make_scans(args.scans, args.seed, scale=folders[0][1].range_m / GridSpec().range_m)
    for models, spec in folders:
        actors = load_actors(models, spec, providers=args.providers.split(","))
        size = f"{spec.sectors}x{spec.rings}"
        exact = f"{n_paths(spec)} paths" if n_paths(spec) <= MAX_ENUMERATED else "DP"
        log.info("models %s, grid fov %g deg / range %g m, %s", actors.folder, spec.fov_deg, spec.range_m, size)
        pipelines += [planner_pipeline(f"onnxruntime {size}", actors, spec),
                      planner_pipeline(f"exact {size} ({exact})", None, spec),
                      actors_pipeline(f"onnxruntime actors {size}", actors, spec, scans)]
        loaded.append(str(actors.folder))
    results = measure(pipelines, scans, args.cycles)
    report(results, pipelines[0][0], args.cycles)
    if args.json:
        from smartbsp.files import write_json_atomic

        write_json_atomic(args.json, {"machine": machine(), "models": loaded,
                                      "results": [r.to_dict() for r in results]})
    return 0
