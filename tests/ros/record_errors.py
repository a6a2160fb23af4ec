"""Run inside a network namespace: record amcl_pose and ground truth until the route ends; write JSON.

Usage: python record_errors.py OUT.json TIMEOUT_S
"""

import json
import sys
import threading
import time

import rospy
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from std_msgs.msg import Bool


def main(out: str, timeout: float) -> None:
    rospy.init_node("tagloc_recorder", anonymous=True, disable_signals=True)
    lock = threading.Lock()
    data = {"poses": [], "truth": [], "goal": False}

    def keep(key):
        def cb(m):
            with lock:
                p = m.pose.pose.position
                data[key].append([m.header.stamp.to_sec(), p.x, p.y])
        return cb

    def goal(m):
        data["goal"] = data["goal"] or m.data

    rospy.Subscriber("/amcl_pose", PoseWithCovarianceStamped, keep("poses"), queue_size=50)
    rospy.Subscriber("/base_pose_ground_truth", Odometry, keep("truth"), queue_size=50)
    rospy.Subscriber("/robot_cedri/goal_reached", Bool, goal)
    deadline = time.monotonic() + timeout
    while not data["goal"] and time.monotonic() < deadline:
        time.sleep(0.1)
    with lock:
        with open(out, "w") as f:
            json.dump(data, f)


if __name__ == "__main__":
    main(sys.argv[1], float(sys.argv[2]))
