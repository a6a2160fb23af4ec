"""``tagloc ros demo``: launch/cedri.launch through Debian's roslaunch, scored, and recorded to a bag."""

import re
import subprocess
import sys


def test_demo_launches_drives_scores_and_records(ros_env, tmp_path):
    bag = tmp_path / "run.bag"
    proc = subprocess.run([sys.executable, "-m", "tagloc", "ros", "demo", "--route", "0:3", "--record", str(bag)],
                          env=ros_env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    print(proc.stdout)
    m = re.search(r"route 0:3 \(AMCL \+ markers\): (\d+) estimates over ([\d.]+) s: position error mean ([\d.]+) m",
                  proc.stdout)
    assert m, proc.stdout
    n, duration, mean = int(m[1]), float(m[2]), float(m[3])
    assert n >= 20 and duration > 5.0 and mean < 0.1
    import rosbag

    with rosbag.Bag(str(bag)) as b:
        topics = b.get_type_and_topic_info().topics
    assert topics["/scan"].msg_type == "sensor_msgs/LaserScan" and topics["/scan"].message_count > 100
    assert topics["/amcl_pose"].message_count >= n // 2
    assert topics["/map"].message_count == 1  # latched, recorded once
