"""``tagloc ros NODE [ROS remaps and _params]``: the ROS 1 nodes (Debian's rospy)."""

from __future__ import annotations

import argparse
import importlib

NODES = {
    "amcl": "amcl: ROS amcl's interface over tagloc.Localizer, with markers",
    "map_server": "map_server MAP.yaml: ROS map_server (map, map_metadata, static_map)",
    "markers": "markers: a drop-in for Ubiquity's aruco_detect (fiducial_transforms, fiducial_vertices)",
    "route": "route: the robot_cedri router (waypoint graph, Dijkstra, pure pursuit to cmd_vel)",
    "sim": "sim: the simulator as a ROS robot (clock, odom, scan, tf, camera, ground truth)",
}


def register(sub) -> None:
    p = sub.add_parser(
        "ros",
        help="ROS 1 nodes: " + ", ".join(NODES),
        description="Run a ROS 1 node. Arguments after NODE are ROS's: remaps (scan:=/base_scan), "
        "private parameters (_use_map_topic:=true) and __name:=, __ns:=.\n\n"
        + "\n".join(f"  {text}" for text in NODES.values()),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("node", choices=sorted(NODES))
    p.add_argument("args", nargs=argparse.REMAINDER)
    p.set_defaults(func=run)


def run(args) -> int:
    from tagloc.errors import ConfigError

    try:
        module = importlib.import_module(f"tagloc.ros.{args.node}")
    except ImportError as exc:
        if exc.name in ("rospy", "genpy", "rosgraph", "tf2_ros") or "msgs" in str(exc.name):
            raise ConfigError(f"ROS 1 is not installed ({exc}); on Debian 12 run scripts/setup.sh as root") from None
        raise
    return module.main(args.args)
