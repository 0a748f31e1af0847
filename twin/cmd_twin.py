"""Run the deploy runtime in the PyBullet twin: one world (`run`) or a seeded sweep (`sweep`).

  smartbsp twin run WORLD [--models DIR] [--planner smartbsp|exact] [--vehicle jetracer|diffdrive]
                          [--tracker pid|pure_pursuit] [--seed S] [--gui] [--out DIR] [--log FILE | --no-log]
  smartbsp twin sweep --generator scenario1 --worlds 100 --seed S --jobs N
                      [--planner smartbsp --planner exact] --out DIR
  smartbsp twin sweep --world WORLD [--world WORLD ...] [--engine local|ray [--address ADDR]] ...
  smartbsp twin barn --dir DIR [--worlds 0,6,12|all] ... (twin/cmd_barn.py)
  smartbsp twin ros WORLD [--rate FACTOR] [--exit-on-outcome] [ROS_ARG ...]

WORLD is a world file (.json/.yaml), a generator spec NAME:SEED (e.g. scenario1:7), or a ROS
map_server YAML or Gazebo SDF world (.world/.sdf) with --start X Y YAW --goal X Y. `run` writes
OUT/result.json, OUT/path.png and the run's MCAP log OUT/run.mcap (docs/logs.md; OUT defaults
to runs/<world name>) and exits 0
when the goal was reached, 1 when not, 2 on bad input. `ros` runs the twin as a ROS 1 simulator
(scan, odom, tf, clock; cmd_vel in) for `smartbsp ros` or any other ROS planner (twin/ros_sim.py).
`sweep` writes OUT/<planner>/<world>/result.json and path.png per run as it finishes (re-running
into the same OUT skips finished runs, if OUT/sweep.json shows they were made with the same options;
else the sweep is refused), then OUT/summary.json and OUT/summary.md. See docs/twin.md.
"""
import json
import logging
import multiprocessing
import os
import re
import sys
import time
from dataclasses import dataclass, replace
from typing import Any, Dict, List, Optional, Sequence, Tuple

from deploy.runlog import add_log_arguments, log_path_for
from deploy.stack import PLANNERS, TRACKERS
from smartbsp import validate as v
from smartbsp.errors import InputError
from smartbsp.files import write_json_atomic, write_text_atomic
from smartbsp.vehicle import VEHICLES
from twin.closed_loop import ClosedLoopConfig, run_closed_loop
from twin.outcome import RunResult
from twin.world import World

log = logging.getLogger("smartbsp.twin")

WORLD_HELP = "world file, NAME:SEED generator spec, map_server YAML, or Gazebo SDF world (.world/.sdf)"
_SPEC = re.compile(r"^([a-z_0-9]+):(-?\d+)$")  # NAME:SEED (a negative seed is matched, to be refused by name)
SWEEP_CONFIG = "sweep.json"
SWEEP_FORMAT = "smartbsp.sweep/1"


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="twin_command", metavar="{run,sweep,barn,ros}")
    sub.required = True
    run_p = sub.add_parser("run", help="drive one world; writes result.json and path.png")
    run_p.add_argument("world", metavar="WORLD", help=WORLD_HELP)
    _common(run_p)
    run_p.add_argument("--seed", type=v.SEED, default=0, help="LiDAR noise seed (default 0)")
    run_p.add_argument("--gui", action="store_true", help="open the PyBullet window (paced at real time)")
    run_p.add_argument("--out", metavar="DIR", type=v.OUT_DIR,
                       help="output folder (default runs/<world name>, the name made a safe folder name)")
    add_map_world_arguments(run_p)
    add_log_arguments(run_p)
    run_p.add_argument("--sectors", type=v.integer(2, 64),
                       help="planner grid sectors (default: the world's sensor's, else 5)")
    run_p.add_argument("--rings", type=v.integer(3, 64),
                       help="planner grid rings (default: the world's sensor's, else 5)")
    sweep_p = sub.add_parser("sweep", help="many seeded worlds in parallel, summary table per planner")
    sweep_p.add_argument("--generator", help="a world generator (docs/worlds.md), e.g. scenario1 or clutter")
    sweep_p.add_argument("--worlds", type=v.integer(1, MAX_SWEEP_WORLDS), default=100,
                         help="number of generated worlds (default 100)")
    sweep_p.add_argument("--world", action="append", metavar="WORLD",
                         help="instead of --generator: a world (" + WORLD_HELP + "); repeatable")
    sweep_p.add_argument("--seed", type=v.SEED, default=1000,
                         help="first world seed (world i: seed + i; also its LiDAR noise seed); with --world "
                              "the LiDAR noise seed of every run")
    add_engine_arguments(sweep_p)
    sweep_p.add_argument("--out", metavar="DIR", type=v.OUT_DIR, default=os.path.join("runs", "sweep"),
                         help="output folder (default runs/sweep)")
    _common(sweep_p, multi_planner=True)
    add_map_world_arguments(sweep_p)
    barn_p = sub.add_parser("barn", help="the BARN benchmark's 50 worlds under the challenge's protocol and metric")
    from twin.cmd_barn import add_barn_arguments

    add_barn_arguments(barn_p)
    ros_p = sub.add_parser("ros", help="the twin as a ROS 1 simulator: scan, odom, tf, clock out; cmd_vel in")
    ros_p.add_argument("world", metavar="WORLD", help="world file, NAME:SEED generator spec, or map_server YAML")
    ros_p.add_argument("--rate", type=v.NON_NEGATIVE, default=1.0,
                       help="simulated seconds per wall second (default 1: real time; 0: as fast as it can)")
    ros_p.add_argument("--exit-on-outcome", action="store_true",
                       help="end at the goal (exit 0), a collision or the time limit (exit 1)")
    ros_p.add_argument("--vehicle", choices=("jetracer", "diffdrive"), help="default: the world's, else jetracer")
    ros_p.add_argument("--seed", type=v.SEED, default=0, help="LiDAR noise seed (default 0)")
    ros_p.add_argument("--start", type=v.COORDINATE, nargs=3, metavar=("X", "Y", "YAW"), help="start pose, map worlds")
    ros_p.add_argument("--goal", type=v.COORDINATE, nargs=2, metavar=("X", "Y"), help="goal, map worlds")
    ros_p.add_argument("ros_args", nargs="*", metavar="ROS_ARG", help="ROS remappings, e.g. scan:=/twin/scan")


MAX_SWEEP_WORLDS = 100_000


def add_map_world_arguments(p) -> None:
    """--start, --goal, --goal-tolerance, --time-limit: a map_server or SDF world's, checked as parsed;
    --skip-unsupported for SDF worlds."""
    p.add_argument("--start", type=v.COORDINATE, nargs=3, metavar=("X", "Y", "YAW"), help="start pose, map/SDF worlds")
    p.add_argument("--goal", type=v.COORDINATE, nargs=2, metavar=("X", "Y"), help="goal, map/SDF worlds")
    p.add_argument("--goal-tolerance", type=v.POSITIVE, default=0.5, help="map/SDF worlds: goal tolerance, > 0 m")
    p.add_argument("--time-limit", type=v.POSITIVE, default=120.0, help="map/SDF worlds: time limit, > 0 s")
    add_skip_unsupported(p)


def add_skip_unsupported(p) -> None:
    p.add_argument("--skip-unsupported", action="store_true",
                   help="SDF worlds: skip models the twin cannot represent (meshes, <include>, non-static) "
                        "with a warning, instead of refusing the world")


def _common(p, multi_planner: bool = False) -> None:
    p.add_argument("--models", metavar="DIR",
                   help="ONNX models folder (default: the shipped models for the world's sensor)")
    if multi_planner:
        p.add_argument("--planner", action="append", choices=PLANNERS,
                       help="planner; repeat to compare several side by side (default smartbsp)")
    else:
        p.add_argument("--planner", choices=PLANNERS, default="smartbsp", help="default smartbsp")
    p.add_argument("--vehicle", choices=tuple(VEHICLES), help="default: the world's, else jetracer")
    p.add_argument("--tracker", choices=TRACKERS, default=None,
                   help="path tracker (default: the vehicle's, as on the car: pure_pursuit for the JetRacer, "
                        "pid for the differential-drive robot)")
    p.add_argument("--max-time", type=v.POSITIVE, help="cap on simulated seconds (below the world's time limit)")
    p.add_argument("--stuck-time", type=v.POSITIVE, default=ClosedLoopConfig().stuck_time_s,
                   help="seconds without progress (0.05 m closer to the goal than ever, or ground not covered before, "
                        "0.5 m cells) that end a run as stuck (default 10)")


def run(args) -> int:
    if args.twin_command == "run":
        return _run_one(args)
    if args.twin_command == "ros":
        return _ros(args)
    if args.twin_command == "barn":
        from twin.cmd_barn import run_barn

        return run_barn(args)
    return _sweep(args)


def _ros(args) -> int:
    from deploy.bridge import sigterm_raises
    from deploy.ros import import_rospy

    world, _ = resolve_world(args.world, args.start, args.goal)
    rospy = import_rospy()
    from twin.ros_sim import RosTwin

    with sigterm_raises():
        try:
            return RosTwin(rospy, world, args.rate, args.vehicle, args.seed, args.exit_on_outcome, args.ros_args).run()
        except KeyboardInterrupt:
            return 0
        finally:
            rospy.signal_shutdown("smartbsp twin ros exits")


# ---------------------------------------------------------------------------------------------
# Worlds


def resolve_world(spec: str, start: Optional[Sequence[float]] = None, goal: Optional[Sequence[float]] = None,
                  goal_tolerance: float = 0.5, time_limit: float = 120.0,
                  skip_unsupported: bool = False) -> Tuple[World, Optional[str]]:
    """(World, file or None) for a world file, a NAME:SEED generator spec, a map_server YAML or a
    Gazebo SDF world (the last two with start and goal given)."""
    from twin.map_server import load_map_world
    from twin.sdf import is_sdf_path, load_sdf_world
    from twin.world import WorldError, load_world

    if not os.path.exists(spec):
        m = _SPEC.match(spec)
        if m is None:
            raise WorldError(spec, "(file)", "no such file (nor a generator spec like scenario1:7)")
        from twin.generators import GENERATORS, generate

        if m.group(1) not in GENERATORS:
            raise InputError("{}: unknown generator {!r} (expected {})".format(spec, m.group(1),
                                                                              " | ".join(GENERATORS)))
        return generate(m.group(1), v.check_seed(int(m.group(2)), f"{spec}: seed")), None
    if spec.lower().endswith((".yaml", ".yml")) and _is_map_yaml(spec):
        if start is None or goal is None:
            raise InputError(f"{spec}: a map_server map needs --start X Y YAW and --goal X Y")
        return load_map_world(spec, start, goal, goal_tolerance, time_limit), spec
    if is_sdf_path(spec):
        if start is None or goal is None:
            raise InputError(f"{spec}: a Gazebo SDF world needs --start X Y YAW and --goal X Y")
        return load_sdf_world(spec, start, goal, goal_tolerance, time_limit, skip_unsupported=skip_unsupported), spec
    if start is not None or goal is not None:
        raise InputError("--start/--goal are for map_server maps and SDF worlds; a world file has its own")
    return load_world(spec), spec


def _is_map_yaml(path: str) -> bool:
    from twin.world import parse_yaml, read_text_file

    try:
        data = parse_yaml(read_text_file(path), path)
    except InputError:  # load_world reports the problem properly
        return False
    return isinstance(data, dict) and "image" in data and "resolution" in data


def _config(args) -> ClosedLoopConfig:
    """The run configuration of --stuck-time and --max-time (checked by their argparse types)."""
    cfg = ClosedLoopConfig()
    if args.stuck_time is not None:
        cfg = replace(cfg, stuck_time_s=args.stuck_time)
    if args.max_time is not None:
        cfg = replace(cfg, max_sim_time_s=args.max_time)
    return cfg


def output_folder(out: Optional[str], world: World, *parents: str) -> str:
    """--out, or runs/<parents>/<the world's name as a safe folder name>: a world file never picks a
    folder outside runs/. Checked for writability now, before the run."""
    if out is None:
        out = os.path.join("runs", *parents, v.safe_name(world.name))
    return v.check_out_dir(out, "output folder")


# ---------------------------------------------------------------------------------------------
# One run


def write_run(result: RunResult, out_dir: str, extra: Optional[Dict[str, Any]] = None) -> Dict[str, Any]:
    """result.json (`result.to_json()`, then the keys of `extra`) and path.png in `out_dir`, both
    written atomically; returns the JSON dict. result.json comes first, so that a picture that
    fails (logged) never loses the run."""
    from twin.plot import plot_run

    os.makedirs(out_dir, exist_ok=True)
    data = result.to_json()
    data.update(extra or {})
    write_json_atomic(os.path.join(out_dir, "result.json"), data)
    try:
        plot_run(result, os.path.join(out_dir, "path.png"))
    except Exception as exc:  # noqa: BLE001 - the result is written; the picture is a convenience
        log.error("%s: path.png not written (%s: %s); result.json is", out_dir, type(exc).__name__, exc)
    return data


def summary_line(data: Dict[str, Any]) -> str:
    return ("{world}: {outcome} in {sim_time_s:.1f} s ({planner}, {vehicle}, {tracker}), driven {path_length_m:.2f} m, "
            "min clearance {mc}, {replans} replans, {fallbacks} fallbacks, plan {p50:.2f}/{p99:.2f} ms p50/p99, "
            "RTF {real_time_factor:.1f}x").format(
                mc="-" if data["min_clearance_m"] is None else "{:.3f} m".format(data["min_clearance_m"]),
                p50=data["plan_latency_ms"]["p50"], p99=data["plan_latency_ms"]["p99"], **data)


def with_grid_size(world, sectors: Optional[int], rings: Optional[int]):
    """`world` with the planner's grid size set where given (the command line over the world file)."""
    if sectors is None and rings is None:
        return world
    from smartbsp.grid import GridSpec
    from twin.world import SensorOverride

    s = world.sensor or SensorOverride()
    size = {"sectors": s.sectors if sectors is None else sectors, "rings": s.rings if rings is None else rings}
    try:
        GridSpec(**{k: v for k, v in size.items() if v is not None})
    except ValueError as exc:
        raise InputError(f"--sectors/--rings: {exc}") from None
    return replace(world, sensor=replace(s, **size))


def _run_one(args) -> int:
    has_display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    if args.gui and sys.platform.startswith("linux") and not has_display:
        # PyBullet's GUI would print "cannot connect to X server" and end the process itself
        raise InputError("--gui needs a display (DISPLAY is not set); run headless without --gui")
    world, source = resolve_world(args.world, args.start, args.goal, args.goal_tolerance, args.time_limit,
                                  args.skip_unsupported)
    world = with_grid_size(world, args.sectors, args.rings)
    out = output_folder(args.out, world)
    result = run_closed_loop(world, args.planner, args.models, args.vehicle, args.tracker, args.seed, args.gui,
                             _config(args), world_file=source, log_path=log_path_for(args, out))
    data = write_run(result, out)
    log.info("%s -> %s", summary_line(data), out)
    return 0 if result.reached else 1


# ---------------------------------------------------------------------------------------------
# Sweep


@dataclass(frozen=True)
class SweepTask:
    """One run of a sweep: everything a worker (a process or a Ray task) needs, picklable."""

    world: str  # a resolve_world spec: NAME:SEED, or a world / map / SDF file
    seed: int  # LiDAR noise seed
    planner: str
    models: Optional[str]
    vehicle: Optional[str]
    tracker: Optional[str]
    config: ClosedLoopConfig
    out_dir: str
    start: Optional[Tuple[float, float, float]] = None  # map and SDF worlds
    goal: Optional[Tuple[float, float]] = None
    goal_tolerance: float = 0.5
    time_limit: float = 120.0
    skip_unsupported: bool = False
    extra: Tuple[Tuple[str, Any], ...] = ()  # added to result.json (e.g. BARN's world and optimal time)


def _worker_init(level: int) -> None:
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")


def sweep_task(task: SweepTask) -> Dict[str, Any]:
    """Run one sweep task in this process (its own physics client) and write its folder."""
    world, source = resolve_world(task.world, task.start, task.goal, task.goal_tolerance, task.time_limit,
                                  task.skip_unsupported)
    result = run_closed_loop(world, task.planner, task.models, task.vehicle, task.tracker, seed=task.seed,
                             config=task.config, world_file=source)
    return write_run(result, task.out_dir, dict(task.extra))


def _indexed_task(item: Tuple[int, SweepTask]) -> Tuple[int, Dict[str, Any]]:
    return item[0], sweep_task(item[1])


def _read_result(path: str) -> Optional[Dict[str, Any]]:
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except (OSError, ValueError):
        return None


ENGINES = ("local", "ray")


def add_engine_arguments(p) -> None:
    p.add_argument("--jobs", type=v.integer(1, 256), default=1,
                   help="parallel runs: local processes, or the CPUs of a local Ray runtime (default 1)")
    p.add_argument("--engine", choices=ENGINES, default="local",
                   help="local: a process pool on this machine (default); ray: one Ray task per run")
    p.add_argument("--address", metavar="ADDR",
                   help="--engine ray: an existing Ray cluster (e.g. ray://head:10001 or auto); "
                        "default: start a local Ray runtime")


def run_tasks(tasks: Sequence[SweepTask], jobs: int = 1, engine: str = "local", address: Optional[str] = None,
              desc: str = "runs") -> List[Dict[str, Any]]:
    """Every task's result.json dict, in task order. A task whose out_dir already holds a
    result.json is read, not run again (an interrupted sweep resumes, on either engine); the rest
    run on `engine` with a progress bar, each writing its folder as it finishes."""
    from tqdm import tqdm

    if jobs < 1:
        raise InputError(f"--jobs must be >= 1, got {jobs}")
    if engine not in ENGINES:
        raise InputError("--engine: expected {}, got {!r}".format(" | ".join(ENGINES), engine))
    if address is not None and engine != "ray":
        raise InputError("--address is for --engine ray")
    results: List[Optional[Dict[str, Any]]] = [_read_result(os.path.join(t.out_dir, "result.json")) for t in tasks]
    todo = [i for i, r in enumerate(results) if r is None]
    if len(todo) < len(tasks):
        log.info("%s: %d of %d runs already finished, skipped", desc, len(tasks) - len(todo), len(tasks))
    bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc=desc, unit="run")
    try:
        if engine == "ray":
            from twin.ray_engine import run_on_ray

            for i, data in run_on_ray(sweep_task, [tasks[i] for i in todo], todo, jobs, address):
                results[i] = data
                bar.update(1)
        elif jobs == 1 or len(todo) <= 1:
            for i in todo:
                results[i] = sweep_task(tasks[i])
                bar.update(1)
        else:
            ctx = multiprocessing.get_context("spawn")
            with ctx.Pool(min(jobs, len(todo)), initializer=_worker_init, initargs=(logging.WARNING,)) as pool:
                for i, data in pool.imap_unordered(_indexed_task, [(i, tasks[i]) for i in todo]):
                    results[i] = data
                    bar.update(1)
    finally:
        bar.close()
    return results  # type: ignore[return-value]


def _check_models(models: Optional[str], planners: Sequence[str], world: World) -> Optional[str]:
    """Load the actors once here (a bad folder fails now, in one line, not in every worker);
    returns how the summary names the folder."""
    if "smartbsp" not in planners:
        return models
    from deploy.stack import load_actors_once, models_label
    from twin.closed_loop import planner_spec

    actors = load_actors_once(models, planner_spec(world))
    return models if models is not None else models_label(actors.folder)


def _sweep(args) -> int:
    from twin.generators import GENERATORS

    if (args.generator is None) == (not args.world):
        raise InputError("give either --generator NAME or --world WORLD (repeatable)")
    if args.generator is not None and args.generator not in GENERATORS:
        raise InputError("--generator: expected {}, got {!r}".format(" | ".join(GENERATORS), args.generator))
    if args.worlds < 1:
        raise InputError("--worlds must be >= 1")
    planners = list(dict.fromkeys(args.planner or ["smartbsp"]))
    cfg = _config(args)
    if args.generator is not None:
        specs = [f"{args.generator}:{args.seed + i}" for i in range(args.worlds)]
        seeds = [args.seed + i for i in range(args.worlds)]
        over: Dict[str, Any] = {}
    else:
        specs, seeds = list(args.world), [args.seed] * len(args.world)
        over = {"start": tuple(args.start) if args.start else None, "goal": tuple(args.goal) if args.goal else None,
                "goal_tolerance": args.goal_tolerance, "time_limit": args.time_limit,
                "skip_unsupported": args.skip_unsupported}
    if args.generator is not None and args.seed + args.worlds - 1 > v.MAX_SEED:
        raise InputError(f"--seed + --worlds: the last world's seed {args.seed + args.worlds - 1} is above "
                         f"{v.MAX_SEED}")
    worlds = [resolve_world(spec, **over)[0] if args.world else None for spec in specs]  # bad files fail now
    first = worlds[0] if args.world else resolve_world(specs[0])[0]
    models = _check_models(args.models, planners, first)
    names = [w.name for w in worlds] if args.world else [f"{args.generator}_seed{s}" for s in seeds]
    if len(set(names)) < len(names):
        raise InputError("--world: two worlds have the same name ({})".format(", ".join(names)))
    check_sweep_config(args.out, sweep_config(args))  # last of the checks: it writes OUT/sweep.json
    t0 = time.perf_counter()
    tasks = [SweepTask(spec, seed, planner, args.models, args.vehicle, args.tracker, cfg,
                       os.path.join(args.out, planner, name), **over)
             for planner in planners for spec, seed, name in zip(specs, seeds, names)]
    rows = run_tasks(tasks, args.jobs, args.engine, args.address, desc="sweep")
    results: Dict[str, Dict[str, Dict[str, Any]]] = {p: {} for p in planners}
    for task, data in zip(tasks, rows):
        results[task.planner][data["world"]] = data
    summary = summarize(results, names)
    summary.update({"generator": args.generator, "worlds": len(names), "seed": args.seed, "jobs": args.jobs,
                    "engine": args.engine, "models": models, "tracker": args.tracker, "vehicle": args.vehicle,
                    "world_files": list(args.world) if args.world else None,
                    "wall_time_s": round(time.perf_counter() - t0, 1)})
    write_json_atomic(os.path.join(args.out, "summary.json"), summary)
    md = summary_markdown(summary)
    write_text_atomic(os.path.join(args.out, "summary.md"), md)
    for line in md.splitlines():
        log.info("%s", line)
    return 0


# the options a sweep's runs depend on (not --worlds, --jobs or --planner: more worlds, more
# processes or another planner's folder leave each finished run valid)
_SWEEP_OPTIONS = {"generator": "--generator", "world": "--world", "seed": "--seed", "models": "--models",
                  "vehicle": "--vehicle", "tracker": "--tracker", "max_time": "--max-time",
                  "stuck_time": "--stuck-time"}


def sweep_config(args) -> Dict[str, Any]:
    models = None if args.models is None else os.path.abspath(args.models)
    return {"generator": args.generator, "seed": args.seed, "models": models, "vehicle": args.vehicle,
            "tracker": args.tracker, "max_time": args.max_time, "stuck_time": args.stuck_time,
            "world": [os.path.abspath(w) if os.path.exists(w) else w for w in args.world] if args.world else None}


def check_sweep_config(out: str, config: Dict[str, Any]) -> None:
    """Resume only a sweep made with the same options: OUT/sweep.json holds them (written here for a
    new sweep). Refused, naming the first option that differs, when they differ, and for a folder
    that has runs but no sweep.json (made before it was kept)."""
    path = os.path.join(out, SWEEP_CONFIG)
    stored = _read_result(path)
    if stored is None:
        if os.path.exists(path) or any(os.path.isfile(os.path.join(out, p, n, "result.json"))
                                       for p in PLANNERS if os.path.isdir(os.path.join(out, p))
                                       for n in os.listdir(os.path.join(out, p))):
            raise InputError(f"{out}: holds sweep runs but no readable {SWEEP_CONFIG} with the options they were "
                             "made with; use another --out")
        write_json_atomic(path, {"format": SWEEP_FORMAT, "config": config})
        return
    old = stored.get("config") if isinstance(stored, dict) and stored.get("format") == SWEEP_FORMAT else None
    if not isinstance(old, dict):
        raise InputError(f"{path}: not a {SWEEP_FORMAT} file; use another --out")
    for key, option in _SWEEP_OPTIONS.items():
        if old.get(key) != config[key]:
            raise InputError(f"{out}: its runs were made with {option} {_option_text(old.get(key))}, this sweep "
                             f"asks for {option} {_option_text(config[key])}; use another --out, or the same "
                             f"options to resume")


def _option_text(value) -> str:
    return "(not given)" if value is None else str(value)


def _mean(xs: List[float]) -> Optional[float]:
    xs = [x for x in xs if x is not None]
    return round(sum(xs) / len(xs), 4) if xs else None


def summarize(results: Dict[str, Dict[str, Dict[str, Any]]], names: Sequence[str]) -> Dict[str, Any]:
    """Per planner: counts of each outcome, success rate (reached with no collision), and means.
    Path length and curvature are means over successful runs (a short failed run would flatter them);
    latency figures are the means over runs of each run's p50 and p99; RTF the mean over all runs."""
    out: Dict[str, Any] = {"planners": {}}
    for planner, by_world in results.items():
        runs = [by_world[n] for n in names if n in by_world]
        ok = [r for r in runs if r["reached"] and not r["collided"]]
        out["planners"][planner] = {
            "runs": len(runs), "success": len(ok), "success_rate": round(len(ok) / len(runs), 4) if runs else None,
            "collisions": sum(r["outcome"] == "collision" for r in runs),
            "timeouts": sum(r["outcome"] == "timeout" for r in runs),
            "stuck": sum(r["outcome"] == "stuck" for r in runs),
            "mean_path_length_m": _mean([r["path_length_m"] for r in ok]),
            "mean_abs_curvature": _mean([r["mean_abs_curvature"] for r in ok]),
            "mean_min_clearance_m": _mean([r["min_clearance_m"] for r in ok]),
            "mean_sim_time_s": _mean([r["sim_time_s"] for r in ok]),
            "plan_latency_ms": {"p50": _mean([r["plan_latency_ms"]["p50"] for r in runs]),
                                "p99": _mean([r["plan_latency_ms"]["p99"] for r in runs])},
            "mean_fallbacks": _mean([r["fallbacks"] for r in runs]),
            "mean_real_time_factor": _mean([r["real_time_factor"] for r in runs]),
            "failures": {r["world"]: r["outcome"] for r in runs if not (r["reached"] and not r["collided"])},
        }
    return out


def summary_markdown(summary: Dict[str, Any]) -> str:
    planners = list(summary["planners"])
    s = summary["planners"]

    def row(label, fn):
        return "| " + label + " | " + " | ".join(fn(s[p]) for p in planners) + " |"

    def num(x, fmt="{:.3f}"):
        return "-" if x is None else fmt.format(x)

    head = (f"Sweep: {summary.get('generator')} x {summary.get('worlds')} worlds from seed {summary.get('seed')}"
            if summary.get("generator") else "Sweep: {} (LiDAR seed {})".format(
                ", ".join(summary.get("world_files") or []), summary.get("seed")))
    lines = [head,
             "", "| | " + " | ".join(planners) + " |", "| --- |" + " --- |" * len(planners),
             row("success (reached, no collision)", lambda r: "{} / {} ({:.1%})".format(
                 r["success"], r["runs"], r["success_rate"] or 0.0)),
             row("collisions", lambda r: str(r["collisions"])),
             row("timeouts", lambda r: str(r["timeouts"])),
             row("stuck", lambda r: str(r["stuck"])),
             row("mean path length (m, successes)", lambda r: num(r["mean_path_length_m"], "{:.2f}")),
             row("mean abs curvature (1/m, successes)", lambda r: num(r["mean_abs_curvature"])),
             row("mean min clearance (m, successes)", lambda r: num(r["mean_min_clearance_m"])),
             row("mean time (s, successes)", lambda r: num(r["mean_sim_time_s"], "{:.1f}")),
             row("plan latency p50 / p99 (ms)", lambda r: "{} / {}".format(
                 num(r["plan_latency_ms"]["p50"], "{:.2f}"), num(r["plan_latency_ms"]["p99"], "{:.2f}"))),
             row("mean fallbacks per run", lambda r: num(r["mean_fallbacks"], "{:.1f}")),
             row("mean real-time factor", lambda r: num(r["mean_real_time_factor"], "{:.1f}x")),
             ""]
    for p in planners:
        fails = s[p]["failures"]
        if fails:
            lines.append("{} failures: {}".format(p, ", ".join(f"{w} ({o})" for w, o in sorted(fails.items()))))
    return "\n".join(lines) + "\n"
