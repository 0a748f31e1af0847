"""The planner as a ROS 1 node: scan and odom in, cmd_vel out, through the `smartbsp drive` stack.

Run after roscore, the motor driver (Waveshare's jetracer_ros) and the LiDAR driver (rplidar_ros);
README.md, "On the car with ROS", has the launch order. Topics: subscribes `scan`
(sensor_msgs/LaserScan), `odom` (nav_msgs/Odometry), `move_base_simple/goal`
(geometry_msgs/PoseStamped, any frame tf resolves); publishes `cmd_vel` (geometry_msgs/Twist,
angular.z = yaw rate), `~path` (nav_msgs/Path), `~markers` (visualization_msgs/MarkerArray: grid,
candidate paths, chosen path) and `/diagnostics`. The LiDAR's pose comes from tf.

Settings are private ROS parameters with the names and defaults of `smartbsp drive`'s flags
(listed below), given as `_name:=value` or in a launch file; a bad one stops the node (exit 2)
after a zero cmd_vel. ROS remappings (`scan:=/other_scan`) pass through.

Examples:
  smartbsp ros _goal:='[2.0, 0.0]' _fov_deg:=120 _range_m:=0.8
  smartbsp ros _planner:=exact cmd_vel:=/jetracer/cmd_vel
"""
import argparse
import logging

log = logging.getLogger("smartbsp.ros")


def add_arguments(parser) -> None:
    from .ros import NODE_PARAMETERS, drive_flags

    lines = ["parameters (private, ~name; defaults as `smartbsp drive`):"]
    for name, action in drive_flags().items():
        default = "none" if action.default is None else action.default
        lines.append(f"  ~{name} (default {default}): {action.help or ''}".rstrip())
    for name, (default, _, text) in NODE_PARAMETERS.items():
        lines.append(f"  ~{name} (default {default!r}): {text}")
    parser.epilog = "\n".join(lines)
    parser.add_argument("ros_args", nargs=argparse.REMAINDER, metavar="ROS_ARG",
                        help="ROS arguments: _param:=value, topic:=remapped, __name:=node_name")


def run(args) -> int:
    from .bridge import sigterm_raises
    from .ros import import_rospy

    rospy = import_rospy()
    from .ros_node import PlannerNode

    with sigterm_raises():
        try:
            node = PlannerNode(rospy, args.ros_args)
            node.run()
        except KeyboardInterrupt:
            log.info("interrupted")
        finally:
            rospy.signal_shutdown("smartbsp ros exits")
    return 0
