"""`smartbsp twin barn`: the BARN benchmark's worlds under the challenge's protocol (twin/barn.py).

  smartbsp twin barn --dir DIR [--worlds 0,6,12|all] [--runs N [--range-noise M]] [--planner smartbsp|exact ...]
                     [--vehicle jetracer|jackal|diffdrive] [--models DIR] [--jobs N]
                     [--engine local|ray] [--json FILE] [--out DIR]

Each run writes OUT/<planner>/world_K_run_R/result.json and path.png as it finishes (re-running
skips finished runs, on either engine), then OUT/barn.json (or --json FILE) and barn.md beside it: per
world and mean over worlds, the challenge's columns (success, collision, timeout, time, metric)
and this project's (min clearance, blocked plans, recoveries), with the sensor that ran.
OUT defaults to runs/barn/<vehicle>. See docs/twin.md, "BARN".
"""
import logging
import os
import time
from dataclasses import replace
from typing import Any, Dict, List

from deploy.stack import PLANNERS, TRACKERS
from smartbsp import validate as v
from smartbsp.errors import InputError
from smartbsp.files import write_json_atomic, write_text_atomic
from smartbsp.lidar import lidar_for_vehicle
from smartbsp.vehicle import VEHICLES as VEHICLE_PARAMS
from twin import barn
from twin.closed_loop import ClosedLoopConfig
from twin.world import VEHICLES

log = logging.getLogger("smartbsp.twin")


def add_barn_arguments(p) -> None:
    from twin.cmd_twin import add_engine_arguments

    p.add_argument("--dir", required=True, metavar="DIR",
                   help="the BARN worlds: world_K.world and path_files/path_K.npy")
    p.add_argument("--worlds", default="all", help="'all' (the 50 test worlds 0, 6, ..., 294) or e.g. 0,6,12")
    p.add_argument("--runs", type=v.integer(1, 1000), default=1,
                   help="runs per world (LiDAR noise seeds 0..N-1; default 1). The twin is deterministic: "
                        "without --range-noise the runs of a world are the same run")
    p.add_argument("--range-noise", type=v.real(0.0, 0.5), default=0.0, metavar="M",
                   help="Gaussian range noise of the LiDAR, standard deviation in m (default 0: exact ranges; "
                        "the RPLIDAR A1's datasheet gives about 1%% of the range)")
    p.add_argument("--planner", action="append", choices=PLANNERS,
                   help="planner; repeat to run several (default smartbsp)")
    p.add_argument("--vehicle", choices=VEHICLES, default="jetracer", help="default jetracer")
    p.add_argument("--models", metavar="DIR",
                   help="ONNX models folder (default: the shipped models for the planner's grid)")
    p.add_argument("--tracker", choices=TRACKERS, default=None,
                   help="path tracker (default: the vehicle's, pure_pursuit for the JetRacer, pid for the robots)")
    p.add_argument("--max-time", type=v.POSITIVE,
                   help="cap on simulated seconds below the protocol's 100 s (a shortened run; for tests)")
    add_engine_arguments(p)
    p.add_argument("--json", metavar="FILE", help="summary JSON (default OUT/barn.json)")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/barn/<vehicle>)")


def run_barn(args) -> int:
    from twin.cmd_twin import SweepTask, _check_models, run_tasks

    worlds = barn.parse_worlds(args.worlds)
    if args.runs < 1:
        raise InputError(f"--runs must be >= 1, got {args.runs}")
    missing = [barn.world_path(args.dir, k) for k in worlds if not os.path.isfile(barn.world_path(args.dir, k))]
    if missing:
        raise InputError("{}: no such BARN world{} ({} of {})".format(
            ", ".join(missing[:3]) + (" ..." if len(missing) > 3 else ""), "s" if len(missing) > 1 else "",
            len(missing), len(worlds)))
    optimal = {k: barn.load_optimal_time_s(args.dir, k) for k in worlds}
    planners = list(dict.fromkeys(args.planner or ["smartbsp"]))
    # The protocol knows no "stuck": a run ends on collision, at the goal, or at 100 s.
    cfg = replace(ClosedLoopConfig(), stuck_time_s=barn.TIME_LIMIT_S + 1.0)
    if args.max_time is not None:
        if args.max_time <= 0:
            raise InputError(f"--max-time must be > 0, got {args.max_time}")
        log.warning("--max-time %g s: runs are cut short of the protocol's %g s limit", args.max_time,
                    barn.TIME_LIMIT_S)
        cfg = replace(cfg, max_sim_time_s=args.max_time)
    if args.range_noise > 0.0:
        lidar = lidar_for_vehicle(VEHICLE_PARAMS[args.vehicle])
        cfg = replace(cfg, lidar=replace(lidar, range_noise_std_m=args.range_noise))
    elif args.runs > 1:
        log.warning("--runs %d without --range-noise: the twin is deterministic, so the %d runs of each world "
                    "are the same run", args.runs, args.runs)
    out = args.out or os.path.join("runs", "barn", args.vehicle)
    models = _check_models(args.models, planners, barn.barn_world(args.dir, worlds[0]))
    tasks = [SweepTask(world=barn.world_path(args.dir, k), seed=r, planner=planner, models=args.models,
                       vehicle=args.vehicle, tracker=args.tracker, config=cfg,
                       out_dir=os.path.join(out, planner, f"world_{k}_run_{r}"), start=barn.START, goal=barn.GOAL,
                       goal_tolerance=barn.SUCCESS_RADIUS_M, time_limit=barn.TIME_LIMIT_S,
                       extra=(("barn_world", k), ("barn_run", r), ("optimal_time_s", round(optimal[k], 6))))
             for planner in planners for k in worlds for r in range(args.runs)]
    t0 = time.perf_counter()
    rows = run_tasks(tasks, args.jobs, args.engine, args.address, desc=f"barn {args.vehicle}")
    for task, data in zip(tasks, rows):
        if (data.get("vehicle"), data.get("planner")) != (args.vehicle, task.planner):
            raise InputError("{}: a finished run of vehicle {} / planner {} is in the way (use another --out)".format(
                os.path.join(task.out_dir, "result.json"), data.get("vehicle"), data.get("planner")))
    summary: Dict[str, Any] = {"format": "smartbsp.barn/1", "dir": args.dir, "worlds": worlds, "runs": args.runs,
                               "vehicle": args.vehicle, "tracker": args.tracker, "models": models,
                               "engine": args.engine, "jobs": args.jobs, "max_time_s": args.max_time,
                               "protocol": {"start": list(barn.START), "goal": list(barn.GOAL),
                                            "success_radius_m": barn.SUCCESS_RADIUS_M,
                                            "time_limit_s": barn.TIME_LIMIT_S,
                                            "optimal_speed_mps": barn.OPTIMAL_SPEED_MPS},
                               "planners": {}}
    md: List[str] = []
    for planner in planners:
        mine = [d for t, d in zip(tasks, rows) if t.planner == planner]
        sensors = {barn.sensor_text(d.get("sensor", {})) for d in mine}
        entry = {"planner": planner, "vehicle": args.vehicle, "sensor": mine[0].get("sensor", {}),
                 "sensor_text": "; ".join(sorted(sensors)), "table": barn.table(mine, worlds),
                 "runs": [{k: d[k] for k in ("barn_world", "barn_run", "outcome", "sim_time_s", "min_clearance_m",
                                             "blocked", "recoveries", "optimal_time_s", "sensor")} for d in mine]}
        summary["planners"][planner] = entry
        md.append(barn.markdown(entry))
    summary["wall_time_s"] = round(time.perf_counter() - t0, 1)
    json_path = args.json or os.path.join(out, "barn.json")
    write_json_atomic(json_path, summary)
    text = "\n".join(md)
    write_text_atomic(os.path.splitext(json_path)[0] + ".md", text)
    for line in text.splitlines():
        log.info("%s", line)
    return 0
