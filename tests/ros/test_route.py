"""``tagloc ros route``: a goal by name on ``~goal`` is routed by Dijkstra and driven by pure pursuit."""

import math

from tagloc.sim.world import load_world
from tests.ros.conftest import wait_for
from tests.ros.test_amcl import Recorder, amcl_args, route_start


def test_goal_by_name_is_routed_and_reached(nodes, rospy_node, tmp_path):
    rospy = rospy_node
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Bool, String

    from tagloc.sim.world import export_map

    graph = load_world("cedri").waypoints
    rospy.set_param("/use_sim_time", True)
    rec = Recorder(rospy, {"/base_pose_ground_truth": Odometry, "/robot_cedri/goal_reached": Bool,
                           "/robot_cedri/waypoint": String, "/amcl_pose": PoseWithCovarianceStamped})
    try:
        nodes.start("map_server", str(export_map("cedri", tmp_path / "map")))
        nodes.start(*amcl_args(route_start("1", 6)))
        nodes.start("sim", "_route:=1", "_drive:=cmd_vel", "_seed:=2")
        route = nodes.start("route", "_request_at_waypoints:=false")
        goal = rospy.Publisher("/robot_cedri/goal", String, queue_size=1, latch=True)
        # The router plans from amcl's pose (tf map->base_link), so the goal goes out once amcl is up.
        wait_for(lambda: rec.get("/amcl_pose"), 60, "amcl's first pose", route, nodes)
        goal.publish(String("main_hall_3"))
        wait_for(lambda: any(m.data for m in rec.get("/robot_cedri/goal_reached")), 90, "main_hall_3", route,
                 nodes)
    finally:
        rec.close()
        rospy.delete_param("/use_sim_time")
    # Dijkstra from node 0 (entrance) to 5 (main_hall_3) runs through nodes 1 and 3.
    assert graph.shortest_path(0, 5) == [0, 1, 3, 5]
    assert [m.data for m in rec.get("/robot_cedri/waypoint")] == [graph.label(i) for i in (1, 3, 5)]
    end = rec.get("/base_pose_ground_truth")[-1].pose.pose.position
    target = graph.poses[graph.index(5)]
    assert math.hypot(end.x - target[0], end.y - target[1]) < 0.3
