"""Benchmark: graph SLAM on the BreezySLAM Mines logs (exp1, exp2), which have no ground truth.

Runs the same library call as ``tagloc map`` (``map_log``, default preset, the ``mines-rover`` robot)
on each log, then measures what can be measured without ground truth:

- the scan fit (:func:`tagloc.experiments.scanfit.scan_fit`) of the SLAM trajectory and of the raw
  wheel odometry, each on the map it builds from the graph-node scans;
- the start-to-end distance of both (the rover does not drive back to its start, so this is not a drift);
- the odometry's rotation and distance over 10-scan windows against the SLAM trajectory's (median ratio);
- the geometry check: the odometry's scan fit (all scans) with the rover's documented geometry and with
  its alternatives (beams clockwise, BreezySLAM's evenly spread ±120°, laser on the axle or behind it,
  no detection margin).

Prints a table and writes ``OUT/summary.json`` and each run's folder, with ``closures.png`` (the map with
the accepted and rejected loop closures, ``tagloc map --debug-png``; docs/img/mines_exp2_closures.png is exp2's).

    python benchmarks/mines.py --out /tmp/mines_bench
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import time
from pathlib import Path

import numpy as np

from slam_relations import shared_root  # benchmarks/ is on sys.path when run as a script
from tagloc.atomic import write_text_atomic
from tagloc.experiments.mapping import map_log, slam_config
from tagloc.experiments.scanfit import scan_fit
from tagloc.geometry import relative
from tagloc.io import load_robot, read_mines

LOGS = ("exp1", "exp2")
URG_FIRST = math.radians((44 - 384) * 360 / 1024)
GEOMETRIES = {
    "documented": {},
    "beams clockwise": {"first_beam_angle": -URG_FIRST, "beam_increment": -2 * math.pi / 1024},
    "BreezySLAM's even 240 deg": {"first_beam_angle": math.radians(-120), "beam_increment": math.radians(240 / 681)},
    "laser on the axle": {"laser_x": 0.0},
    "laser 145 mm behind": {"laser_x": -0.145},
    "no detection margin": {"detection_margin": 0},
}
WINDOW = 10


def window_ratios(odom, slam) -> dict:
    """Median odometry/SLAM ratio of the rotation (windows turning > 0.2 rad) and distance (straight > 0.5 m)."""
    do, ds = relative(odom[:-WINDOW], odom[WINDOW:]), relative(slam[:-WINDOW], slam[WINDOW:])
    turning = np.abs(ds[:, 2]) > 0.2
    dist_o, dist_s = np.hypot(do[:, 0], do[:, 1]), np.hypot(ds[:, 0], ds[:, 1])
    straight = (dist_s > 0.5) & (np.abs(ds[:, 2]) < 0.05)
    return {"rotation": float(np.median(do[turning, 2] / ds[turning, 2])), "rotation_windows": int(turning.sum()),
            "distance": float(np.median(dist_o[straight] / dist_s[straight])), "distance_windows": int(straight.sum())}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    root = shared_root() / "datasets" / "breezyslam-mines"
    cfg = slam_config("default")
    summary: dict = {"load_average_at_start": os.getloadavg(), "cpu_count": os.cpu_count()}
    for name in LOGS:
        run_dir = args.out / name
        cpu0 = time.process_time()
        result, stats = map_log(root / f"{name}.dat", run_dir, cfg, force=True, debug_png=run_dir / "closures.png")
        cpu = time.process_time() - cpu0
        log = read_mines(root / f"{name}.dat")
        k = result.node_scans
        fit_slam = scan_fit(result.poses[k], log.ranges[k], log.angles, log.valid[k], log.laser_in_base, cfg)
        fit_odom = scan_fit(log.odom_poses[k], log.ranges[k], log.angles, log.valid[k], log.laser_in_base, cfg)
        geometry = {}
        for label, values in GEOMETRIES.items():
            alt = read_mines(root / f"{name}.dat", load_robot(None, values))
            geometry[label] = scan_fit(alt.odom_poses, alt.ranges, alt.angles, alt.valid, alt.laser_in_base, cfg)["fit"]
        summary[name] = {
            "scans": stats["scans"], "duration_s": stats["duration_s"], "wall_s": stats["wall_s"], "cpu_s": cpu,
            "realtime_factor": stats["realtime_factor"], "nodes": stats["nodes"],
            "loop_closures": stats["loop_closures"], "loop_rejected": stats["loop_rejected"],
            "scan_fit_slam": fit_slam, "scan_fit_odometry": fit_odom,
            "start_to_end_m": {"slam": float(np.hypot(*(result.poses[-1, :2] - result.poses[0, :2]))),
                               "odometry": float(np.hypot(*(log.odom_poses[-1, :2] - log.odom_poses[0, :2])))},
            "odometry_over_slam": window_ratios(log.odom_poses, result.poses),
            "odometry_scan_fit_by_geometry": geometry,
        }
        s = summary[name]
        print(f"{name}: {s['scans']} scans, {s['duration_s']:.1f} s; wall {s['wall_s']:.2f} s, CPU {cpu:.2f} s, "
              f"{s['realtime_factor']:.1f}x real time; {s['loop_closures']} closures, rejected {s['loop_rejected']}")
        print(f"  scan fit: SLAM {fit_slam['fit']:.3f} ({fit_slam['occupied_cells']} occupied cells), "
              f"odometry {fit_odom['fit']:.3f} ({fit_odom['occupied_cells']})")
        print(f"  start to end: SLAM {s['start_to_end_m']['slam']:.2f} m, odometry "
              f"{s['start_to_end_m']['odometry']:.2f} m; odometry/SLAM rotation "
              f"{s['odometry_over_slam']['rotation']:.3f}, distance {s['odometry_over_slam']['distance']:.3f}")
        print("  odometry scan fit by geometry: " + ", ".join(f"{k} {v:.3f}" for k, v in geometry.items()))
    summary["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    summary["load_average_at_end"] = os.getloadavg()
    args.out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out / "summary.json", json.dumps(summary, indent=2) + "\n")
    print(f"peak RSS {summary['peak_rss_mb']:.0f} MB; wrote {args.out}/summary.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
