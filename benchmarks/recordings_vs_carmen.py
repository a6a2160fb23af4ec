"""Benchmark: ``tagloc map`` on a ROS bag against the same log in CARMEN form, scored with the relations.

Issue 11's check: the Freiburg hospital from ``fr-clinic_robotlaser.sort.bag`` must match its CARMEN
ROBOTLASER1 log within 5 % in relation error, and Intel from ``intel.sort.bag`` must stay ≤ 0.025 m. Both
inputs go through the same library call (``tagloc.experiments.mapping.map_log``, as ``tagloc map``),
and ``trajectory.tum`` is scored with ``tagloc.eval.relation_errors`` (as ``tagloc eval relations``).
``--prefix N`` maps only the first N scans (``run_slam`` on the readers' arrays) and scores the
relations inside them: the quick form the test suite runs (tests/experiments/test_mapping_recordings.py).

    python benchmarks/recordings_vs_carmen.py --out /tmp/bag_vs_clf [--datasets fr-clinic intel] [--prefix 300]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from slam_relations import shared_root  # benchmarks/ is on sys.path when run as a script
from tagloc.eval import relation_errors
from tagloc.experiments.mapping import map_log, slam_config
from tagloc.io import read_relations, read_tum

DATASETS = {"fr-clinic": ("fr-clinic", "fr-clinic_robotlaser.sort.bag", "fr-clinic_robotlaser.clf.bz2",
                          "fr-clinic.relations"),
            "intel": ("intel-lab", "intel.sort.bag", "intel.clf.bz2", "intel.relations")}


def prefix_errors(path: Path, relations, n: int, cfg):
    """SLAM on the first ``n`` scans of a log (bag or CARMEN) and its relation errors."""
    from tagloc.io import read_carmen
    from tagloc.io.recordings import is_recording, read_laser_log
    from tagloc.slam.mapper import run_slam

    log = read_laser_log(path) if is_recording(path) else read_carmen(path)
    angles = log.angles[:n] if log.angles.ndim == 2 else log.angles
    result = run_slam(log.scan_times[:n], log.ranges[:n], angles, log.valid[:n], log.odom_poses[:n],
                      log.laser_in_base, cfg)
    return relation_errors(result.times, result.poses, relations)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--datasets", nargs="+", default=list(DATASETS), choices=list(DATASETS))
    parser.add_argument("--preset", default="default")
    parser.add_argument("--prefix", type=int, default=None, help="map only the first N scans")
    args = parser.parse_args()
    root = shared_root() / "datasets"
    cfg = slam_config(args.preset)
    summary = {"load_average_at_start": os.getloadavg(), "prefix": args.prefix}
    for name in args.datasets:
        folder, bag, clf, relations_name = DATASETS[name]
        relations = read_relations(root / folder / relations_name)
        rows = {}
        for kind, log_name in (("bag", bag), ("carmen", clf)):
            cpu0, wall0 = time.process_time(), time.perf_counter()
            if args.prefix:
                err = prefix_errors(root / folder / log_name, relations, args.prefix, cfg)
            else:
                run_dir = args.out / f"{name}-{kind}"
                map_log(root / folder / log_name, run_dir, cfg, force=True, progress=True)
                err = relation_errors(*read_tum(run_dir / "trajectory.tum"), relations)
            row = {k: v for k, v in err.as_dict().items() if k != "unmatched_lines"}
            rows[kind] = {**row, "cpu_s": time.process_time() - cpu0, "wall_s": time.perf_counter() - wall0}
            print(f"{name} {kind}: trans {err.trans_abs_mean_m:.4f} ± {err.trans_abs_std_m:.4f} m, "
                  f"rot {err.rot_abs_mean_deg:.3f} deg, {err.relations_used} relations; "
                  f"cpu {rows[kind]['cpu_s']:.0f} s", flush=True)
        ratio = rows["bag"]["trans_abs_mean_m"] / rows["carmen"]["trans_abs_mean_m"]
        rows["bag_over_carmen"] = ratio
        summary[name] = rows
        print(f"{name}: bag / CARMEN relation error = {ratio:.3f}", flush=True)
    summary["load_average_at_end"] = os.getloadavg()
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
