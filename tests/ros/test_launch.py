"""``launch/cedri.launch`` through Debian's roslaunch: map_server, sim, amcl and the router drive a route."""

import subprocess

import pytest

from tests.conftest import REPO
from tests.ros.conftest import wait_for
from tests.ros.test_amcl import Recorder, errors_against_truth


def test_cedri_launch_runs_the_system(ros_env, rospy_node, tmp_path):
    rospy = rospy_node
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Bool

    from tagloc.sim.world import export_map

    map_yaml = export_map("cedri", tmp_path / "map")
    env = dict(ros_env, ROS_PACKAGE_PATH=str(REPO / "launch"))
    rec = Recorder(rospy, {"/amcl_pose": PoseWithCovarianceStamped, "/base_pose_ground_truth": Odometry,
                           "/robot_cedri/goal_reached": Bool})
    log = (tmp_path / "roslaunch.log").open("wb")
    proc = subprocess.Popen(["roslaunch", str(REPO / "launch" / "cedri.launch"), f"map:={map_yaml}",
                             "markers:=false", "route:=0:3"], env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        def done():
            if proc.poll() is not None:
                pytest.fail(f"roslaunch exited: {(tmp_path / 'roslaunch.log').read_text()}")
            return any(m.data for m in rec.get("/robot_cedri/goal_reached"))

        wait_for(done, 120, "the end of the route")
    finally:
        proc.send_signal(2)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        rec.close()
        rospy.delete_param("/use_sim_time")
    err = errors_against_truth(rec.get("/amcl_pose"), rec.get("/base_pose_ground_truth"))
    print(f"cedri.launch, route 0:3: {len(err)} poses, mean {err.mean():.3f} m, max {err.max():.3f} m")
    assert len(err) >= 20 and err.mean() < 0.1
