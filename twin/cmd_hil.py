"""Hardware in the loop: the car's drive loop drives the twin over the car's own wire protocols.

  smartbsp hil WORLD [--bridge serial|can] [--models DIR] [--planner smartbsp|exact]
                     [--tracker pure_pursuit|pid] [--speed V] [--max-time T] [--stuck-time T] [--out DIR]
                     [--log FILE | --no-log]
                     [--fault KIND[@T][:PARAM] ...]

What runs: the vehicle side is exactly what `smartbsp drive` runs on the Jetson (deploy.drive with
the real motor bridge and the real RPLIDAR driver, the ONNX actors or the exact planner); the
hardware side is the PyBullet twin, stepped in real time, playing the JetRacer through device
emulators on the same wire protocols:

  --bridge serial  the Waveshare JetRacer board (0xAA 0x55 frames) on a pseudo-terminal, like
                   /dev/ttyACM0: velocity frames set the twin's speed and steering, status frames
                   report the twin's odometry (default)
  --bridge can     the CAN motor controller (deploy/jetracer_can.dbc) behind an slcan USB-CAN
                   adapter on a loopback TCP port: HostCommand sets the twin, BoardStatus reports its
                   wheel speed and steering angle, from which the car integrates its own odometry
  LiDAR            an RPLIDAR A1 (SCAN protocol) on a second pseudo-terminal, streaming the twin's
                   ray-cast scans, mounted backwards as on the Waveshare kit

Everything runs on the wall clock, so a run takes as long as the drive (real_time_factor ~1).
The outcome is judged on the twin's ground truth, as in `smartbsp twin run` (collision, reached,
stuck, timeout after the world's time_limit or --max-time seconds of wall time). Writes
OUT/result.json (the keys of `twin run` plus HIL extras, docs/twin.md), OUT/path.png and the
vehicle side's MCAP log OUT/run.mcap (docs/logs.md); OUT defaults to runs/hil/<world name>.
Exit status: 0 reached, 1 not reached (or the rig failed),
2 invalid input. The car always ends stopped: zero speed, centred steering.

--fault injects a fault T seconds into the run (default 1 s; repeatable) where a real one would
happen: on the emulated devices and their links, on the twin's world, or on the drive process
(kill-drive runs the drive loop as a `smartbsp drive` process of its own). result.json then lists,
per fault, when it was injected, when the car noticed, when the twin's wheels reached zero speed
and whether the car drove on (docs/faults.md has the kinds and the watchdog bounding each):
{kinds}

WORLD is a world file (.json/.yaml), a generator spec NAME:SEED, or a map_server YAML or Gazebo
SDF world (.world/.sdf) with --start X Y YAW --goal X Y. See docs/twin.md, "Hardware in the loop".
"""
import logging

log = logging.getLogger("smartbsp.hil")


def _fault_lines() -> str:
    from twin.faults import KINDS

    return "\n".join(f"  {k.name:<17}{(':' + k.param) if k.param else '':<12} {k.what}" for k in KINDS.values())


__doc__ = __doc__.replace("{kinds}", _fault_lines())


def _fault(text: str):
    import argparse

    from smartbsp.errors import InputError
    from twin.faults import parse_fault

    try:
        return parse_fault(text)
    except InputError as exc:  # argparse shows this message (its own for a ValueError would hide it)
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_arguments(parser) -> None:
    """Every value is checked here, as the arguments are parsed: a bad one exits with status 2
    before the twin starts or any port opens."""
    from deploy.runlog import add_log_arguments
    from deploy.stack import PLANNERS, TRACKERS
    from smartbsp import validate as v
    from smartbsp.vehicle import JETRACER
    from twin.cmd_twin import WORLD_HELP, add_map_world_arguments
    from twin.hil import BRIDGES, HilConfig

    d = HilConfig()
    parser.add_argument("world", metavar="WORLD", help=WORLD_HELP)
    parser.add_argument("--bridge", choices=BRIDGES, default=d.bridge,
                        help="motor link: serial (JetRacer board, 0xAA55 on a pty; default) or can (slcan over TCP)")
    parser.add_argument("--models", metavar="DIR",
                        help="ONNX models folder (default: the shipped models for the world's sensor)")
    parser.add_argument("--planner", choices=PLANNERS, default="smartbsp", help="default smartbsp")
    parser.add_argument("--tracker", choices=TRACKERS, default=d.tracker,
                        help=f"path tracker (default {d.tracker}, as `smartbsp drive`)")
    parser.add_argument("--speed", type=v.real(0.0, JETRACER.max_speed_mps, lo_open=True), default=d.speed_mps,
                        help=f"cruise speed, m/s, in (0, {JETRACER.max_speed_mps:g}] (default {d.speed_mps})")
    parser.add_argument("--max-time", type=v.POSITIVE, help="cap on wall-clock seconds (below the world's time limit)")
    parser.add_argument("--stuck-time", type=v.POSITIVE, default=d.stuck_time_s,
                        help="seconds without progress (0.05 m closer to the goal than ever, or ground not "
                             "covered before, 0.5 m cells) that end a run as stuck (default 10)")
    parser.add_argument("--seed", type=v.SEED, default=0, help="LiDAR noise seed (default 0)")
    parser.add_argument("--out", metavar="DIR", type=v.OUT_DIR,
                        help="output folder (default runs/hil/<world name>, made a safe folder name)")
    add_map_world_arguments(parser)
    add_log_arguments(parser)
    parser.add_argument("--deskew", action="store_true",
                        help="the drive loop de-skews its scans (default off, as `smartbsp drive`; docs/vehicle.md)")
    parser.add_argument("--end-when-settled", type=v.POSITIVE, metavar="SECONDS",
                        help="end the run (as a timeout) SECONDS after every fault has settled: the car stopped "
                             "and, where the fault goes away, drove again (docs/faults.md)")
    parser.add_argument("--fault", dest="faults", action="append", type=_fault, default=[],
                        metavar="KIND[@T][:PARAM]",
                        help="inject a fault at T s into the run (default 1; repeatable); kinds above")


def run(args) -> int:
    from deploy.bridge import sigterm_raises
    from deploy.runlog import log_path_for
    from twin.cmd_twin import output_folder, resolve_world, summary_line
    from twin.hil import HilConfig, hil_run, write_hil
    from twin.hil_rig import HilError

    world, source = resolve_world(args.world, args.start, args.goal, args.goal_tolerance, args.time_limit,
                                  args.skip_unsupported)
    config = HilConfig(bridge=args.bridge, tracker=args.tracker, speed_mps=args.speed, max_time_s=args.max_time,
                       stuck_time_s=args.stuck_time, faults=tuple(args.faults), deskew=args.deskew,
                       end_when_settled_s=args.end_when_settled)
    out = output_folder(args.out, world, "hil")
    try:
        with sigterm_raises():
            result = hil_run(world, args.models, args.planner, config, seed=args.seed, world_file=source,
                             log_path=log_path_for(args, out))
    except HilError as exc:
        log.error("%s (the car was stopped)", exc)
        return 1
    except KeyboardInterrupt:
        log.warning("interrupted: the car was stopped, nothing written")
        return 1
    data = write_hil(result, out)
    log.info("HIL %s over %s -> %s", summary_line(data), data["bridge_spec"], out)
    return 0 if result.reached else 1
