"""``tagloc localize``: replay a recording (ROS 1/2 bag, MCAP) through the Localizer."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from tagloc.errors import InputError
from tagloc.io.recordings import MSGTYPES


def register(subparsers) -> None:
    p = subparsers.add_parser("localize", help="localize a recording (ROS 1/2 bag, MCAP) on a map, as fast as possible")
    p.add_argument("recording", type=Path, help="ROS 1 .bag, ROS 2 bag folder, .db3 or .mcap")
    p.add_argument("--map", type=Path, required=True, help="map_server YAML")
    p.add_argument("--out", type=Path, required=True,
                   help="output folder: trajectory.tum, stats.json, run.mcap, trajectory.png")
    p.add_argument("--markers", help="marker database YAML or builtin name (fixes from images or a fiducials topic)")
    p.add_argument("--camera", help="camera_info YAML, OpenCV calibration or preset (default: the recording's)")
    p.add_argument("--camera-in-base", type=float, nargs=6, metavar=("X", "Y", "Z", "ROLL", "PITCH", "YAW"),
                   help="optical frame in base_link, metres and degrees (default: from /tf_static)")
    p.add_argument("--config", type=Path, help="localizer YAML (ROS amcl keys at the top level)")
    p.add_argument("--initial-pose", help="X,Y,YAW (metres, degrees): start tracking there (write "
                   "--initial-pose=-1,2,90 for a negative x); default: global localization")
    p.add_argument("--gt", type=Path, help="ground truth TUM file (default: base_pose_ground_truth in the recording)")
    p.add_argument("--live", type=int, nargs="?", const=8765, metavar="PORT",
                   help="serve the run live to Foxglove (WebSocket) on PORT (default 8765)")
    p.add_argument("--host", default="127.0.0.1", help="interface for --live (default 127.0.0.1: this machine only)")
    for kind in MSGTYPES:
        p.add_argument(f"--{kind.replace('_', '-')}-topic", dest=f"topic_{kind}", metavar="TOPIC",
                       help=f"{kind} topic (default: found by type)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_localize)


def _pose(text: str) -> tuple[float, float, float]:
    try:
        x, y, yaw = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"--initial-pose {text!r}: expected X,Y,YAW (metres, degrees)") from None
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        raise InputError(f"--initial-pose {text!r}: values must be finite")
    return x, y, math.radians(yaw)


def _localize(args: argparse.Namespace) -> int:
    from tagloc.experiments.recordings import localize_recording, summary
    from tagloc.io.tum import read_tum
    from tagloc.localizer import LocalizerConfig
    from tagloc.maps import load_map

    cfg = LocalizerConfig.from_yaml(args.config) if args.config else LocalizerConfig()
    markers = camera = camera_in_base = None
    if args.markers:
        from tagloc.markers.database import load_marker_db

        markers = load_marker_db(args.markers)
    if args.camera:
        from tagloc.markers.camera import load_camera

        camera = load_camera(args.camera)
    if args.camera_in_base:
        x, y, z, *rpy = args.camera_in_base
        camera_in_base = (x, y, z, *(math.radians(v) for v in rpy))
    topics = {k: getattr(args, f"topic_{k}") for k in MSGTYPES if getattr(args, f"topic_{k}")}
    result = localize_recording(
        args.recording, load_map(args.map), args.out, cfg, markers=markers, camera=camera,
        camera_in_base=camera_in_base, topics=topics,
        initial_pose=_pose(args.initial_pose) if args.initial_pose else None,
        ground_truth=read_tum(args.gt) if args.gt else None, live_port=args.live, host=args.host,
        seed=args.seed, progress=not args.quiet, force=args.force)
    print(summary(result.stats), file=sys.stderr)
    print(f"wrote {args.out}/", file=sys.stderr)
    return 0
