"""Headless real-time factor of the twin on one core: JetRacer + 360-beam LiDAR at 10 Hz.

Prints the figures (physics only, physics + LiDAR, the whole closed loop with planning, and the
per-part costs: physics, ray casting, navigator with planning, the rest). Run pinned to one core:

    taskset -c 0 /work/venv/bin/python bench/twin_rtf.py [--world twin/worlds/scenario1_seed0.json]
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


def measure_closed_loop(world, planner: str):
    """The whole closed loop (twin.closed_loop, the deploy Navigator) on `world`, until it ends."""
    from twin.closed_loop import run_closed_loop

    r = run_closed_loop(world, planner)
    per_s = {k: 1e3 * v / r.sim_time_s for k, v in r.part_times_s.items()}
    return {"outcome": r.outcome, "sim_s": r.sim_time_s, "rtf": r.real_time_factor, "ms_per_sim_s": per_s,
            "plan_p50_ms": r.plan_latency_ms["p50"], "plan_p99_ms": r.plan_latency_ms["p99"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--world", default=shipped_world_path("scenario1", 0))
    parser.add_argument("--seconds", type=float, default=30.0, help="simulated seconds per run")
    parser.add_argument("--repeats", type=int, default=3, help="runs per variant; the fastest is reported "
                        "(other processes on a shared machine only ever slow a run down)")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    world = load_world(args.world)
    affinity = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    log.info("machine: nproc=%d, cpus usable by this process=%s, CPU=%s", os.cpu_count(), affinity, cpu_model())
    log.info("world: %s (%d obstacles), %.0f s simulated, physics 250 Hz, control 50 Hz, LiDAR 360 beams 10 Hz",
             args.world, len(world.obstacles), args.seconds)
    measure(world, 2.0, True)  # warm-up
    phys = max((measure(world, args.seconds, False) for _ in range(args.repeats)), key=lambda m: m["rtf"])
    full = max((measure(world, args.seconds, True) for _ in range(args.repeats)), key=lambda m: m["rtf"])
    log.info("physics only:      RTF %6.1fx  (%.1f us per 4 ms physics step incl. motor commands)",
             phys["rtf"], phys["physics_us_per_step"])
    log.info("physics + LiDAR:   RTF %6.1fx  (physics %.1f us/step, ray casting %.2f ms per 360-beam scan)",
             full["rtf"], full["physics_us_per_step"], full["lidar_ms_per_scan"])
    per_sim_s_phys = 250 * full["physics_us_per_step"] / 1e3
    per_sim_s_lidar = 10 * full["lidar_ms_per_scan"]
    log.info("cost per simulated second: physics %.1f ms, LiDAR %.1f ms", per_sim_s_phys, per_sim_s_lidar)
    from deploy.actors import DEFAULT_MODELS

    planners = ["exact"] + (["smartbsp"] if (DEFAULT_MODELS / "manifest.json").exists() else [])
    for planner in planners:
        loop = max((measure_closed_loop(world, planner) for _ in range(args.repeats)), key=lambda m: m["rtf"])
        c = loop["ms_per_sim_s"]
        log.info("closed loop (%s):  RTF %6.1fx  (%s after %.1f s; per simulated second: physics %.1f ms, "
                 "ray casting %.1f ms, navigator %.1f ms of which planning %.1f ms, other %.1f ms; "
                 "plan p50 %.2f ms, p99 %.2f ms)", planner, loop["rtf"], loop["outcome"], loop["sim_s"],
                 c["physics"], c["lidar"], c["navigator"], c["planning"], c["other"], loop["plan_p50_ms"],
                 loop["plan_p99_ms"])


if __name__ == "__main__":
    main()
