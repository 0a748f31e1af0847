"""Hardware in the loop: the car's drive loop drives the twin over the car's own wire protocols.

  smartbsp hil WORLD [--bridge serial|can] [--models DIR] [--planner smartbsp|exact]
                     [--tracker pure_pursuit|pid] [--speed V] [--max-time T] [--stuck-time T] [--out DIR]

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
OUT/result.json (the keys of `twin run` plus HIL extras, docs/twin.md) and OUT/path.png; OUT
defaults to runs/hil/<world name>. Exit status: 0 reached, 1 not reached (or the rig failed),
2 invalid input. The car always ends stopped: zero speed, centred steering.

WORLD is a world file (.json/.yaml), a generator spec NAME:SEED, or a map_server YAML or Gazebo
SDF world (.world/.sdf) with --start X Y YAW --goal X Y. See docs/twin.md, "Hardware in the loop".
"""
import logging
import os

log = logging.getLogger("smartbsp.hil")


def add_arguments(parser) -> None:
    from deploy.stack import PLANNERS, TRACKERS
    from twin.cmd_twin import WORLD_HELP, add_skip_unsupported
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
    parser.add_argument("--speed", type=float, default=d.speed_mps, help=f"cruise speed, m/s (default {d.speed_mps})")
    parser.add_argument("--max-time", type=float, help="cap on wall-clock seconds (below the world's time limit)")
    parser.add_argument("--stuck-time", type=float, default=d.stuck_time_s,
                        help="seconds without 0.05 m of progress that end a run as stuck (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="LiDAR noise seed (default 0)")
    parser.add_argument("--out", metavar="DIR", help="output folder (default runs/hil/<world name>)")
    parser.add_argument("--start", type=float, nargs=3, metavar=("X", "Y", "YAW"), help="start, map and SDF worlds")
    parser.add_argument("--goal", type=float, nargs=2, metavar=("X", "Y"), help="goal, map and SDF worlds")
    parser.add_argument("--goal-tolerance", type=float, default=0.5, help="map and SDF worlds: goal tolerance (m)")
    parser.add_argument("--time-limit", type=float, default=120.0, help="map and SDF worlds: time limit (s)")
    add_skip_unsupported(parser)


def run(args) -> int:
    from deploy.bridge import sigterm_raises
    from twin.cmd_twin import resolve_world, summary_line
    from twin.hil import HilConfig, HilError, hil_run, write_hil

    world, source = resolve_world(args.world, args.start, args.goal, args.goal_tolerance, args.time_limit,
                                  args.skip_unsupported)
    config = HilConfig(bridge=args.bridge, tracker=args.tracker, speed_mps=args.speed, max_time_s=args.max_time,
                       stuck_time_s=args.stuck_time)
    out = args.out or os.path.join("runs", "hil", world.name)
    try:
        with sigterm_raises():
            result = hil_run(world, args.models, args.planner, config, seed=args.seed, world_file=source)
    except HilError as exc:
        log.error("%s (the car was stopped)", exc)
        return 1
    except KeyboardInterrupt:
        log.warning("interrupted: the car was stopped, nothing written")
        return 1
    data = write_hil(result, out)
    log.info("HIL %s over %s -> %s", summary_line(data), data["bridge_spec"], out)
    return 0 if result.reached else 1
