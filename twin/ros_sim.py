"""The twin as a ROS 1 simulator (`smartbsp twin ros WORLD`): the PyBullet car and its LiDAR on the
topics a JetRacer with jetracer_ros and rplidar_ros has, on simulated time.

Publishes `/clock` (rosgraph_msgs/Clock, one per control tick; sets `/use_sim_time` true, so start
the other nodes after it), `odom` (nav_msgs/Odometry at the control rate, odom -> base_footprint,
starting at zero like the car's), `scan` (sensor_msgs/LaserScan at the LiDAR rate, in laser_frame,
no return = +inf) and `/tf`: odom -> base_footprint with each odometry, and on `/tf_static` the
LiDAR mount (base_footprint -> laser_frame, yaw pi on the JetRacer kit: it faces backwards) and
map -> odom (the world's start pose, so world coordinates are the `map` frame). Subscribes
`cmd_vel` (geometry_msgs/Twist: linear.x speed, angular.z yaw rate, turned into the bicycle
steering angle for the JetRacer); a command older than 1 s of sim time stops the car, as
jetracer_ros does. Paced at `rate` x real time (0: as fast as it can).

Outcomes are logged (goal reached, collision, time limit); with `exit_on_outcome` the simulator
ends 1 s of sim time after the first one (so subscribers get the state that ended it) with status
0 (reached) or 1 (collision, time limit).
"""
import logging
import math
import time

import numpy as np

from deploy.ros import log_to_rosout, quaternion_of_yaw, ranges_for_message
from smartbsp.frames import to_child, wrap_angle
from smartbsp.vehicle import steer_from_yaw_rate
from twin.lidar import beam_angles
from twin.sim import Twin, TwinConfig
from twin.world import World

log = logging.getLogger("smartbsp.twin.ros")

CMD_TIMEOUT_S = 1.0  # jetracer_ros zeroes a command older than this
LINGER_S = 1.0  # with exit_on_outcome, sim time run on after the outcome so subscribers see it
FRAMES = {"map": "map", "odom": "odom", "base": "base_footprint", "laser": "laser_frame"}


def _transform(parent: str, child: str, stamp, x: float, y: float, z: float, yaw: float):
    from geometry_msgs.msg import TransformStamped

    t = TransformStamped()
    t.header.frame_id, t.header.stamp, t.child_frame_id = parent, stamp, child
    t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = x, y, z
    r = t.transform.rotation
    r.x, r.y, r.z, r.w = quaternion_of_yaw(yaw)
    return t


class RosTwin:
    """One ROS simulator node around a Twin; `run()` until shutdown or, with exit_on_outcome, an outcome."""

    def __init__(self, rospy, world: World, rate: float = 1.0, vehicle=None, seed: int = 0,
                 exit_on_outcome: bool = False, ros_args=()):
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import LaserScan
        from tf2_msgs.msg import TFMessage

        self.rospy, self.world, self.rate, self.exit_on_outcome = rospy, world, rate, exit_on_outcome
        self.twin = Twin(world, TwinConfig(vehicle=vehicle), rng=np.random.default_rng(seed))
        self.diffdrive = self.twin.vehicle.params.__class__.__name__ == "DiffDriveParams"
        rospy.set_param("/use_sim_time", True)
        rospy.init_node("smartbsp_twin", argv=["smartbsp_twin"] + list(ros_args), disable_signals=True)
        log_to_rosout()
        self.clock_pub = rospy.Publisher("/clock", Clock, queue_size=10)
        self.odom_pub = rospy.Publisher("odom", Odometry, queue_size=50)
        self.scan_pub = rospy.Publisher("scan", LaserScan, queue_size=10)
        self.tf_pub = rospy.Publisher("/tf", TFMessage, queue_size=50)
        self.tf_static_pub = rospy.Publisher("/tf_static", TFMessage, queue_size=1, latch=True)
        rospy.Subscriber("cmd_vel", Twist, self._on_cmd, queue_size=1)
        self._cmd = (0.0, 0.0, -math.inf)  # speed, yaw rate, sim time received
        self.start = tuple(world.start)

    def _on_cmd(self, msg):
        self._cmd = (float(msg.linear.x), float(msg.angular.z), self.twin.time_s)

    def _stamp(self):
        return self.rospy.Time.from_sec(self.twin.time_s)

    def _publish_static(self) -> None:
        from tf2_msgs.msg import TFMessage

        p = self.twin.lidar.params
        stamp = self._stamp()
        self.tf_static_pub.publish(TFMessage(transforms=[
            _transform(FRAMES["map"], FRAMES["odom"], stamp, self.start[0], self.start[1], 0.0, self.start[2]),
            _transform(FRAMES["base"], FRAMES["laser"], stamp, p.mount_x_m, p.mount_y_m, p.mount_z_m,
                       p.mount_yaw_rad)]))

    def _publish_state(self) -> None:
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from tf2_msgs.msg import TFMessage

        stamp = self._stamp()
        self.clock_pub.publish(Clock(clock=stamp))
        pose = self.twin.pose()  # odometry starts at zero, as on the car: the pose in the start's frame
        (x, y), yaw = to_child(pose[:2], self.start)[0], float(wrap_angle(pose[2] - self.start[2]))
        x, y = float(x), float(y)
        odom = Odometry()
        odom.header.frame_id, odom.header.stamp, odom.child_frame_id = FRAMES["odom"], stamp, FRAMES["base"]
        odom.pose.pose.position.x, odom.pose.pose.position.y = x, y
        q = odom.pose.pose.orientation
        q.x, q.y, q.z, q.w = quaternion_of_yaw(yaw)
        speed, yaw_rate, _ = self._cmd
        odom.twist.twist.linear.x, odom.twist.twist.angular.z = speed, yaw_rate
        self.odom_pub.publish(odom)
        self.tf_pub.publish(TFMessage(transforms=[_transform(FRAMES["odom"], FRAMES["base"], stamp, x, y, 0.0, yaw)]))

    def _publish_scan(self) -> None:
        from sensor_msgs.msg import LaserScan

        p = self.twin.lidar.params
        scan = self.twin.scan()
        msg = LaserScan()
        msg.header.frame_id, msg.header.stamp = FRAMES["laser"], self._stamp()
        msg.angle_min = float(beam_angles(p)[0])
        msg.angle_increment = float(p.angle_increment_rad)
        msg.angle_max = float(msg.angle_min + msg.angle_increment * (p.beams - 1))
        msg.scan_time = 1.0 / p.rate_hz
        msg.range_min, msg.range_max = float(p.min_range_m), float(p.max_range_m)
        msg.ranges = ranges_for_message(scan.ranges)
        self.scan_pub.publish(msg)

    def _command(self) -> None:
        speed, yaw_rate, t = self._cmd
        if self.twin.time_s - t > CMD_TIMEOUT_S:
            speed, yaw_rate = 0.0, 0.0
        if self.diffdrive:
            self.twin.command(speed, yaw_rate)
        else:
            self.twin.command(speed, steer_from_yaw_rate(speed, yaw_rate, self.twin.vehicle.params.wheelbase_m))

    def outcome(self):
        """"reached", "collision", "timeout" or None (still running)."""
        if self.twin.collided_since_check():
            return "collision"
        if self.twin.goal_reached():
            return "reached"
        if self.twin.time_s >= self.world.time_limit:
            return "timeout"
        return None

    def run(self) -> int:
        rospy, twin = self.rospy, self.twin
        twin.watch_contacts = True
        self._publish_static()
        self._publish_state()
        self._publish_scan()
        log.info("%s: simulating at %s; goal %.2f, %.2f in the map frame", self.world.name,
                 f"{self.rate:g} x real time" if self.rate > 0 else "full speed", *self.world.goal)
        wall0, reported, first, end_at = time.monotonic(), set(), None, math.inf
        try:
            while not rospy.is_shutdown() and twin.time_s < end_at:
                self._command()
                lidar_due = twin.step_control()
                self._publish_state()
                if lidar_due:
                    self._publish_scan()
                outcome = self.outcome()
                if outcome is not None and outcome not in reported:
                    reported.add(outcome)
                    pose = twin.pose()
                    log.info("%s at %.1f s sim time, car at %.2f, %.2f (map frame)", outcome, twin.time_s, *pose[:2])
                    if self.exit_on_outcome and first is None:
                        first, end_at = outcome, twin.time_s + LINGER_S
                if self.rate > 0:
                    lag = twin.time_s / self.rate - (time.monotonic() - wall0)
                    if lag > 0:
                        time.sleep(lag)
        finally:
            twin.close()
        return 1 if first not in (None, "reached") else 0

