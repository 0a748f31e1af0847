"""The planner as a ROS 1 node: the `smartbsp drive` stack (deploy.cmd_drive.build_stack: the same
Planner, models, tracker and Navigator) between ROS topics instead of a motor bridge and a LiDAR port.

In: `scan` (sensor_msgs/LaserScan, any frame tf places in the body frame), `odom`
(nav_msgs/Odometry; its child frame is the body frame), goals on `move_base_simple/goal`
(geometry_msgs/PoseStamped in any frame tf can bring into the odometry frame) or the `~goal`
parameter (x, y relative to the car where the node first hears odometry, like `drive --goal`).
Out: `cmd_vel` (geometry_msgs/Twist: linear.x the speed, angular.z the yaw rate v tan(delta) / L,
what Waveshare's jetracer_ros sends the motor board), `~path` (nav_msgs/Path, the planned path in
the odometry frame), `~markers` (visualization_msgs/MarkerArray: the grid, the actors' candidate
paths and the chosen one), `/diagnostics` (diagnostic_msgs/DiagnosticArray, once a second).

Time: control ticks run on ROS time (sim time under use_sim_time), so the node keeps pace with a
twin running faster than real time. A stream is stale when it is older than its timeout in ROS
time or in wall time: a simulator that dies stops the clock too, and then only the wall clock
notices. Stale odometry or scans, a tf that cannot place the scan, shutdown (SIGINT, SIGTERM)
and any error publish zero cmd_vel, as the drive loop commands the bridge to stop.
"""
import collections
import logging
import math
import threading
import time
from typing import Optional

import numpy as np

from smartbsp.errors import InputError
from smartbsp.vehicle import JETRACER, yaw_rate_from_steer

from .drive import goal_in_odometry_frame, pose_at
from .navigator import Navigator
from .ros import (
    grid_cell_outline,
    laser_to_body_points,
    log_to_rosout,
    quaternion_of_yaw,
    read_parameters,
    stale_for,
    yaw_of_quaternion,
)

log = logging.getLogger("smartbsp.ros")

POLL_S = 0.002  # wall-clock period of the loop that watches ROS time for the next control tick
DIAGNOSTICS_PERIOD_S = 1.0
STOP_CONNECT_WAIT_S = 0.5  # a final zero cmd_vel waits this long for a subscriber to connect


class PlannerNode:
    """One rospy node. `run()` blocks until shutdown; every way out of it publishes zero cmd_vel."""

    def __init__(self, rospy, ros_args):
        import tf2_ros
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped, Twist
        from nav_msgs.msg import Odometry, Path
        from sensor_msgs.msg import LaserScan
        from visualization_msgs.msg import MarkerArray

        self.rospy = rospy
        rospy.init_node("smartbsp", argv=["smartbsp"] + list(ros_args), disable_signals=True)
        log_to_rosout()
        self.cmd_pub = rospy.Publisher("cmd_vel", Twist, queue_size=1)
        self._lock = threading.Lock()
        self._odom = None  # (stamp, x, y, yaw, frame, child, wall time received)
        self._scan = None  # (message, wall time received)
        self._goal_msg = None
        self.params = None
        self.stack = None
        self.runlog = None
        self._log_decided = False  # the log opens once the LiDAR's mount is known (it records it)
        try:
            self.params = read_parameters(lambda name, default: rospy.get_param("~" + name, default))
            from .cmd_drive import build_stack

            self.stack = build_stack(self.params)  # checks every parameter, loads the models
        except InputError:
            self.stop("invalid parameters")
            raise
        except BaseException:
            self.stop("start-up failed")
            raise
        self.tf_buffer = tf2_ros.Buffer()
        self._tf_listener = tf2_ros.TransformListener(self.tf_buffer)
        self.path_pub = rospy.Publisher("~path", Path, queue_size=1, latch=True)
        self.marker_pub = rospy.Publisher("~markers", MarkerArray, queue_size=1)
        self.diag_pub = rospy.Publisher("/diagnostics", DiagnosticArray, queue_size=1)
        rospy.Subscriber("odom", Odometry, self._on_odom, queue_size=10)
        rospy.Subscriber("scan", LaserScan, self._on_scan, queue_size=1)
        rospy.Subscriber("move_base_simple/goal", PoseStamped, self._on_goal, queue_size=1)
        self.nav: Optional[Navigator] = None
        self.goal_odom = None  # the active goal in the odometry frame
        self.goal_started = None  # ROS time the active goal was taken
        self.lidar_mount = None  # (translation, rotation) of the scan frame in the body frame
        self.history = collections.deque(maxlen=max(2, int(math.ceil(2.0 * self.params.control_hz))))
        self.state = "waiting for odometry"
        self._param_goal_pending = self.params.goal is not None
        self._last_scan_stamp = None
        self._last_diag_wall = -math.inf

    # -- callbacks (rospy's threads): store, the loop decides -------------------------------------
    def _on_odom(self, msg):
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        sample = (msg.header.stamp.to_sec(), p.x, p.y, yaw_of_quaternion(q.x, q.y, q.z, q.w),
                  msg.header.frame_id, msg.child_frame_id, time.monotonic())
        with self._lock:
            self._odom = sample

    def _on_scan(self, msg):
        with self._lock:
            self._scan = (msg, time.monotonic())

    def _on_goal(self, msg):
        with self._lock:
            self._goal_msg = msg

    # -- commands --------------------------------------------------------------------------------
    def publish_command(self, speed: float, steer: float) -> None:
        from geometry_msgs.msg import Twist

        cmd = Twist()
        cmd.linear.x = float(speed)
        cmd.angular.z = float(yaw_rate_from_steer(speed, steer, JETRACER.wheelbase_m))
        self.cmd_pub.publish(cmd)

    def stop(self, why: str) -> None:
        """Zero cmd_vel now, waiting a moment for a subscriber when none is connected yet."""
        deadline = time.monotonic() + STOP_CONNECT_WAIT_S
        while self.cmd_pub.get_num_connections() == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        self.publish_command(0.0, 0.0)
        log.info("zero cmd_vel: %s", why)

    # -- the loop --------------------------------------------------------------------------------
    def run(self) -> None:
        rospy = self.rospy
        dt = 1.0 / self.params.control_hz
        next_tick = None
        last_tick = None
        last_stale_wall = -math.inf
        try:
            while not rospy.is_shutdown():
                time.sleep(POLL_S)
                wall = time.monotonic()
                now = rospy.get_time()
                stale = self._stale(now, wall)
                if stale is not None:
                    if self.state != stale:
                        log.warning("%s: the car is held stopped", stale)
                        self.state = stale
                    if wall - last_stale_wall >= dt:  # zero at the control rate, in wall time
                        self.publish_command(0.0, 0.0)
                        last_stale_wall = wall
                    self._diagnostics(wall, now)
                    next_tick = None
                    continue
                if next_tick is None or now < last_tick:  # (re)start, or the clock went back
                    next_tick, last_tick = now, now
                if now >= next_tick - 1e-6:  # a sim clock steps by whole ticks: no rounding misses
                    self._tick(now, max(now - last_tick, 0.0))
                    last_tick = now
                    next_tick = max(next_tick + dt, now)
                self._diagnostics(wall, now)
        finally:
            self.stop("shutdown")
            if self.runlog is not None:
                self.runlog.close()

    def _stale(self, now: float, wall: float) -> Optional[str]:
        """Why the car must stand still (no fresh odometry, or no fresh scan while driving), or None."""
        with self._lock:
            odom, scan = self._odom, self._scan
        p = self.params
        if odom is None:
            return "waiting for odometry"
        if stale_for(wall, odom[6], p.odom_timeout) or stale_for(now, odom[0], p.odom_timeout):
            return f"odometry stale (none for {p.odom_timeout:g} s)"
        if self.nav is not None:
            if scan is None:
                return "waiting for a scan"
            if stale_for(wall, scan[1], p.scan_timeout) or stale_for(now, scan[0].header.stamp.to_sec(),
                                                                      p.scan_timeout):
                return f"scan stale (none for {p.scan_timeout:g} s)"
        return None

    def _tick(self, now: float, dt: float) -> None:
        with self._lock:
            odom, scan_entry, goal_msg = self._odom, self._scan, self._goal_msg
            self._goal_msg = None
        stamp, x, y, yaw, odom_frame, child_frame = odom[:6]
        pose = (x, y, yaw)
        if not self.history or stamp != self.history[-1][0]:
            self.history.append((stamp, x, y, yaw))
        if self._param_goal_pending:
            self._param_goal_pending = False
            self._start_goal(goal_in_odometry_frame(pose, self.params.goal), now, "~goal")
        if goal_msg is not None:
            self._take_goal_message(goal_msg, odom_frame, now)
        if self.goal_odom is None:
            self.state = "idle (no goal)"
            return
        if now - self.goal_started > self.params.time_limit:
            log.warning("goal %.2f, %.2f not reached within %g s: abandoned", *self.goal_odom, self.params.time_limit)
            self._end_goal("time limit")
            return
        points = scan_pose = None
        base = self.params.base_frame or child_frame
        if scan_entry is not None and scan_entry[0].header.stamp.to_sec() != self._last_scan_stamp:
            msg = scan_entry[0]
            mount = self._mount(base, msg.header.frame_id)
            if mount is not None:
                self._last_scan_stamp = msg.header.stamp.to_sec()
                points = laser_to_body_points(msg.ranges, msg.angle_min, msg.angle_increment, msg.range_min,
                                              msg.range_max, *mount)
                scan_pose = pose_at(self.history, self._last_scan_stamp)
        if self.nav is None:
            if self.lidar_mount is None:
                self.state = f"waiting for tf from {base} to the scan's frame"
                return
            from .stack import navigator_config

            if not self._log_decided:
                self._log_decided = True
                self.runlog = self._open_runlog(self.lidar_mount[0][:2])
            planner, tracker = self.stack
            self.nav = Navigator(planner, tracker, self.goal_odom, navigator_config(
                JETRACER, self.lidar_mount[0][:2], self.params.goal_tolerance, self.params.replan_fraction,
                real_time=True))
        cmd = self.nav.update(pose, dt, points, scan_pose)
        if self.runlog is not None:
            self.runlog.tick(pose, cmd, self.nav, points, scan_pose, status={"state": self.state})
        if cmd.replanned and cmd.plan is not None:
            self._publish_plan(cmd.plan, scan_pose, odom_frame, stamp)
        if cmd.stop_reason == "goal":
            log.info("goal %.2f, %.2f reached", *self.goal_odom)
            self._end_goal("goal reached")
            return
        self.state = "driving" if cmd.stop_reason is None else f"stopped: {cmd.stop_reason}"
        self.publish_command(cmd.speed, cmd.steer)

    def _open_runlog(self, lidar_xy):
        """The run's MCAP log (deploy/runlog.py, as `drive` writes it; times are ROS time), or None
        with ~no_log. Its planner is the one the Navigators use, so every cycle is logged."""
        import os

        from .runlog import RunLog, log_path_for

        p = self.params
        out = p.out or os.path.join("runs", "ros", time.strftime("%Y%m%d-%H%M%S", time.gmtime()))
        path = log_path_for(p, out)
        if path is None:
            return None
        runlog = RunLog(path, run={"command": "ros", "goal_rel": list(p.goal) if p.goal else None,
                                   "planner": p.planner, "models": p.models, "tracker": p.tracker,
                                   "speed_mps": p.speed},
                        vehicle=JETRACER, lidar_offset_m=lidar_xy, clock_ns=lambda: int(self.rospy.get_time() * 1e9))
        planner, tracker = self.stack
        self.stack = (runlog.watch(planner), tracker)
        log.info("run log: %s", path)
        return runlog

    # -- goals -----------------------------------------------------------------------------------
    def _take_goal_message(self, msg, odom_frame: str, now: float) -> None:
        import tf2_ros

        frame = msg.header.frame_id or odom_frame
        try:
            tf = self.tf_buffer.lookup_transform(odom_frame, frame, self.rospy.Time(0))
        except (tf2_ros.LookupException, tf2_ros.ConnectivityException, tf2_ros.ExtrapolationException) as exc:
            log.error("goal in frame %r ignored: tf cannot bring it into %r (%s)", frame, odom_frame, exc)
            return
        t, q = tf.transform.translation, tf.transform.rotation
        p = np.array([msg.pose.position.x, msg.pose.position.y, msg.pose.position.z])
        goal = rotation_apply(q, p) + np.array([t.x, t.y, t.z])
        self._start_goal(goal[:2], now, f"move_base_simple/goal in {frame!r}")

    def _start_goal(self, goal_odom, now: float, source: str) -> None:
        self.goal_odom = (float(goal_odom[0]), float(goal_odom[1]))
        self.goal_started = now
        self.nav = None  # a fresh Navigator for the new goal, built at the next tick
        log.info("new goal from %s: %.2f, %.2f in the odometry frame", source, *self.goal_odom)

    def _end_goal(self, why: str) -> None:
        self.goal_odom = None
        self.nav = None
        self.state = f"idle ({why})"
        self.publish_command(0.0, 0.0)

    def _mount(self, base: str, laser: str):
        """(translation, rotation) of the scan frame in the body frame from tf, or None (logged)."""
        import tf2_ros

        try:
            tf = self.tf_buffer.lookup_transform(base, laser, self.rospy.Time(0))
        except (tf2_ros.LookupException, tf2_ros.ConnectivityException, tf2_ros.ExtrapolationException) as exc:
            log.warning("no tf from %r to %r yet (%s): the scan is not used", laser, base, exc)
            return None
        t, q = tf.transform.translation, tf.transform.rotation
        mount = ((t.x, t.y, t.z), (q.x, q.y, q.z, q.w))
        if self.lidar_mount is None:
            log.info("LiDAR frame %r in %r: x %.3f y %.3f m, yaw %.0f deg", laser, base, t.x, t.y,
                     math.degrees(yaw_of_quaternion(*mount[1])))
        self.lidar_mount = mount
        return mount

    # -- what the node shows ---------------------------------------------------------------------
    def _publish_plan(self, plan, scan_pose, odom_frame: str, stamp: float) -> None:
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Path

        header_stamp = self.rospy.Time.from_sec(stamp)
        frame_pose = self.nav.planning_pose(scan_pose if scan_pose is not None else self.history[-1][1:])
        if plan.ok:
            path = Path()
            path.header.frame_id, path.header.stamp = odom_frame, header_stamp
            for px, py in self.nav.path_world:
                ps = PoseStamped()
                ps.header = path.header
                ps.pose.position.x, ps.pose.position.y = float(px), float(py)
                ps.pose.orientation.w = 1.0
                path.poses.append(ps)
            self.path_pub.publish(path)
        self.marker_pub.publish(self._markers(plan, frame_pose, odom_frame, header_stamp))

    def _markers(self, plan, frame_pose, odom_frame: str, stamp):
        from geometry_msgs.msg import Point
        from std_msgs.msg import ColorRGBA
        from visualization_msgs.msg import Marker, MarkerArray

        def marker(ns, kind, mid, rgba, width=0.01):
            m = Marker()
            m.header.frame_id, m.header.stamp = odom_frame, stamp
            m.ns, m.id, m.type, m.action = ns, mid, kind, Marker.ADD
            m.pose.position.x, m.pose.position.y = frame_pose[0], frame_pose[1]
            qx, qy, qz, qw = quaternion_of_yaw(frame_pose[2])
            m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = qx, qy, qz, qw
            m.scale.x = width
            m.color = ColorRGBA(*rgba)
            return m

        clear = Marker()
        clear.action = Marker.DELETEALL
        out = MarkerArray(markers=[clear])
        spec = self.stack[0].config.spec
        cells = marker("grid", Marker.LINE_LIST, 0, (0.6, 0.6, 0.6, 0.8), 0.005)
        occupied = marker("grid_occupied", Marker.TRIANGLE_LIST, 0, (0.9, 0.1, 0.1, 0.5))
        occupied.scale.x = occupied.scale.y = occupied.scale.z = 1.0
        for row in range(plan.grid.shape[0]):
            for col in range(plan.grid.shape[1]):
                outline = grid_cell_outline(spec, row, col)
                for a, b in zip(outline, np.roll(outline, -1, axis=0)):
                    cells.points += [Point(a[0], a[1], 0.0), Point(b[0], b[1], 0.0)]
                if plan.grid[row, col] < 0.5:
                    for k in range(1, len(outline) - 1):  # a fan over the (convex) cell
                        occupied.points += [Point(v[0], v[1], 0.0) for v in (outline[0], outline[k], outline[k + 1])]
        out.markers.append(cells)
        if occupied.points:
            out.markers.append(occupied)
        for k, path in enumerate(plan.candidates if plan.candidates is not None else ()):
            m = marker("candidates", Marker.LINE_STRIP, k, (0.2, 0.4, 1.0, 0.6))
            m.points = [Point(float(px), float(py), 0.0) for px, py in path]
            out.markers.append(m)
        chosen = marker("chosen", Marker.LINE_STRIP, 0, (0.1, 0.9, 0.1, 1.0) if plan.ok else (0.9, 0.1, 0.1, 1.0),
                        0.02)
        chosen.points = [Point(float(px), float(py), 0.0) for px, py in plan.path]
        out.markers.append(chosen)
        return out

    def _diagnostics(self, wall: float, now: float) -> None:
        if wall - self._last_diag_wall < DIAGNOSTICS_PERIOD_S:
            return
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        self._last_diag_wall = wall
        planner = self.stack[0]
        status = DiagnosticStatus(name="smartbsp: planner", hardware_id="smartbsp", message=self.state)
        stale = self.state.startswith(("odometry stale", "scan stale", "waiting for a scan"))
        status.level = DiagnosticStatus.ERROR if stale else (
            DiagnosticStatus.WARN if self.state.startswith("stopped") else DiagnosticStatus.OK)
        values = {"planner": self.params.planner, "cycles": planner.stats.cycles,
                  "fallbacks": planner.stats.fallbacks, "safety_stops": planner.stats.safety_stops,
                  "blocked": planner.stats.by_source["blocked"]}
        if self.nav is not None:
            values["replans"] = self.nav.replans
            values["recoveries"] = self.nav.recoveries
            if self.nav.plan_latencies_s:
                values["plan_latency_ms_p50"] = round(1e3 * float(np.median(self.nav.plan_latencies_s)), 3)
            if self.history:
                values["distance_to_goal_m"] = round(self.nav.distance_to_goal(self.history[-1][1:]), 3)
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.rospy.Time.from_sec(now)
        self.diag_pub.publish(msg)


def rotation_apply(q, p: np.ndarray) -> np.ndarray:
    """A geometry_msgs Quaternion applied to a 3-vector."""
    from .ros import rotation_matrix

    return rotation_matrix(q.x, q.y, q.z, q.w) @ p
