"""``tagloc simulate``: drive a route in a simulated world and write the run's log."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

#: Data time [s] between two scans, and between two camera frames, in run.mcap.
SCAN_PERIOD = 0.2
IMAGE_PERIOD = 1.0


class SimFeed:
    """A simulator run as the channels of :mod:`tagloc.io.runview` (``observer`` of ``simulate``).

    Ground truth at every tick, the scan at ground truth with the tf map→odom→base_link every
    ``SCAN_PERIOD``, one camera frame with the markers detected in it every ``IMAGE_PERIOD``; the map
    (the world rasterised at 5 cm) and the marker database once. With ``pace`` the run is held to the
    simulated clock (a live view).
    """

    def __init__(self, view, pace: bool = False):
        self.view = view
        self.pace = pace
        self.wall0 = None
        self.last_scan = self.last_image = -math.inf
        self.detector = None

    def __call__(self, sim, ev) -> None:
        from tagloc.geometry import compose, inverse
        from tagloc.io.runview import scan_points_in_base
        from tagloc.sim.simulation import CameraFrame, GroundTruth, Scan

        view = self.view
        if self.wall0 is None:
            from tagloc.sim.world import rasterize

            view.map(ev.stamp, rasterize(sim.world, 0.05))
            view.markers(ev.stamp, sim.world.marker_database())
            if sim.camera is not None:
                from tagloc.markers.detection import DetectorConfig, MarkerDetector

                self.detector = MarkerDetector(DetectorConfig(dictionary=sim.camera.config.dictionary),
                                               sim.camera.camera)
            self.wall0 = time.monotonic() - ev.stamp
        if isinstance(ev, GroundTruth):
            view.ground_truth(ev.stamp, ev.base_in_map)
            if self.pace and (lag := self.wall0 + ev.stamp - time.monotonic()) > 0:
                time.sleep(lag)
        elif isinstance(ev, Scan) and ev.stamp - self.last_scan >= SCAN_PERIOD:
            self.last_scan = ev.stamp
            lz = sim.lidar.config
            ranges = ev.ranges
            valid = (ranges >= lz.range_min) & (ranges < lz.range_max)
            view.scan(ev.stamp, ev.base_in_map, scan_points_in_base(ranges, lz.angles, valid, lz.laser_in_base))
            view.tf(ev.stamp, compose(ev.base_in_map, inverse(ev.base_in_odom)), ev.base_in_odom)
        elif isinstance(ev, CameraFrame) and ev.stamp - self.last_image >= IMAGE_PERIOD:
            self.last_image = ev.stamp
            view.image(ev.stamp, ev.image, detector=self.detector)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="drive a route in a simulated world; write ground truth, odometry, scans, camera frames",
        description="Simulate one run and write its log directory (format: docs/sim.md).",
    )
    p.add_argument("--world", default="cedri", help="built-in world name or world YAML path [cedri]")
    p.add_argument("--route", default="1", help="route name (1, 2, 3), 'mapping' (every corridor) or START:GOAL [1]")
    p.add_argument("--seed", type=int, default=0, help="random seed [0]")
    p.add_argument("--out", required=True, type=Path, help="run directory to create")
    p.add_argument("--force", action="store_true", help="replace an existing run directory")
    p.add_argument("--robot", default="magni", help="robot preset (magni, cheap) or RobotConfig YAML [magni]")
    p.add_argument(
        "--lidar", default="ust10lx", help="LiDAR preset (ust10lx, rplidar_a1), LidarConfig YAML, or none [ust10lx]"
    )
    p.add_argument(
        "--camera", default="none", help="ceiling camera: d435i_480, d435i_1080, a camera_info YAML, or none [none]"
    )
    p.add_argument("--camera-rate", type=float, default=10.0, help="camera frame rate [Hz] [10]")
    p.add_argument(
        "--camera-config", type=Path, help="CeilingCameraConfig YAML (mount, tilt, knobs); --camera overrides its model"
    )
    p.add_argument("--camera-realistic", action="store_true", help="turn on the camera's noise/blur/lighting knobs")
    p.add_argument("--people", type=int, default=0, help="number of pedestrians [0]")
    p.add_argument("--people-speed", type=float, default=1.0, help="mean walking speed [m/s] [1.0]")
    p.add_argument("--see-through-glass", action="store_true", help="LiDAR beams pass glass door panes")
    p.add_argument("--drive", choices=("graph", "nav"), default="graph",
                   help="pure pursuit along the waypoints, or the navigation stack (needs the LiDAR) [graph]")
    p.add_argument("--physics-rate", type=float, default=200.0, help="physics integration rate [Hz] [200]")
    p.add_argument("--max-duration", type=float, default=900.0, help="stop after this simulated time [s] [900]")
    p.add_argument("--bag", type=Path, help="also write the run as a ROS 1 bag (scan, odom, tf, camera, ground truth)")
    p.add_argument("--live", type=int, nargs="?", const=8765, metavar="PORT",
                   help="serve the run live to Foxglove (WebSocket, default port 8765) at the simulated clock's pace")
    p.add_argument("--host", default="127.0.0.1", help="interface for --live (default 127.0.0.1: this machine only)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from tagloc.config import config_from_mapping, load_config
    from tagloc.errors import ConfigError
    from tagloc.sim.log import simulate
    from tagloc.sim.people import PeopleConfig
    from tagloc.sim.simulation import SimConfig

    people = config_from_mapping(PeopleConfig, {"count": args.people, "speed": args.people_speed}, "--people")
    sim_config = config_from_mapping(
        SimConfig, {"physics_rate_hz": args.physics_rate, "max_duration": args.max_duration, "drive": args.drive},
        "--physics-rate"
    )
    camera = None
    if args.camera != "none" or args.camera_config is not None:
        from tagloc.sim.camera import CeilingCameraConfig
        from tagloc.sim.world import load_world

        try:
            if args.camera_config is not None:
                camera = load_config(CeilingCameraConfig, args.camera_config)
                if args.camera != "none":
                    camera = camera.replace(camera=args.camera)
            else:
                values = {"camera": args.camera, "rate_hz": args.camera_rate}
                values["dictionary"] = load_world(args.world).marker_dictionary
                make = CeilingCameraConfig.realistic if args.camera_realistic else CeilingCameraConfig
                camera = make(**values)
        except ValueError as exc:
            raise ConfigError(f"--camera: {exc}") from None
    from tagloc.io.runview import RunView

    if args.out.exists() and not args.force:
        raise ConfigError(f"{args.out} exists; pass --force to overwrite it")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    partial = args.out.parent / f".{args.out.name}.run.mcap"  # moved into the run directory once that exists
    try:
        with RunView(partial, port=args.live, host=args.host) as view:
            if view.port is not None:
                print(f"live view: Foxglove WebSocket on ws://{args.host}:{view.port}", file=sys.stderr, flush=True)
            summary = simulate(
                args.out,
                world=args.world,
                route=args.route,
                seed=args.seed,
                robot=args.robot,
                lidar=None if args.lidar == "none" else args.lidar,
                camera=camera,
                people=people,
                see_through_glass=args.see_through_glass,
                sim_config=sim_config,
                force=args.force,
                progress=not args.no_progress,
                observer=SimFeed(view, pace=args.live is not None),
            )
        os.replace(partial, summary.out / "run.mcap")
    finally:
        partial.unlink(missing_ok=True)
    c = summary.counts
    goal = "reached" if summary.goal_reached else "NOT reached"
    print(
        f"{summary.out}: {summary.duration:.1f} s simulated, goal {goal}, "
        f"{c['ground_truth']} poses, {c['odom']} odom, {c['scans']} scans, {c['camera']} camera frames, "
        f"{c['waypoints']} waypoints; min clearance {summary.min_clearance:.2f} m, "
        f"{summary.collision_ticks} collision ticks"
    )
    if args.bag is not None:
        from tagloc.experiments.recordings import write_run_bag
        from tagloc.sim.log import load_run

        if args.bag.exists() and args.force:
            args.bag.unlink()
        counts = write_run_bag(load_run(args.out), args.bag)
        print(f"{args.bag}: {sum(counts.values())} messages on {len(counts)} topics")
    if not summary.camera_rendered:
        print("note: camera frames were not rendered (no camera configured; see --camera)", file=sys.stderr)
    return 0 if summary.goal_reached else 1
