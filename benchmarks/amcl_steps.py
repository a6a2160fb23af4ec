"""Time each step of one AMCL update (predict, weigh, resample, estimate) on the hallway log.

    python benchmarks/amcl_steps.py --log ../shared/bench/data/hallway_log.npz \
        --model likelihood_field --particles 5000 --beams 60 [--json OUT]

Tracking replay as ``tagloc bench amcl`` (same configuration and initial pose); prints the median
CPU time (``time.thread_time``, less sensitive to other jobs on a shared machine) and wall time of
each step over the route.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from tagloc.atomic import write_text_atomic
from tagloc.bench.amcl import TRACKING_SIGMA, bench_config, load_log, log_grid, make_filter

STEPS = ("predict", "weigh", "resample", "estimate")


def time_steps(log_path, model: str, particles: int, beams: int, seed: int = 1) -> dict:
    log = load_log(log_path)
    f = make_filter(log, bench_config("tracking", model, particles, beams), seed, log_grid(log))
    f.reset(log["gt_poses"][0], np.diag(np.square(TRACKING_SIGMA)))
    odom, scans = log["odom_poses"], log["scans"]
    f.update(odom[0], scans[0])
    f.estimate()
    cpu = {s: [] for s in STEPS}
    wall = {s: [] for s in STEPS}
    calls = dict(predict=lambda k: f.predict(odom[k - 1], odom[k]), weigh=lambda k: f.weigh(scans[k]),
                 resample=lambda k: f.resample(), estimate=lambda k: f.estimate())
    for k in range(1, len(scans)):
        for step in STEPS:
            c0, w0 = time.thread_time(), time.perf_counter()
            calls[step](k)
            cpu[step].append(time.thread_time() - c0)
            wall[step].append(time.perf_counter() - w0)
    return {s: dict(cpu_med_ms=float(np.median(cpu[s]) * 1e3), wall_med_ms=float(np.median(wall[s]) * 1e3))
            for s in STEPS}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--log", required=True)
    ap.add_argument("--model", default="likelihood_field")
    ap.add_argument("--particles", type=int, default=5000)
    ap.add_argument("--beams", type=int, default=60)
    ap.add_argument("--json")
    args = ap.parse_args()
    res = time_steps(args.log, args.model, args.particles, args.beams)
    for step, r in res.items():
        print(f"{step:<9} cpu {r['cpu_med_ms']:7.3f} ms   wall {r['wall_med_ms']:7.3f} ms")
    print(f"{'sum':<9} cpu {sum(r['cpu_med_ms'] for r in res.values()):7.3f} ms")
    if args.json:
        write_text_atomic(args.json, json.dumps(dict(model=args.model, particles=args.particles, beams=args.beams,
                                                    steps=res), indent=1))


if __name__ == "__main__":
    main()
