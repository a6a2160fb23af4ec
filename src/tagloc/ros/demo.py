"""``tagloc ros demo``: the CeDRI system through ``launch/cedri.launch``, scored against ground truth.

Starts a rosmaster if none answers at ROS_MASTER_URI, exports the CeDRI map, runs
``roslaunch launch/cedri.launch`` (map_server, sim, amcl, robot_cedri) for a route, records the
``amcl_pose`` estimates and the simulator's ground truth until the router reaches the goal, and
reports the position error at each estimate. ``record`` writes a ROS 1 bag of the run with
Debian's ``rosbag record``.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rospy
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from std_msgs.msg import Bool

from tagloc.errors import ConfigError, TaglocError
from tagloc.ros.node import ensure_master

LAUNCH_DIR = Path(__file__).resolve().parents[3] / "launch"
BAG_TOPICS = ("/clock", "/scan", "/odom", "/tf", "/tf_static", "/amcl_pose", "/base_pose_ground_truth", "/map",
              "/camera/camera_info")


@dataclass(frozen=True)
class DemoResult:
    """Position errors [m] of the estimates against ground truth, and the run's duration [s of sim time]."""

    errors: np.ndarray
    duration: float
    bag: Path | None

    def summary(self) -> str:
        e = self.errors
        return (f"{e.size} estimates over {self.duration:.1f} s: position error mean {e.mean():.3f} m, "
                f"max {e.max():.3f} m, final {e[-1]:.3f} m")


def errors_at_estimates(poses: list, truths: list) -> np.ndarray:
    """Distance [m] of each pose ``(t, x, y)`` to the ground truth ``(t, x, y)`` interpolated at its time."""
    t, x, y = np.asarray(truths, float).T
    p = np.asarray(poses, float).reshape(-1, 3)
    p = p[(p[:, 0] >= t[0]) & (p[:, 0] <= t[-1])]
    return np.hypot(p[:, 1] - np.interp(p[:, 0], t, x), p[:, 2] - np.interp(p[:, 0], t, y))


def run_demo(route: str, markers: bool = True, record: Path | None = None, timeout: float = 600.0,
             real_time_factor: float = 1.0) -> DemoResult:
    """Run ``launch/cedri.launch`` on ``route`` and score it (module docstring)."""
    from tagloc.sim.simulation import start_pose
    from tagloc.sim.world import export_map, load_world

    if not (LAUNCH_DIR / "cedri.launch").is_file():
        raise ConfigError(f"{LAUNCH_DIR}/cedri.launch not found: run tagloc ros demo from a checkout of tagloc")
    world = load_world("cedri")
    x, y, yaw = start_pose(world, world.waypoints.route(route))
    work = Path(tempfile.mkdtemp(prefix="tagloc-ros-demo-"))
    master = ensure_master(work)
    map_yaml = export_map(world, work / "map")
    env = dict(os.environ, ROS_PACKAGE_PATH=str(LAUNCH_DIR))
    lock = threading.Lock()
    poses, truths, goal = [], [], threading.Event()

    def keep(store):
        def cb(msg):
            with lock:
                store.append((msg.header.stamp.to_sec(), msg.pose.pose.position.x, msg.pose.pose.position.y))
        return cb

    procs = []
    try:
        rospy.init_node("tagloc_demo", anonymous=True, disable_signals=True)
        for ns in ("/sim", "/amcl", "/map_server", "/robot_cedri"):
            if rospy.has_param(ns):
                rospy.delete_param(ns)
        subs = [rospy.Subscriber("/amcl_pose", PoseWithCovarianceStamped, keep(poses), queue_size=100),
                rospy.Subscriber("/base_pose_ground_truth", Odometry, keep(truths), queue_size=100),
                rospy.Subscriber("/robot_cedri/goal_reached", Bool, lambda m: m.data and goal.set())]
        if record is not None:
            procs.append(subprocess.Popen(["rosbag", "record", "-O", str(record), *BAG_TOPICS], env=env,
                                          stdout=(work / "rosbag.log").open("wb"), stderr=subprocess.STDOUT))
        procs.append(subprocess.Popen(
            ["roslaunch", str(LAUNCH_DIR / "cedri.launch"), f"map:={map_yaml}", f"route:={route}",
             f"markers:={str(markers).lower()}", f"real_time_factor:={real_time_factor}", f"initial_pose_x:={x}",
             f"initial_pose_y:={y}", f"initial_pose_a:={yaw}"],
            env=env, stdout=(work / "roslaunch.log").open("wb"), stderr=subprocess.STDOUT))
        deadline = time.monotonic() + timeout
        while not goal.wait(0.5):
            if procs[-1].poll() is not None or time.monotonic() > deadline:
                raise TaglocError(f"route {route} not completed (see {work / 'roslaunch.log'})")
        for s in subs:
            s.unregister()
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(2)
                try:
                    p.wait(30)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        if rospy.has_param("/use_sim_time"):
            rospy.delete_param("/use_sim_time")
        if master is not None:
            master.terminate()
            master.wait(10)
    with lock:
        err = errors_at_estimates(poses, truths)
        duration = truths[-1][0] - truths[0][0] if truths else 0.0
    if err.size == 0:
        raise TaglocError("amcl published no estimate during the run")
    return DemoResult(err, duration, record)
