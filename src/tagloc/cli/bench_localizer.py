"""``tagloc bench localizer``: the Localizer's CPU share and latency at the robot's own rates."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from tagloc.errors import InputError


def register_bench(bench_subparsers) -> None:
    """Add ``localizer`` to the ``tagloc bench`` group (created by ``tagloc.cli.bench``)."""
    p = bench_subparsers.add_parser(
        "localizer", help="real-time budget: CPU share and per-event latency on a simulated run",
        description="Replay a simulated CeDRI route through the Localizer at 50 Hz odometry, 40 Hz 1081-beam "
                    "scans and 10 Hz 640x480 frames, and report the CPU share and latencies (JSON under summary).")
    p.add_argument("--route", type=int, default=1, choices=(1, 2, 3), help="route (default 1)")
    p.add_argument("--particles", type=int, default=2000, help="fixed particle count (default 2000)")
    p.add_argument("--duration", type=float, default=None, help="stop after this much robot time [s]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", metavar="OUT", help="write the results here (JSON)")
    p.add_argument("--force", action="store_true", help="overwrite OUT")
    p.set_defaults(func=_bench)


def _bench(args) -> int:
    from tagloc.bench.localizer import run_localizer_bench
    from tagloc.localizer import write_atomic

    out = Path(args.json) if args.json else None
    if out is not None and out.exists() and not args.force:
        raise InputError(f"{out} exists (use --force to overwrite)")
    if args.particles < 1:
        raise InputError(f"--particles {args.particles}: must be >= 1")
    result = run_localizer_bench(args.route, args.particles, args.duration, args.seed)
    s = result["summary"]
    lines = [f"robot time {s['robot_time_s']:.1f} s, cpu share {s['cpu_share']:.3f} of one core "
             f"(bar < {s['bar_cpu_share']}, target < {s['target_cpu_share']}), peak RSS {s['rss_peak_mb']:.0f} MB"]
    for kind, lat in s["latency_ms"].items():
        if lat["count"]:
            lines.append(f"  {kind:6s} n={lat['count']:5d}  p50 {lat['p50']:7.3f} ms  p99 {lat['p99']:7.3f} ms  "
                         f"max {lat['max']:7.3f} ms")
    lines.append(f"  laser updates {s['laser_updates']}, fixes {s['fixes']}, error mean {s['err_mean_m']:.3f} m")
    print("\n".join(lines))
    if out is not None:
        write_atomic(out, json.dumps(result, indent=1) + "\n")
        print(f"wrote {out}", file=sys.stderr)
    return 0
