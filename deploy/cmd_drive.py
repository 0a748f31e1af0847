"""Drive the car: LiDAR + Algorithm 1 (ONNX actors) + path tracker + motor bridge, to a goal.

The goal is given in metres relative to the car's pose at start (x forward, y left). Any error,
Ctrl-C or SIGTERM commands zero speed and centred steering before the program exits. The run is
logged to OUT/run.mcap (an MCAP file Foxglove opens; `smartbsp replay` plans it again; docs/logs.md).

Examples:
  smartbsp drive --bridge serial:///dev/ttyACM0 --lidar rplidar:///dev/ttyUSB0 --goal 3 0
  smartbsp drive --bridge can:socketcan:can0 --lidar udp://127.0.0.1:9500 --goal 2 1 --planner exact
"""
import dataclasses
import logging
import math
import os
import time

from smartbsp import validate as v
from smartbsp.vehicle import JETRACER

from .runlog import add_log_arguments, log_path_for

log = logging.getLogger("smartbsp.drive")


def add_arguments(parser):
    """Every value is checked here, while the arguments are parsed: a bad one exits with status 2
    before any port opens (docs/errors.md)."""
    from .bridge import check_bridge_spec
    from .lidar import check_scan_spec

    parser.add_argument("--bridge", required=True, metavar="SPEC", type=v.argtype(check_bridge_spec, name="spec"),
                        help="motor bridge: serial:///dev/ttyACM0, serial:socket://HOST:PORT, can:socketcan:can0, "
                             "can:slcan:/dev/ttyACM0, can:virtual:CH")
    parser.add_argument("--board-calibration", metavar="FILE", default=None,
                        help="serial bridge: this car's board parameters and steering coefficients (JSON: kp, ki, "
                             "kd, linear_correction, servo_bias, a, b, c, d; missing keys keep the vendor driver's "
                             "defaults), sent at every start (docs/protocols.md)")
    parser.add_argument("--lidar", required=True, metavar="SPEC", type=v.argtype(check_scan_spec, name="spec"),
                        help="scan source: rplidar:///dev/ttyUSB0, rplidar:socket://HOST:PORT, udp://127.0.0.1:PORT")
    parser.add_argument("--goal", required=True, nargs=2, type=v.COORDINATE, metavar=("X", "Y"),
                        help="goal in metres relative to the car at start (x forward, y left)")
    parser.add_argument("--planner", choices=["smartbsp", "exact"], default="smartbsp",
                        help="smartbsp: the ONNX actors (default); exact: score all 625 paths")
    parser.add_argument("--models", metavar="DIR",
                        help="models folder (default: the shipped models trained for --fov-deg/--range-m)")
    parser.add_argument("--providers", default="CPUExecutionProvider",
                        help="comma-separated onnxruntime providers, e.g. "
                             "TensorrtExecutionProvider,CUDAExecutionProvider")
    parser.add_argument("--tracker", choices=["pure_pursuit", "pid"], default="pure_pursuit",
                        help="path tracker (default pure_pursuit; pid: the paper's heading PID)")
    parser.add_argument("--speed", type=v.real(0.0, JETRACER.max_speed_mps, lo_open=True), default=0.3,
                        help=f"cruise speed, m/s, in (0, {JETRACER.max_speed_mps:g}] (default 0.3)")
    parser.add_argument("--fov-deg", type=v.FOV_DEG, default=100.0, help="planner field of view (default 100)")
    parser.add_argument("--range-m", type=v.POSITIVE, default=3.0, help="planner range (default 3.0)")
    parser.add_argument("--lidar-mount", nargs=3, type=v.real(-MAX_MOUNT, MAX_MOUNT), metavar=("X", "Y", "YAW_DEG"),
                        default=None,
                        help="LiDAR mount in the body frame (default: the JetRacer kit, 0.06 0 180)")
    parser.add_argument("--lidar-reconnect-timeout", type=v.NON_NEGATIVE, default=5.0, metavar="SECONDS",
                        help="rplidar: a port that fails, or sends nothing for 2 s, is reopened every 0.5 s "
                             "(the car stands still meanwhile); the run fails when no scan came for this long "
                             "(default 5; 0: at the first failure)")
    parser.add_argument("--replan-fraction", type=v.FRACTION, default=0.1,
                        help="replan after this fraction of the path, in (0, 1] (default 0.1)")
    parser.add_argument("--goal-tolerance", type=v.POSITIVE, default=0.3, help="metres, > 0 (default 0.3)")
    parser.add_argument("--time-limit", type=v.POSITIVE, default=300.0, help="seconds, > 0 (default 300)")
    parser.add_argument("--deskew", action="store_true",
                        help="move each point of a scan from the pose at its own sample time to the scan's pose "
                             "by the odometry (default off: it did not measurably help in HIL; docs/vehicle.md)")
    add_log_arguments(parser)
    parser.add_argument("--out", metavar="DIR", type=v.OUT_DIR,
                        help="run folder for the log (default runs/drive/<UTC start time>)")


MAX_MOUNT = 360.0  # |yaw| (deg) of --lidar-mount: within a turn either way
MAX_MOUNT_OFFSET_M = 1.0  # |x|, |y| of --lidar-mount: on the car (the JetRacer is 0.2 m long)


def build_stack(args):
    """(planner, tracker) of a drive's settings (parsed flags, or the ROS node's parameters under the
    same names): what `smartbsp drive` and `smartbsp ros` run (deploy/stack.py builds them)."""
    from smartbsp.errors import InputError
    from smartbsp.grid import GridSpec

    from .drive import DriveConfig
    from .stack import build_planner, build_tracker, navigator_config

    try:
        spec = GridSpec(fov_deg=args.fov_deg, range_m=args.range_m)
        navigator_config(JETRACER, (0.0, 0.0), args.goal_tolerance, args.replan_fraction)
        DriveConfig(time_limit_s=args.time_limit)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    providers = [p for p in args.providers.split(",") if p]
    if args.planner != "smartbsp":  # checked anyway: a bad argument is refused whatever the planner
        from .actors import check_providers

        check_providers(providers)
    planner = build_planner(args.planner, spec, JETRACER, args.models, providers=providers)
    return planner, build_tracker(args.tracker, JETRACER, args.speed)


def run(args) -> int:
    from smartbsp.errors import InputError

    from .bridge import load_board_calibration, make_bridge, sigterm_raises
    from .drive import DriveConfig, describe, drive
    from .lidar import RPLidarParams, make_scan_source
    from .stack import navigator_config

    mount = args.lidar_mount or (JETRACER.lidar_mount_x_m, JETRACER.lidar_mount_y_m,
                                 math.degrees(JETRACER.lidar_mount_yaw_rad))
    if max(abs(mount[0]), abs(mount[1])) > MAX_MOUNT_OFFSET_M:
        raise InputError(f"--lidar-mount: X and Y must be within {MAX_MOUNT_OFFSET_M:g} m of the rear axle, "
                         f"got {mount[0]:g} {mount[1]:g}")
    try:
        nav = navigator_config(JETRACER, mount[:2], args.goal_tolerance, args.replan_fraction, real_time=True)
        config = DriveConfig(time_limit_s=args.time_limit, lidar_offset_m=(mount[0], mount[1]), deskew=args.deskew)
        lidar_params = RPLidarParams(mount_yaw_rad=math.radians(mount[2]),
                                     reconnect_timeout_s=args.lidar_reconnect_timeout)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    calibration = load_board_calibration(args.board_calibration) if args.board_calibration else None
    planner, tracker = build_stack(args)
    scan_source = make_scan_source(args.lidar, lidar_params)
    out = args.out or os.path.join("runs", "drive", time.strftime("%Y%m%d-%H%M%S", time.gmtime()))
    log_path = log_path_for(args, out)
    if log_path is not None and not args.log:
        v.check_out_dir(out, "output folder")  # the default one too, before any port opens
    runlog = None
    if log_path is not None:
        from .runlog import RunLog

        runlog = RunLog(log_path, run={"command": "drive", "bridge": args.bridge, "lidar": args.lidar,
                                       "goal_rel": list(args.goal), "planner": args.planner, "models": args.models,
                                       "tracker": args.tracker, "speed_mps": args.speed},
                        vehicle=JETRACER, lidar_offset_m=(mount[0], mount[1]))
    bridge = make_bridge(args.bridge, JETRACER, calibration=calibration)
    result = None
    try:
        # the LiDAR first: a scan source that cannot open fails before the motor link is touched
        with sigterm_raises(), scan_source as scans, bridge:
            result = drive(bridge, scans, planner, tracker, args.goal, config, nav, runlog=runlog)
    finally:
        if runlog is not None:
            runlog.close(dataclasses.asdict(result) if result is not None else None)
    log.info("%s", describe(result))
    return 0 if result.outcome == "reached" else 1
