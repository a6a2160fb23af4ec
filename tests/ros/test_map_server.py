"""``tagloc ros map_server`` serves map_server's interface on a real rosmaster."""

import numpy as np
import pytest

from tagloc.maps import OccupancyGrid, load_map, save_map
from tests.ros.conftest import wait_for


@pytest.fixture
def map_yaml(tmp_path):
    rng = np.random.default_rng(5)
    data = rng.choice(np.array([-1, 0, 100], np.int8), size=(40, 60))
    return save_map(OccupancyGrid(data, 0.05, (-1.0, -2.0, 0.0)), tmp_path / "map")


def test_map_server_latched_topics_and_service(nodes, rospy_node, map_yaml):
    rospy = rospy_node
    from nav_msgs.msg import MapMetaData
    from nav_msgs.msg import OccupancyGrid as GridMsg
    from nav_msgs.srv import GetMap

    from tagloc.ros.convert import grid_from_msg

    expected = load_map(map_yaml)
    proc = nodes.start("map_server", str(map_yaml), "_frame_id:=world")
    rospy.wait_for_service("/static_map", timeout=30)
    got = {}
    # Latched: a subscriber that joins after the publish still receives the map once.
    subs = [
        rospy.Subscriber("/map", GridMsg, lambda m: got.setdefault("map", m)),
        rospy.Subscriber("/map_metadata", MapMetaData, lambda m: got.setdefault("meta", m)),
    ]
    wait_for(lambda: len(got) == 2, 20, "latched map and map_metadata", proc, nodes)
    for s in subs:
        s.unregister()
    grid = grid_from_msg(got["map"])
    np.testing.assert_array_equal(grid.data, expected.data)
    assert grid.resolution == expected.resolution and grid.origin == expected.origin
    assert got["map"].header.frame_id == "world"
    assert got["meta"].width == 60 and got["meta"].height == 40
    assert got["meta"].map_load_time == got["map"].info.map_load_time
    served = rospy.ServiceProxy("/static_map", GetMap)().map
    np.testing.assert_array_equal(grid_from_msg(served).data, expected.data)
    assert served.header.frame_id == "world"
    pubs = dict(rospy.get_published_topics())
    assert pubs["/map"] == "nav_msgs/OccupancyGrid" and pubs["/map_metadata"] == "nav_msgs/MapMetaData"


def test_map_server_bad_file_is_one_line_error(nodes, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("image: nothere.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    proc = nodes.start("map_server", str(bad))
    assert proc.wait(30) == 1
    text = nodes.log(proc)
    assert "tagloc: error:" in text and "nothere.pgm" in text and "Traceback" not in text
