"""Benchmark: ``tagloc tune`` on one window of a real log, checked on the next window, which no trial saw.

The Intel lab bag (shared/datasets/intel-lab/intel.sort.bag) is cut into window A = [0, T] s and
window B = [T, 2T] s (``tagloc.experiments.recordings.cut_recording``); ``tagloc map`` maps each,
which gives each its map and its reference trajectory. The study tunes on A (``tune_log``, seeds
0..N-1); then the starting config and the tuned one localize B on B's map from B's reference's first
pose (``localize_recording``, what ``tagloc localize`` runs), seeds 0..N-1, scored against B's
reference. Prints the table and writes ``OUT/summary.json``.

    python benchmarks/tune_log.py --out /tmp/tune_log [--window 300] [--trials 20] [--seeds 2] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from slam_relations import shared_root  # benchmarks/ is on sys.path when run as a script
from tagloc.experiments.mapping import map_log
from tagloc.experiments.recordings import cut_recording, localize_recording
from tagloc.experiments.tune import load_space, tune_log
from tagloc.io.tum import read_tum
from tagloc.localizer import LocalizerConfig
from tagloc.maps import load_map
from tagloc.slam.config import SlamConfig

#: The search space: the odometry noise, the laser mixture and the update gate.
SPACE = """odom_alpha1: [0.005, 0.5, log]
odom_alpha2: [0.005, 0.5, log]
odom_alpha3: [0.005, 0.5, log]
odom_alpha4: [0.005, 0.5, log]
laser_sigma_hit: [0.03, 0.3, log]
laser_z_hit: [0.5, 0.99]
laser_z_rand: [0.01, 0.5]
update_min_d: [0.02, 0.3]
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--window", type=float, default=300.0, help="length T of each window [s]")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    bag = shared_root() / "datasets" / "intel-lab" / "intel.sort.bag"
    (out / "space.yaml").write_text(SPACE)
    windows = {}
    for name, (lo, hi) in {"A": (0.0, args.window), "B": (args.window, 2 * args.window)}.items():
        part = out / f"intel_{name}.bag"
        if not part.exists():
            cut_recording(bag, part, lo, hi)
        if not (out / f"map_{name}" / "map.yaml").exists():
            map_log(part, out / f"map_{name}", SlamConfig())
        windows[name] = part
    study = tune_log(load_space(out / "space.yaml"), windows["A"], out / "map_A" / "map.yaml",
                     out / "map_A" / "trajectory.tum", args.seeds, args.trials, out / "tune", workers=args.workers)
    tuned = LocalizerConfig.from_yaml(out / "tune" / "best.yaml")
    grid = load_map(out / "map_B" / "map.yaml")
    ref = read_tum(out / "map_B" / "trajectory.tum")
    check = {}
    for label, cfg in (("start", LocalizerConfig()), ("tuned", tuned)):
        check[label] = []
        for seed in range(args.seeds):
            res = localize_recording(windows["B"], grid, out / f"check_{label}_{seed}", cfg,
                                     initial_pose=tuple(ref[1][0]), ground_truth=ref, seed=seed, force=True)
            check[label].append({k: res.stats[k] for k in ("err_mean_m", "err_p95_m", "err_max_m", "err_scored")})
    ev = study["evaluation"]
    summary = {"window_s": args.window, "trials": study["trials"], "seeds": args.seeds, "best": study["best"],
               "window_A": {"tuned_unseen_seeds": ev["tuned_unseen"]["value"],
                            "start_unseen_seeds": ev["preset_unseen"]["value"],
                            "start_tuning_seeds": ev["preset_tuning_seeds"]["value"]},
               "window_B": check, "command": " ".join(["python", "benchmarks/tune_log.py", *sys.argv[1:]])}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(f"window A (tuning), mean error [m] against tagloc map's trajectory: best trial "
          f"{study['best']['value_tuning_seeds']:.3f}; seeds {ev['seeds_unseen']}: tuned "
          f"{ev['tuned_unseen']['value']:.3f}, start {ev['preset_unseen']['value']:.3f}; "
          f"start on the tuning seeds {ev['preset_tuning_seeds']['value']:.3f}")
    for label, runs in check.items():
        print(f"window B (unseen), {label}: mean " + ", ".join(f"{r['err_mean_m']:.3f}" for r in runs)
              + " m; p95 " + ", ".join(f"{r['err_p95_m']:.3f}" for r in runs)
              + " m; max " + ", ".join(f"{r['err_max_m']:.3f}" for r in runs) + " m (per seed)")


if __name__ == "__main__":
    main()
