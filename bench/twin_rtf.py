"""Headless real-time factor of the twin on one core: JetRacer + 360-beam LiDAR at 10 Hz.

Prints the figures (physics only, physics + LiDAR, the whole closed loop with planning, and the
per-part costs: physics, ray casting, navigator with planning, the rest) for the scenario 1 world,
then the same for a BARN world (about 200 cylinders; the challenge's protocol, the JetRacer and the
Jackal, closed loop capped at --barn-seconds) beside it, including the BARN world built with one
body per cylinder (as before the compound bodies) for the ratio. Run pinned to one core:

    taskset -c 0 /work/venv/bin/python bench/twin_rtf.py [--world twin/worlds/scenario1_seed0.json]
                                                         [--barn-world tests/data/barn/world_0.world]
"""
import argparse
import logging
import os
import platform
import time

import numpy as np

from smartbsp.lidar import LidarParams, lidar_for_vehicle
from smartbsp.vehicle import JETRACER
from twin.generators import shipped_world_path
from twin.sim import Twin, TwinConfig
from twin.world import load_world

log = logging.getLogger("bench.twin_rtf")
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def measure(world, sim_seconds: float, with_lidar: bool):
    lidar = lidar_for_vehicle(JETRACER, LidarParams(beams=360, rate_hz=10.0, range_noise_std_m=0.01))
    with Twin(world, TwinConfig(vehicle="jetracer", lidar=lidar), rng=np.random.default_rng(0)) as twin:
        twin.command(0.3, 0.3)  # a slow circle: wheels, steering and contacts all active
        t_phys = t_lidar = 0.0
        scans = 0
        ticks = int(round(sim_seconds * twin.timing.control_hz))
        wall0 = time.perf_counter()
        for _ in range(ticks):
            t0 = time.perf_counter()
            due = twin.step_control()
            t1 = time.perf_counter()
            t_phys += t1 - t0
            if with_lidar and due:
                twin.scan()
                scans += 1
                t_lidar += time.perf_counter() - t1
        wall = time.perf_counter() - wall0
        steps = twin.step_count
    return {"sim_s": steps * twin.timing.dt, "wall_s": wall, "steps": steps, "scans": scans,
            "physics_us_per_step": 1e6 * t_phys / steps,
            "lidar_ms_per_scan": 1e3 * t_lidar / scans if scans else float("nan"),
            "rtf": steps * twin.timing.dt / wall}


def measure_closed_loop(world, planner: str, vehicle=None, config=None):
    """The whole closed loop (twin.closed_loop, the deploy Navigator) on `world`, until it ends."""
    from twin.closed_loop import ClosedLoopConfig, run_closed_loop

    r = run_closed_loop(world, planner, vehicle=vehicle, config=config or ClosedLoopConfig())
    per_s = {k: 1e3 * v / r.sim_time_s for k, v in r.part_times_s.items()}
    return {"outcome": r.outcome, "sim_s": r.sim_time_s, "rtf": r.real_time_factor, "ms_per_sim_s": per_s,
            "plan_p50_ms": r.plan_latency_ms["p50"], "plan_p99_ms": r.plan_latency_ms["p99"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--world", default=shipped_world_path("scenario1", 0))
    parser.add_argument("--seconds", type=float, default=30.0, help="simulated seconds per run")
    parser.add_argument("--barn-world", default=os.path.join(REPO, "tests", "data", "barn", "world_0.world"),
                        help="a BARN world (default tests/data/barn/world_0.world); '' to skip")
    parser.add_argument("--barn-seconds", type=float, default=40.0, help="cap on a BARN closed loop (s)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per variant; the fastest is reported "
                        "(other processes on a shared machine only ever slow a run down)")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    world = load_world(args.world)
    affinity = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    log.info("machine: nproc=%d, cpus usable by this process=%s, CPU=%s", os.cpu_count(), affinity, cpu_model())
    log.info("world: %s (%d obstacles), %.0f s simulated, physics 250 Hz, control 50 Hz, LiDAR 360 beams 10 Hz",
             args.world, len(world.obstacles), args.seconds)
    from deploy.actors import DEFAULT_MODELS

    planners = ["exact"] + (["smartbsp"] if (DEFAULT_MODELS / "manifest.json").exists() else [])
    measure(world, 2.0, True)  # warm-up
    report(world, args, planners)
    if args.barn_world:
        from dataclasses import replace

        import twin.bullet_world as bullet_world
        from twin import barn
        from twin.closed_loop import ClosedLoopConfig
        from twin.sdf import load_sdf_world

        bw = load_sdf_world(args.barn_world, barn.START, barn.GOAL, barn.SUCCESS_RADIUS_M, barn.TIME_LIMIT_S)
        cfg = replace(ClosedLoopConfig(), stuck_time_s=barn.TIME_LIMIT_S + 1, max_sim_time_s=args.barn_seconds)
        log.info("")
        log.info("BARN world: %s (%d cylinders), the challenge's start and goal, closed loop capped at %.0f s",
                 args.barn_world, len(bw.obstacles), args.barn_seconds)
        saved = bullet_world.COMPOUND_ABOVE
        bullet_world.COMPOUND_ABOVE = 10 ** 9
        log.info("-- one body per cylinder (before):")
        report(bw, args, ["exact"], cfg, vehicles=("jetracer",))
        bullet_world.COMPOUND_ABOVE = saved
        log.info("-- compound bodies of 16 cylinders (now):")
        report(bw, args, planners, cfg, vehicles=("jetracer", "jackal"))


def report(world, args, planners, config=None, vehicles=(None,)) -> None:
    phys = max((measure(world, args.seconds, False) for _ in range(args.repeats)), key=lambda m: m["rtf"])
    full = max((measure(world, args.seconds, True) for _ in range(args.repeats)), key=lambda m: m["rtf"])
    log.info("physics only:      RTF %6.1fx  (%.1f us per 4 ms physics step incl. motor commands)",
             phys["rtf"], phys["physics_us_per_step"])
    log.info("physics + LiDAR:   RTF %6.1fx  (physics %.1f us/step, ray casting %.2f ms per 360-beam scan)",
             full["rtf"], full["physics_us_per_step"], full["lidar_ms_per_scan"])
    per_sim_s_phys = 250 * full["physics_us_per_step"] / 1e3
    per_sim_s_lidar = 10 * full["lidar_ms_per_scan"]
    log.info("cost per simulated second: physics %.1f ms, LiDAR %.1f ms", per_sim_s_phys, per_sim_s_lidar)
    for vehicle in vehicles:
        for planner in planners:
            loop = max((measure_closed_loop(world, planner, vehicle, config) for _ in range(args.repeats)),
                       key=lambda m: m["rtf"])
            c = loop["ms_per_sim_s"]
            log.info("closed loop (%s%s):  RTF %6.1fx  (%s after %.1f s; per simulated second: physics %.1f ms, "
                     "ray casting %.1f ms, navigator %.1f ms of which planning %.1f ms, other %.1f ms; "
                     "plan p50 %.2f ms, p99 %.2f ms)", planner, "" if vehicle is None else ", " + vehicle,
                     loop["rtf"], loop["outcome"], loop["sim_s"], c["physics"], c["lidar"], c["navigator"],
                     c["planning"], c["other"], loop["plan_p50_ms"], loop["plan_p99_ms"])

if __name__ == "__main__":
    main()
