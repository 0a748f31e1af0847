"""`smartbsp ros` against a real ROS master: roscore on a free port, the ROS twin (`smartbsp twin
ros`) and the node as separate processes, this test as a third rospy node watching the topics.

Skipped where ROS 1 is not installed, except under CI=true (.ci/run installs it), where that fails.
"""
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from deploy.ros import ROS_APT_PACKAGES, import_rospy, ros_available

pytestmark = pytest.mark.filterwarnings("ignore:notifyAll:DeprecationWarning")  # inside Debian's rospy
ROOT = Path(__file__).resolve().parents[2]
WORLD = ROOT / "twin" / "worlds" / "car_test1_seed0.json"  # 2.3 m past one wall, 120 deg / 0.8 m sensor
NODE_PARAMS = ["_fov_deg:=120", "_range_m:=0.8", "_goal_tolerance:=0.2"]  # the world's sensor and tolerance
ODOM_TIMEOUT_S = 0.5  # the node's ~odom_timeout default


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _kill(proc: subprocess.Popen, sig=signal.SIGKILL) -> None:
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def ros(tmp_path_factory):
    """A roscore of its own and this process as a rospy node on it; yields (rospy, env for children)."""
    if not (ros_available() and shutil.which("roscore")):
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI=true but ROS 1 is missing (.ci/run installs it: apt-get install {ROS_APT_PACKAGES})")
        pytest.skip("ROS 1 (roscore, rospy, tf2_ros) is not installed")
    rospy = import_rospy()
    home = tmp_path_factory.mktemp("ros")
    port = _free_port()
    env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_HOME=str(home), ROS_LOG_DIR=str(home),
               ROS_IP="127.0.0.1", PYTHONUNBUFFERED="1")
    env.pop("ROS_HOSTNAME", None)
    core = subprocess.Popen(["roscore", "-p", str(port)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    saved = {k: os.environ.get(k) for k in ("ROS_MASTER_URI", "ROS_IP", "ROS_HOME", "ROS_LOG_DIR")}
    # rospy.init_node sets a process-wide socket timeout of 60 s (rospy/impl/masterslave.py); the
    # loopback-TCP tests after these (serial bridge over socket://) must get the default back
    default_timeout = socket.getdefaulttimeout()
    try:
        os.environ.update({k: env[k] for k in saved})
        import rosgraph

        deadline = time.monotonic() + 20.0
        while not rosgraph.Master("/smartbsp_test").is_online():
            assert core.poll() is None and time.monotonic() < deadline, "roscore did not come up"
            time.sleep(0.1)
        # this node's clock is the wall clock; the twin's and the node's are the twin's /clock, so
        # both can start at once (the twin would set it too, but the node may read it first)
        rospy.init_node("smartbsp_test", anonymous=True, disable_signals=True)
        rospy.set_param("/use_sim_time", True)
        yield rospy, env
    finally:
        if rospy.core.is_initialized():
            rospy.signal_shutdown("tests done")
        os.killpg(core.pid, signal.SIGINT)  # roscore and the rosmaster, rosout it started
        try:
            core.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(core.pid, signal.SIGKILL)
            core.wait()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        socket.setdefaulttimeout(default_timeout)


class Recorder:
    """Every message of some topics, with the wall time it arrived."""

    def __init__(self, rospy, topics):
        self.lock = threading.Lock()
        self.messages = {name: [] for name in topics}
        self.subs = [rospy.Subscriber(name, kind, self._callback(name), queue_size=100)
                     for name, kind in topics.items()]

    def _callback(self, name):
        def record(msg):
            with self.lock:
                self.messages[name].append((time.monotonic(), msg))
        return record

    def get(self, name):
        with self.lock:
            return list(self.messages[name])

    def wait_for(self, name, predicate=lambda msg: True, timeout=30.0, after=-math.inf):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for t, msg in self.get(name):
                if t > after and predicate(msg):
                    return t, msg
            time.sleep(0.01)
        raise AssertionError(f"no matching message on {name} within {timeout} s")

    def close(self):
        for s in self.subs:
            s.unregister()


def _spawn(env, *args, log_path):
    log = open(log_path, "w")
    return subprocess.Popen([sys.executable, "-m", "smartbsp.cli", *args], env=env, stdout=log,
                            stderr=subprocess.STDOUT, cwd=ROOT)


def _topics(rospy):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry, Path
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import LaserScan
    from visualization_msgs.msg import MarkerArray

    return {"/clock": Clock, "/scan": LaserScan, "/odom": Odometry, "/cmd_vel": Twist, "/smartbsp/path": Path,
            "/smartbsp/markers": MarkerArray, "/diagnostics": DiagnosticArray}


def assert_period(stamps, period):
    """Messages every `period` of sim time: every gap a whole number of periods (a message the
    transport dropped under load leaves a double gap), almost all of them one."""
    steps = np.diff(stamps) / period
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-4)
    assert np.round(steps).min() >= 1 and np.mean(np.round(steps) == 1) >= 0.95, steps


def moving(msg):
    return msg.linear.x > 0.05


def zero(msg):
    return msg.linear.x == 0.0 and msg.angular.z == 0.0


def test_the_node_drives_the_ros_twin_to_a_goal_given_in_the_map_frame(ros, tmp_path):
    from geometry_msgs.msg import PoseStamped

    rospy, env = ros
    world = json.loads(WORLD.read_text())
    rec = Recorder(rospy, _topics(rospy))
    goal_pub = rospy.Publisher("/move_base_simple/goal", PoseStamped, queue_size=1, latch=True)
    # real time, as on the car (at 2x a loaded machine makes the node miss ticks)
    twin = _spawn(env, "twin", "ros", str(WORLD), "--exit-on-outcome", log_path=tmp_path / "twin.log")
    node = _spawn(env, "ros", *NODE_PARAMS, f"_log:={tmp_path / 'run.mcap'}", log_path=tmp_path / "node.log")
    try:
        goal = PoseStamped()
        goal.header.frame_id = "map"  # the twin's world frame: tf map -> odom -> base_footprint
        goal.pose.position.x, goal.pose.position.y = world["goal"]
        goal.pose.orientation.w = 1.0
        goal_pub.publish(goal)
        rec.wait_for("/cmd_vel", moving, timeout=30.0)
        published = dict(rospy.get_published_topics())
        rc = twin.wait(60)
        assert rc == 0, "the twin did not end at its goal:\n" + (tmp_path / "twin.log").read_text()[-2000:]
    finally:
        rec.close()
        goal_pub.unregister()
        _kill(twin)
        _kill(node, signal.SIGTERM)
    node_log = (tmp_path / "node.log").read_text()
    assert "goal 2.30, 0.00 reached" in node_log and "zero cmd_vel: shutdown" in node_log
    assert node.returncode == 128 + signal.SIGTERM, node_log[-2000:]
    for name, kind in _topics(rospy).items():
        assert published[name] == kind._type, name
    assert published["/tf"] == "tf2_msgs/TFMessage"
    # the twin's rates, in its sim time: scans every 0.1 s, odometry every 0.02 s
    scan_t = np.array([m.header.stamp.to_sec() for _, m in rec.get("/scan")])
    odom_t = np.array([m.header.stamp.to_sec() for _, m in rec.get("/odom")])
    assert_period(scan_t, 0.1)
    assert_period(odom_t, 0.02)
    scan = rec.get("/scan")[-1][1]
    assert scan.header.frame_id == "laser_frame" and len(scan.ranges) == 360
    # the node commands on the sim clock, once per 50 Hz control tick at most; a loaded machine
    # makes it miss ticks (26-37 Hz measured at 2x real time with this machine shared 8-fold), never add any.
    # Only driving commands count: if the twin stalls, the stale-input fail-safe adds zeros in wall time.
    cmds = rec.get("/cmd_vel")
    t_first = next(t for t, m in cmds if moving(m))
    t_last = max(t for t, m in cmds if not zero(m))
    n = sum(1 for t, m in cmds if t_first <= t <= t_last and not zero(m))
    sim = [m.header.stamp.to_sec() for t, m in rec.get("/odom") if t_first <= t <= t_last]
    assert 20.0 <= n / (sim[-1] - sim[0]) <= 51.0
    assert zero(cmds[-1][1])  # stopped at the goal
    paths = [m for _, m in rec.get("/smartbsp/path")]
    assert paths and paths[-1].header.frame_id == "odom" and len(paths[-1].poses) > 10
    namespaces = {mk.ns for _, m in rec.get("/smartbsp/markers") for mk in m.markers}
    assert {"grid", "chosen", "candidates"} <= namespaces
    statuses = [s for _, m in rec.get("/diagnostics") for s in m.status if s.name == "smartbsp: planner"]
    # the node's run log (deploy/runlog.py, as drive writes it), closed cleanly at shutdown
    from deploy.runlog import META_RUN, read_log

    run_log = read_log(tmp_path / "run.mcap")
    assert run_log.complete and run_log.metadata[META_RUN]["command"] == "ros"
    cycles = run_log.topic("/planner/cycle")
    assert len(cycles) >= len(paths) and len(run_log.topic("/cmd")) > 100
    assert run_log.metadata[META_RUN]["frames"]["lidar_offset_m"] == pytest.approx([0.06, 0.0])
    driving = [s for s in statuses if s.message == "driving"]
    assert driving and {"cycles", "replans", "distance_to_goal_m"} <= {kv.key for kv in driving[-1].values}


def test_killing_the_twin_makes_the_node_publish_zero_cmd_vel(ros, tmp_path):
    rospy, env = ros
    rec = Recorder(rospy, {k: v for k, v in _topics(rospy).items() if k in ("/clock", "/cmd_vel")})
    twin = _spawn(env, "twin", "ros", str(WORLD), "--rate", "2", log_path=tmp_path / "twin.log")
    # the goal as a parameter this time: 2.3 m ahead of where the car starts
    node = _spawn(env, "ros", *NODE_PARAMS, "_goal:=[2.296, 0.0]", log_path=tmp_path / "node.log")
    try:
        rec.wait_for("/cmd_vel", moving, timeout=30.0)
        time.sleep(0.5)
        _kill(twin)  # SIGKILL: no goodbye, and the sim clock stops with it
        killed = time.monotonic()
        t_zero, _ = rec.wait_for("/cmd_vel", zero, timeout=5.0, after=killed)
        time.sleep(1.0)
        after = [m for t, m in rec.get("/cmd_vel") if t >= t_zero]
        assert node.poll() is None  # still up, holding the car
    finally:
        rec.close()
        _kill(twin)
        _kill(node, signal.SIGTERM)
    # within the odometry timeout, plus delivery (generous: CI machines are shared)
    assert t_zero - killed <= ODOM_TIMEOUT_S + 0.5
    assert len(after) >= 10 and all(zero(m) for m in after)  # keeps commanding zero at its control rate
    assert "odometry stale" in (tmp_path / "node.log").read_text()
    assert node.returncode == 128 + signal.SIGTERM


def test_a_bad_parameter_stops_the_node_with_zero_cmd_vel(ros, tmp_path):
    rospy, env = ros
    rec = Recorder(rospy, {k: v for k, v in _topics(rospy).items() if k == "/cmd_vel"})
    try:
        node = _spawn(env, "ros", "_speed:=5.0", log_path=tmp_path / "node.log")
        rc = node.wait(60)
        rec.wait_for("/cmd_vel", zero, timeout=2.0)
    finally:
        rec.close()
        _kill(node)
    assert rc == 2
    text = (tmp_path / "node.log").read_text()
    assert "parameter ~speed: must be in (0, 0.3]" in text and "zero cmd_vel: invalid parameters" in text
