"""Emulate the JetRacer's devices from the twin, for any client: an RPLIDAR, the serial board, the CAN board.

  smartbsp emulate DEVICE [DEVICE ...] [--world WORLD] [--link LINK ...] [--seed N]

DEVICE is rplidar, board (the Waveshare JetRacer serial board) or can-board (the CAN motor
controller); give several to emulate them on one twin (board and rplidar: the LiDAR sees the world
move as the board drives the car). The twin steps in real time: velocity frames from the client
drive its JetRacer, the RPLIDAR streams its ray-cast scans of WORLD from the car's pose (mounted
backwards, as on the Waveshare kit), the board reports the twin's odometry. Point rplidar_ros,
Slamtec's SDK (ultra_simple --channel --serial PORT 115200), the vendor's jetracer driver or your
own code at the printed ports. Each device's own watchdog stops the wheels when its client goes
quiet (1 s without commands).

--link, one per DEVICE in order (default pty for rplidar and board, tcp://127.0.0.1:0 for
can-board):
  pty | pty:PATH          a pseudo-terminal (PATH: a stable symlink to it, like udev's)
  tcp://127.0.0.1:PORT    a loopback TCP port (0: any free); rplidar and board: a raw byte stream
                          (pyserial socket://127.0.0.1:PORT); can-board: an slcan adapter
                          (python-can slcan on socket://127.0.0.1:PORT)
  URL                     rplidar and board: any pyserial URL or serial device (a USB-serial
                          adapter wired to the client); can-board: can:INTERFACE:CHANNEL, a
                          python-can bus (can:socketcan:vcan0)

Prints one line per device on stdout, "DEVICE URL" (URL: what the client opens), then runs until
SIGINT or SIGTERM, and exits 0 with the twin's car stopped. Exit 1 if the twin or an emulator
fails, 2 on invalid input. WORLD (default scenario1:0) is a world file, a generator spec
NAME:SEED, or a map_server YAML with --start X Y YAW. docs/twin.md, "Emulated devices".
"""
import logging
import signal
import sys
import threading
import time

log = logging.getLogger("smartbsp.emulate")


def add_arguments(parser) -> None:
    from smartbsp import validate as v
    from twin.emulate import DEVICES

    parser.add_argument("devices", nargs="+", choices=DEVICES, metavar="DEVICE",
                        help="rplidar | board | can-board (one or more, each once)")
    parser.add_argument("--world", default="scenario1:0",
                        help="world file, NAME:SEED generator spec, or map_server YAML (default scenario1:0)")
    parser.add_argument("--link", action="append", default=None, metavar="LINK",
                        help="pty, pty:PATH, tcp://127.0.0.1:PORT or a URL; one per DEVICE, in order")
    parser.add_argument("--seed", type=v.SEED, default=0, help="LiDAR noise seed (default 0)")
    parser.add_argument("--start", type=v.COORDINATE, nargs=3, metavar=("X", "Y", "YAW"), help="start pose, map worlds")
    parser.add_argument("--status-every", type=v.NON_NEGATIVE, default=5.0, metavar="SECONDS",
                        help="log the twin's pose and command this often (default 5; 0: never)")


def run(args) -> int:
    from smartbsp.errors import InputError
    from twin.cmd_twin import resolve_world
    from twin.emulate import DEFAULT_LINKS, EmulatorRig
    from twin.hil_rig import HilError

    links = args.link or []
    if len(links) > len(args.devices):
        raise InputError(f"{len(links)} --link for {len(args.devices)} device(s): give one per DEVICE, in order")
    links = links + [DEFAULT_LINKS[d] for d in args.devices[len(links):]]
    goal = None
    if args.start is not None:  # a map world needs a goal too; the client chooses where to drive
        goal = (args.start[0], args.start[1])
    world, _ = resolve_world(args.world, args.start, goal)
    done = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: done.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with EmulatorRig(world, list(zip(args.devices, links)), seed=args.seed) as rig:
            for ep in rig.endpoints:
                sys.stdout.write(f"{ep.device} {ep.url}\n")
                log.info("%s: open %s (smartbsp drive %s %s)", ep.device, ep.url,
                         "--lidar" if ep.device == "rplidar" else "--bridge", ep.spec)
            sys.stdout.flush()
            log.info("twin: world %s, car at %s; until SIGINT/SIGTERM", world.name, world.start)
            next_status = time.monotonic() + args.status_every
            while not done.wait(0.1):
                rig.check()
                if args.status_every > 0 and time.monotonic() >= next_status:
                    next_status += args.status_every
                    s = rig.hardware.state
                    log.info("twin t=%.1f s: pose (%.3f, %.3f, %.3f), speed %.2f m/s, command (%.2f m/s, %.3f rad)",
                             s.time_s, *s.pose, s.speed, *rig.hardware.board_command)
        log.info("stopped: the twin's car is at rest, every emulator closed")
        return 0
    except HilError as exc:
        log.error("%s", exc)
        return 1
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
