"""Benchmark: graph SLAM on the real Intel, ACES and Freiburg hospital logs, scored with the Kümmerle et al. relations.

Runs the same library call as ``tagloc map`` (``tagloc.experiments.mapping.map_log``) on each log, scores
``trajectory.tum`` with ``tagloc.eval.relation_errors``, prints a table and writes
``OUT/summary.json`` plus each run's folder, with ``closures.png`` (the accepted and rejected loop
closures, ``tagloc map --debug-png``). ``--png`` draws the Intel map with the trajectory.

    python benchmarks/slam_relations.py --out /tmp/slam_bench --png docs/img/intel_map.png
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path

from tagloc.atomic import save_figure_atomic, write_text_atomic
from tagloc.eval import relation_errors
from tagloc.experiments.mapping import map_log, slam_config
from tagloc.io import read_relations
from tagloc.maps import load_map

DATASETS = {"intel": ("intel-lab", "intel.clf.bz2", "intel.relations"),
            "aces": ("aces", "aces.clf.bz2", "aces.relations"),
            "fr-clinic": ("fr-clinic", "fr-clinic_robotlaser.clf.bz2", "fr-clinic.relations")}
PUBLISHED = {"intel": "GM 0.031 / 1.3 deg, Cartographer 0.0229 / 0.453 deg",
             "aces": "GM 0.044 / 0.4 deg, Cartographer 0.0375 / 0.373 deg",
             "fr-clinic": "local relations: GM 0.143, Cartographer 0.1078 m"}


def shared_root() -> Path:
    here = Path(__file__).resolve().parents[1]
    for candidate in (os.environ.get("TAGLOC_SHARED"), here.parent / "shared", "/work/shared"):
        if candidate and (Path(candidate) / "datasets").is_dir():
            return Path(candidate)
    sys.exit("shared/datasets not found: set TAGLOC_SHARED")


def draw(run_dir: Path, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from tagloc.io import read_tum

    grid = load_map(run_dir / "map.yaml")
    _, poses = read_tum(run_dir / "trajectory.tum")
    img = np.where(grid.data < 0, 0.8, 1.0 - grid.data / 100.0)
    fig, ax = plt.subplots(figsize=(6, 6), dpi=110)
    ax.imshow(img, cmap="gray", origin="lower", extent=grid.extent, vmin=0, vmax=1, interpolation="nearest")
    ax.plot(poses[:, 0], poses[:, 1], ".", color="tab:red", ms=0.6, alpha=0.5)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("Intel Research Lab: tagloc graph SLAM (5 cm cells)")
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    save_figure_atomic(fig, png)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--datasets", nargs="+", default=list(DATASETS), choices=list(DATASETS))
    parser.add_argument("--preset", default="default")
    parser.add_argument("--png", type=Path, default=None, help="draw the Intel map here")
    args = parser.parse_args()
    root = shared_root() / "datasets"
    cfg = slam_config(args.preset)
    summary = {"load_average_at_start": os.getloadavg(), "cpu_count": os.cpu_count()}
    for name in args.datasets:
        folder, log_name, relations_name = DATASETS[name]
        run_dir = args.out / name
        cpu0 = time.process_time()
        _, stats = map_log(root / folder / log_name, run_dir, cfg, force=True, progress=True,
                           debug_png=run_dir / "closures.png")
        cpu = time.process_time() - cpu0
        from tagloc.io import read_tum

        times, poses = read_tum(run_dir / "trajectory.tum")
        err = relation_errors(times, poses, read_relations(root / folder / relations_name))
        row = {**err.as_dict(), "wall_s": stats["wall_s"], "realtime_factor": stats["realtime_factor"],
               "duration_s": stats["duration_s"], "cpu_s": cpu, "nodes": stats["nodes"],
               "loop_closures": stats["loop_closures"], "loop_rejected": stats["loop_rejected"],
               "peak_rss_mb_so_far": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
        row.pop("unmatched_lines")
        summary[name] = row
        print(f"{name}: trans {err.trans_abs_mean_m:.4f} ± {err.trans_abs_std_m:.4f} m, "
              f"rot {err.rot_abs_mean_deg:.3f} ± {err.rot_abs_std_deg:.3f} deg, used {err.relations_used}, "
              f"max {err.trans_max_m:.3f} m, unmatched {err.relations_unmatched}; "
              f"wall {stats['wall_s']:.1f} s, cpu {cpu:.1f} s "
              f"({stats['realtime_factor']:.1f}x real time)   [published: {PUBLISHED[name]}]", flush=True)
        if name == "intel" and args.png is not None:
            draw(run_dir, args.png)
    summary["load_average_at_end"] = os.getloadavg()
    write_text_atomic(args.out / "summary.json", json.dumps(summary, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
