"""``tagloc ros amcl`` on a real rosmaster: amcl's interface, and a closed loop with the simulator."""

import json
import math
import threading

import numpy as np
import pytest

from tagloc.sim.simulation import start_pose
from tagloc.sim.world import export_map, load_world
from tests.ros.conftest import wait_for


@pytest.fixture(scope="module")
def cedri_map(tmp_path_factory):
    return export_map("cedri", tmp_path_factory.mktemp("cedri_map"))


@pytest.fixture
def sim_time(rospy_node):
    """``/use_sim_time`` true for the nodes of one test, removed afterwards."""
    rospy_node.set_param("/use_sim_time", True)
    yield
    rospy_node.delete_param("/use_sim_time")


def route_start(route: str, waypoints: int):
    world = load_world("cedri")
    return start_pose(world, world.waypoints.route(route)[:waypoints])


class Recorder:
    """Keeps every message of some topics (thread-safe), with the callback's arrival order."""

    def __init__(self, rospy, topics: dict):
        self.lock = threading.Lock()
        self.msgs = {name: [] for name in topics}
        self.subs = [rospy.Subscriber(name, kind, self._cb, callback_args=name, queue_size=50)
                     for name, kind in topics.items()]

    def _cb(self, msg, name):
        with self.lock:
            self.msgs[name].append(msg)

    def get(self, name):
        with self.lock:
            return list(self.msgs[name])

    def close(self):
        for s in self.subs:
            s.unregister()


def amcl_args(start, *extra):
    x, y, a = start
    return ("amcl", "_config:=cedri_tracking", f"_initial_pose_x:={x}", f"_initial_pose_y:={y}",
            f"_initial_pose_a:={a}", "_initial_cov_xx:=0.0025", "_initial_cov_yy:=0.0025",
            "_initial_cov_aa:=0.0027", *extra)


def errors_against_truth(poses, truths):
    """Position error [m] of each amcl_pose against the ground truth at its stamp (interpolated)."""
    t_gt = np.array([m.header.stamp.to_sec() for m in truths])
    xy_gt = np.array([[m.pose.pose.position.x, m.pose.pose.position.y] for m in truths])
    out = []
    for m in poses:
        t = m.header.stamp.to_sec()
        if t < t_gt[0] or t > t_gt[-1]:
            continue
        gx, gy = np.interp(t, t_gt, xy_gt[:, 0]), np.interp(t, t_gt, xy_gt[:, 1])
        out.append(math.hypot(m.pose.pose.position.x - gx, m.pose.pose.position.y - gy))
    return np.array(out)


def test_closed_loop_route_1_tracks_ground_truth(nodes, rospy_node, cedri_map, sim_time):
    rospy = rospy_node
    from geometry_msgs.msg import PoseArray, PoseWithCovarianceStamped
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Bool, String

    start = route_start("1", 6)
    rec = Recorder(rospy, {"/amcl_pose": PoseWithCovarianceStamped, "/base_pose_ground_truth": Odometry,
                           "/particlecloud": PoseArray, "/sim/goal_reached": Bool, "/amcl/status": String})
    nodes.start("map_server", str(cedri_map))
    amcl = nodes.start(*amcl_args(start, "_max_particles:=1500"))
    wait_for(lambda: rospy.get_param("/amcl/max_particles", None) == 1500, 30, "amcl parameters", amcl, nodes)
    sim = nodes.start("sim", "_camera:=false", "_route:=1", "_start_delay:=6.0")
    wait_for(lambda: any(m.data for m in rec.get("/sim/goal_reached")), 120, "the end of route 1", sim, nodes)
    rec.close()
    poses, truths = rec.get("/amcl_pose"), rec.get("/base_pose_ground_truth")
    err = errors_against_truth(poses, truths)
    status = json.loads(rec.get("/amcl/status")[-1].data)
    print(f"closed loop route 1: {len(err)} amcl_pose, mean error {err.mean():.3f} m, max {err.max():.3f} m, "
          f"status {status}")
    assert len(err) >= 20
    assert err.mean() < 0.15 and err.max() < 0.5
    assert poses[-1].header.frame_id == "map"
    clouds = rec.get("/particlecloud")
    assert clouds and all(len(c.poses) <= 1500 for c in clouds)
