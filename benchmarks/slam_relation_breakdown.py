"""Benchmark: where a trajectory's relation error comes from, by relation length and by scan.

Scores ``trajectory.tum`` (``tagloc map`` output) and the log's own odometry against the log's
relations, and prints, for relations grouped by their duration, the count, the mean error and its
share of the mean over all relations. Then the worst relations with their scan indices, their
rotational error and the *overlap* of their two scans: the fraction of the second scan's end points
(up to 30 m) within 0.15 m of the first scan's end points when placed with the relation. A scan
pair that shares no points cannot be matched by any scan matcher. ``--png`` plots each relation's
error against the index of its second scan.

    python benchmarks/slam_relation_breakdown.py fr-clinic /tmp/slam_bench/fr-clinic/trajectory.tum --png err.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from slam_relation_check import _points  # benchmarks/ is on sys.path when run as a script
from slam_relations import DATASETS, shared_root
from tagloc.eval.relations import match_times
from tagloc.geometry import compose, inverse, relative
from tagloc.io import read_carmen, read_relations, read_tum

BANDS = (0.0, 10.0, 100.0, 600.0, np.inf)  # relation durations [s]
NEAR = 0.15  # [m]


def errors(poses_1, poses_2, delta):
    """Translational [m] and signed rotational [deg] error of the relative poses against ``delta`` (K, 3)."""
    err = compose(inverse(delta), relative(poses_1, poses_2))
    return np.hypot(err[:, 0], err[:, 1]), np.degrees(np.arctan2(np.sin(err[:, 2]), np.cos(err[:, 2])))


def overlap(log, a: int, b: int, delta) -> float:
    """Fraction of scan b's end points within ``NEAR`` of scan a's, with base b at ``delta`` in base a."""
    pts = _points(log, b)
    if len(pts) == 0:
        return 0.0
    laser_b_in_a = compose(compose(inverse(log.laser_in_base), delta), log.laser_in_base)
    c, s = np.cos(laser_b_in_a[2]), np.sin(laser_b_in_a[2])
    d, _ = cKDTree(_points(log, a)).query(pts @ np.array([[c, s], [-s, c]]) + laser_b_in_a[:2])
    return float(np.mean(d < NEAR))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", choices=list(DATASETS))
    parser.add_argument("trajectory", type=Path, help="trajectory.tum of tagloc map on that log")
    parser.add_argument("--worst", type=int, default=12, help="how many of the worst relations to list")
    parser.add_argument("--png", type=Path, default=None)
    args = parser.parse_args()
    folder, log_name, relations_name = DATASETS[args.dataset]
    root = shared_root() / "datasets" / folder
    log = read_carmen(root / log_name)
    rel = read_relations(root / relations_name)
    times, poses = read_tum(args.trajectory)
    order = np.argsort(times, kind="stable")
    times, poses = times[order], poses[order]
    i1, i2 = match_times(rel.t1, times), match_times(rel.t2, times)
    s1, s2 = match_times(rel.t1, log.scan_times), match_times(rel.t2, log.scan_times)
    ok = (i1 >= 0) & (i2 >= 0) & (s1 >= 0) & (s2 >= 0)
    i1, i2, s1, s2, delta = i1[ok], i2[ok], s1[ok], s2[ok], rel.delta[ok]
    dt = (rel.t2 - rel.t1)[ok]
    trans, rot = errors(poses[i1], poses[i2], delta)
    odom, _ = errors(log.odom_poses[s1], log.odom_poses[s2], delta)
    print(f"{args.dataset}: {ok.sum()} relations, mean {trans.mean():.4f} m, max {trans.max():.3f} m "
          f"(odometry {odom.mean():.4f} m)")
    print("  duration [s]   relations   mean [m]   share of the mean [m]   odometry mean [m]")
    for lo, hi in zip(BANDS[:-1], BANDS[1:], strict=True):
        m = (dt >= lo) & (dt < hi)
        if m.any():
            print(f"  {lo:5.0f}-{hi:<7.0f} {m.sum():10d} {trans[m].mean():10.3f} {trans[m].sum() / len(trans):18.3f} "
                  f"{odom[m].mean():18.3f}")
    print("  worst: scan 1, scan 2, duration [s], error [m], rotation error [deg], odometry [m], scan overlap")
    for k in np.argsort(-trans)[: args.worst]:
        print(f"  {s1[k]:6d} {s2[k]:6d} {dt[k]:8.0f} {trans[k]:8.2f} {rot[k]:8.2f} {odom[k]:8.2f} "
              f"{overlap(log, int(s1[k]), int(s2[k]), delta[k]):6.2f}")
    if args.png is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from tagloc.atomic import save_figure_atomic

        fig, ax = plt.subplots(figsize=(9, 4), dpi=100)
        ax.semilogy(s2, np.maximum(odom, 1e-4), ".", ms=1.5, color="tab:orange", alpha=0.5, label="odometry")
        ax.semilogy(s2, np.maximum(trans, 1e-4), ".", ms=2, color="tab:blue", label="SLAM")
        ax.set_xlabel("scan index of the relation's second pose")
        ax.set_ylabel("translational error [m]")
        ax.set_title(f"{args.dataset}: relation errors")
        ax.legend()
        fig.tight_layout()
        save_figure_atomic(fig, args.png)
        plt.close(fig)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
