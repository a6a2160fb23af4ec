"""Diagnostic: how the arrays that reach ``run_slam`` differ between a ROS bag and the same log in CARMEN form.

For each dataset the bag is read with :func:`tagloc.io.recordings.read_laser_log` and the CARMEN log with
:func:`tagloc.io.carmen.read_carmen`, as ``tagloc map`` does. Scans are matched by stamp (nearest, within
1e-4 s), and for every array SLAM takes (times, ranges, beam angles, valid masks, odometry poses,
laser_in_base) it reports the largest difference and how many entries are bit-equal; for the valid masks,
the readings valid in one path and not in the other with their values; for the odometry, how the bag's
odometry stamps sit against its scan stamps and what the replay did (interpolated, nearest across a
jump, exact stamp), against the CARMEN line's own triple. It prints a table and writes ``OUT``
(JSON).

    python benchmarks/reader_arrays.py --out /tmp/arrays.json [--datasets fr-clinic intel]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from slam_relations import shared_root  # benchmarks/ is on sys.path when run as a script
from tagloc.geometry import wrap_angle
from tagloc.io import read_carmen
from tagloc.io.recordings import Odom, Recording, Scan, read_laser_log

DATASETS = {"fr-clinic": ("fr-clinic", "fr-clinic_robotlaser.sort.bag", "fr-clinic_robotlaser.clf.bz2"),
            "intel": ("intel-lab", "intel.sort.bag", "intel.clf.bz2")}
MATCH_TOL = 1e-4


def diff(a, b, mask=None, angle=False) -> dict:
    """Largest |a − b| and the share of bit-equal entries (over ``mask`` when given)."""
    a, b = np.asarray(a), np.asarray(b)
    d = a - b
    if angle:  # wrap only what needs it: wrap_angle itself rounds away a last-bit difference
        d = np.where(np.abs(d) > np.pi, wrap_angle(d), d)
    if mask is not None:
        d, a, b = d[mask], a[mask], b[mask]
    return {"max_abs": float(np.abs(d).max()) if d.size else 0.0, "entries": int(d.size),
            "bit_equal": int(np.count_nonzero(a == b)), "dtype": [str(a.dtype), str(b.dtype)]}


def match(bag_times, clf_times) -> dict:
    """Index of the nearest CARMEN scan for each bag scan, and what is missing, extra or out of order."""
    j = np.clip(np.searchsorted(clf_times, bag_times), 1, len(clf_times) - 1)
    j = np.where(np.abs(clf_times[j - 1] - bag_times) <= np.abs(clf_times[j] - bag_times), j - 1, j)
    ok = np.abs(clf_times[j] - bag_times) <= MATCH_TOL
    used = np.unique(j[ok])
    return {"index": j, "ok": ok, "matched": int(ok.sum()), "bag_only": int((~ok).sum()),
            "carmen_only": int(len(clf_times) - len(used)), "matched_twice": int(ok.sum() - len(used)),
            "out_of_order": int(np.count_nonzero(np.diff(j[ok]) < 0))}


def bag_odometry(path: Path) -> dict:
    """The bag's odometry stamps against its scan stamps, and each scan's nearest / latest-before message."""
    scans, odom_t, odom_p = [], [], []
    with Recording(path) as rec:
        for e in rec.events(["scan", "odom"]):
            if isinstance(e, Scan):
                scans.append(e)
            elif isinstance(e, Odom):
                odom_t.append(e.stamp)
                odom_p.append(e.base_in_odom)
    st = np.array([s.stamp for s in scans])
    ot, op = np.array(odom_t), np.array(odom_p)
    k = np.clip(np.searchsorted(ot, st), 1, len(ot) - 1)
    near = np.where(np.abs(ot[k - 1] - st) <= np.abs(ot[k] - st), k - 1, k)
    before = np.clip(np.searchsorted(ot, st, side="right") - 1, 0, len(ot) - 1)
    return {"scan_times": st, "nearest": op[near], "latest_before": op[before],
            "odom_messages": len(ot), "scans_with_odom_at_stamp": int(np.count_nonzero(ot[near] == st)),
            "max_scan_to_nearest_odom_s": float(np.abs(ot[near] - st).max()),
            "range_min": sorted({s.range_min for s in scans}), "range_max": sorted({s.range_max for s in scans}),
            "geometries": len({(s.angle_min, s.angle_increment, len(s.ranges)) for s in scans})}


def pose_gap(a, b) -> dict:
    """Position and heading differences between two (N, 3) pose arrays."""
    dp = np.hypot(a[:, 0] - b[:, 0], a[:, 1] - b[:, 1])
    dth = np.abs(a[:, 2] - b[:, 2])
    dth = np.where(dth > np.pi, np.abs(wrap_angle(dth)), dth)
    return {"max_m": float(dp.max()), "max_rad": float(dth.max()), "bit_equal_rows": int(np.all(a == b, axis=1).sum()),
            "over_5cm": int(np.count_nonzero(dp > 0.05))}


def compare(bag_path: Path, clf_path: Path) -> dict:
    cpu0 = time.process_time()
    bag = read_laser_log(bag_path)
    clf = read_carmen(clf_path)
    cpu_read = time.process_time() - cpu0
    m = match(bag.scan_times, clf.scan_times)
    j, ok = m.pop("index"), m.pop("ok")
    b = np.flatnonzero(ok)
    c = j[ok]
    width = min(bag.ranges.shape[1], clf.ranges.shape[1])
    bag_r, clf_r = bag.ranges[b, :width], clf.ranges[c, :width]
    bag_v, clf_v = bag.valid[b, :width], clf.valid[c, :width]
    both = bag_v & clf_v
    only_bag, only_clf = bag_v & ~clf_v, clf_v & ~bag_v
    odo = bag_odometry(bag_path)
    out = {
        "bag": str(bag_path), "carmen": str(clf_path), "cpu_read_s": cpu_read,
        "scans": {"bag": len(bag), "carmen": len(clf), **m,
                  "bag_reader": bag.stats.as_dict()},
        "times": diff(bag.scan_times[b], clf.scan_times[c]),
        "ranges_valid_in_both": diff(bag_r, clf_r, both),
        "ranges_bag_equals_float32_of_carmen": bool(np.array_equal(bag_r[both],
                                                                   clf_r[both].astype(np.float32).astype(float))),
        "angles_valid_in_both": diff(bag.angles[b, :width], np.broadcast_to(clf.angles, clf.ranges.shape)[c, :width],
                                     both),
        "valid": {"equal": bool(np.array_equal(bag_v, clf_v)), "valid_only_in_bag": int(only_bag.sum()),
                  "valid_only_in_carmen": int(only_clf.sum()),
                  "values_only_in_bag": sorted({round(float(v), 4) for v in bag_r[only_bag]})[:20],
                  "values_only_in_carmen": sorted({round(float(v), 4) for v in clf_r[only_clf]})[:20],
                  "bag_range_min": odo["range_min"], "bag_range_max": odo["range_max"],
                  "carmen_max_range": clf.max_range,
                  "readings_below_bag_range_min": int(np.count_nonzero((clf_r > 0) & (clf_r < min(odo["range_min"])))),
                  "readings_between_maxima": int(np.count_nonzero(
                      (clf_r >= min(clf.max_range, max(odo["range_max"])))
                      & (clf_r <= max(clf.max_range, max(odo["range_max"])))))},
        "beam_geometries": {"bag": odo["geometries"],
                            "carmen": int(len(np.unique(np.broadcast_to(clf.angles, clf.ranges.shape)[:, :2],
                                                        axis=0)))},
        "odom_poses": {"position": diff(bag.odom_poses[b, :2], clf.odom_poses[c, :2]),
                       "heading": diff(bag.odom_poses[b, 2], clf.odom_poses[c, 2], angle=True),
                       "replay_vs_carmen": pose_gap(bag.odom_poses[b], clf.odom_poses[c])},
        "odom_association": {k: odo[k] for k in ("odom_messages", "scans_with_odom_at_stamp",
                                                 "max_scan_to_nearest_odom_s")},
        "laser_in_base": {"bag": [float(v) for v in bag.laser_in_base],
                          "carmen": [float(v) for v in clf.laser_in_base],
                          **diff(bag.laser_in_base, clf.laser_in_base)},
    }
    # The same scans with the odometry message nearest the scan / the latest before it, against the CARMEN triple.
    at = {round(t, 7): i for i, t in enumerate(odo["scan_times"])}
    rows = np.array([at.get(round(t, 7), -1) for t in bag.scan_times[b]])
    keep = rows >= 0
    for rule in ("nearest", "latest_before"):
        out["odom_association"][f"{rule}_vs_carmen"] = pose_gap(odo[rule][rows[keep]], clf.odom_poses[c[keep]])
    return out


def row(name: str, r: dict) -> str:
    return f"  {name:<22} max |diff| {r['max_abs']:.3g}, bit-equal {r['bit_equal']}/{r['entries']}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--datasets", nargs="+", default=list(DATASETS), choices=list(DATASETS))
    args = parser.parse_args()
    root = shared_root() / "datasets"
    summary = {"load_average": os.getloadavg()}
    for name in args.datasets:
        folder, bag, clf = DATASETS[name]
        r = compare(root / folder / bag, root / folder / clf)
        summary[name] = r
        s = r["scans"]
        print(f"{name}: {s['bag']} bag scans, {s['carmen']} CARMEN scans, {s['matched']} matched "
              f"(bag only {s['bag_only']}, CARMEN only {s['carmen_only']}, out of order {s['out_of_order']})")
        print(row("times", r["times"]))
        print(row("ranges (valid)", r["ranges_valid_in_both"]),
              "; bag == float32(CARMEN):", r["ranges_bag_equals_float32_of_carmen"])
        print(row("angles (valid)", r["angles_valid_in_both"]))
        v = r["valid"]
        print(f"  valid masks            equal {v['equal']}: valid only in bag {v['valid_only_in_bag']} "
              f"{v['values_only_in_bag']}, only in CARMEN {v['valid_only_in_carmen']} {v['values_only_in_carmen']}")
        print(row("odometry x, y", r["odom_poses"]["position"]))
        print(row("odometry heading", r["odom_poses"]["heading"]))
        a = r["odom_association"]
        print(f"  odometry association   {a['odom_messages']} /odom messages, {a['scans_with_odom_at_stamp']} scans "
              f"with one at their stamp; replay vs CARMEN: {r['odom_poses']['replay_vs_carmen']}")
        print(f"                         nearest vs CARMEN: {a['nearest_vs_carmen']}")
        print(f"                         latest before vs CARMEN: {a['latest_before_vs_carmen']}")
        print(row("laser_in_base", r["laser_in_base"]), r["laser_in_base"]["bag"], r["laser_in_base"]["carmen"])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
