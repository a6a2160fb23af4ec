"""Diagnostic for issue 12: how far the hospital SLAM moves when its input moves by a rounding.

``run_slam`` (default preset) maps the whole Freiburg hospital CARMEN log several times, each with
the reader's arrays (:mod:`tagloc.io.laser`: float32 ranges, angles from float32 start and step)
changed by less than any sensor could tell:

- ``float32``: the arrays as read (the reference);
- ``text``: ranges, beam starts and steps as float64 of the log's text (the reader before the float32
  data model: the text has 3 decimals for ranges and 6 for angles, which float32 holds to 4e-6 m and
  6e-8 rad, so rounding the float32 values to those decimals gives the text back, and that is checked),
  and the laser offset as the median of the lines' laser-robot differences (0.22000000797 m);
- ``text_ranges`` / ``text_angles``: only the ranges / only the angles as in ``text``;
- ``offset``: only the laser offset as in ``text`` (8e-9 m more);
- ``heading_ulp``: every odometry heading one float64 step up (about 2e-16 rad).

For each it reports the relation error, the loop closures and the first scans at which its
trajectory departs from the reference by more than 1e-6, 1e-3, 1e-2 and 0.1 m; it prints a table and
writes ``OUT`` (JSON).

    python benchmarks/slam_input_sensitivity.py --out /tmp/sens.json [--variants text offset] [--scans N]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from slam_relations import shared_root  # benchmarks/ is on sys.path when run as a script
from tagloc.eval import relation_errors
from tagloc.experiments.mapping import slam_config
from tagloc.io import read_carmen, read_relations
from tagloc.slam.mapper import run_slam

VARIANTS = ("float32", "text", "text_ranges", "text_angles", "offset", "heading_ulp")
THRESHOLDS_M = (1e-6, 1e-3, 1e-2, 1e-1)


def text_arrays(log):
    """Ranges, beam angles and laser offset as float64 of the log's text (see the module docstring)."""
    ranges = np.round(log.ranges.astype(float), 3)
    if not np.array_equal(ranges.astype(np.float32), log.ranges):
        raise SystemExit("the ranges are not 3-decimal text: cannot rebuild the text values")
    start = np.round(log.angles[:, 0], 6)
    step = np.round(log.angles[:, 1] - log.angles[:, 0], 6)
    angles = start[:, None] + step[:, None] * np.arange(log.angles.shape[1])
    if np.abs(angles - log.angles).max() > 1e-6 * log.angles.shape[1]:
        raise SystemExit("the beam angles are not 6-decimal text")
    d = log.laser_poses[:, :2] - log.odom_poses[:, :2]
    fwd = np.cos(log.odom_poses[:, 2]) * d[:, 0] + np.sin(log.odom_poses[:, 2]) * d[:, 1]
    return ranges, angles, np.array([float(np.median(fwd)), 0.0, 0.0])


def inputs(log, variant: str):
    ranges, angles, odom, laser = log.ranges, log.angles, log.odom_poses, log.laser_in_base
    if variant in ("text", "text_ranges", "text_angles", "offset"):
        t_ranges, t_angles, t_laser = text_arrays(log)
        ranges = t_ranges if variant in ("text", "text_ranges") else ranges
        angles = t_angles if variant in ("text", "text_angles") else angles
        laser = t_laser if variant in ("text", "offset") else laser
    elif variant == "heading_ulp":
        odom = odom.copy()
        odom[:, 2] = np.nextafter(odom[:, 2], np.inf)
    return ranges, angles, odom, laser


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--scans", type=int, default=None, help="only the first N scans")
    args = parser.parse_args()
    folder = shared_root() / "datasets" / "fr-clinic"
    log = read_carmen(folder / "fr-clinic_robotlaser.clf.bz2")
    relations = read_relations(folder / "fr-clinic.relations")
    cfg = slam_config("default")
    n = args.scans or len(log)
    variants = ["float32"] + [v for v in args.variants if v != "float32"]
    summary: dict = {"load_average_at_start": os.getloadavg(), "scans": n}
    reference = None
    for variant in variants:
        ranges, angles, odom, laser = inputs(log, variant)
        cpu0 = time.process_time()
        res = run_slam(log.scan_times[:n], ranges[:n], angles[:n], log.valid[:n], odom[:n], laser, cfg)
        cpu = time.process_time() - cpu0
        err = relation_errors(res.times, res.poses, relations)
        row = {"trans_abs_mean_m": err.trans_abs_mean_m, "trans_abs_std_m": err.trans_abs_std_m,
               "trans_max_m": err.trans_max_m, "rot_abs_mean_deg": err.rot_abs_mean_deg,
               "relations_used": err.relations_used, "loop_closures": res.stats["loop_closures"], "cpu_s": cpu,
               "input_change": {"ranges_max_m": float(np.abs(ranges - log.ranges).max()),
                                "angles_max_rad": float(np.abs(angles - log.angles).max()),
                                "odom_heading_max_rad": float(np.abs(odom[:, 2] - log.odom_poses[:, 2]).max()),
                                "laser_offset_m": float(laser[0] - log.laser_in_base[0])}}
        if reference is None:
            reference = res.poses
        else:
            gap = np.hypot(*(res.poses[:, :2] - reference[:, :2]).T)
            row["max_gap_m"] = float(gap.max())
            row["first_scan_apart"] = {f"{t:g}": (int(np.argmax(gap > t)) if (gap > t).any() else None)
                                       for t in THRESHOLDS_M}
        summary[variant] = row
        apart = row.get("first_scan_apart", {})
        print(f"{variant:<12} {err.trans_abs_mean_m:.4f} ± {err.trans_abs_std_m:.4f} m, "
              f"{err.rot_abs_mean_deg:.3f} deg, max {err.trans_max_m:.2f} m, {row['loop_closures']} closures, "
              f"cpu {cpu:.0f} s; "
              f"apart from float32 at scans {apart}", flush=True)
    summary["load_average_at_end"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
