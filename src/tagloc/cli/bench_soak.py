"""``tagloc bench soak``: hours of simulated robot time through one Localizer (issue 16, part 4)."""

from __future__ import annotations

import sys
from pathlib import Path

from tagloc.errors import InputError


def register_bench(bench_subparsers) -> None:
    """Add ``soak`` to the ``tagloc bench`` group (created by ``tagloc.cli.bench``)."""
    p = bench_subparsers.add_parser(
        "soak", help="memory, latency and error over hours of simulated robot time",
        description="Drive a CeDRI route back and forth with people and markers through one Localizer, and record "
                    "RSS, p99 wall and CPU time of the calls, the CPU p99 over a fixed probe's CPU time, the "
                    "Localizer's state size, load and error per window (JSON: summary.rss_growth, "
                    "summary.p99_ms, summary.cpu_p99_ms, summary.cpu_p99_rel, summary.state_items, "
                    "summary.err_mean_m).")
    p.add_argument("--hours", type=float, default=2.0, help="robot time [h] (default 2)")
    p.add_argument("--route", type=int, default=1, choices=(1, 2, 3), help="route (default 1)")
    p.add_argument("--particles", type=int, default=1000, help="fixed particle count (default 1000)")
    p.add_argument("--people", type=int, default=4, help="people walking (default 4)")
    p.add_argument("--camera-hz", type=float, default=10.0, help="ceiling frames per second (default 10)")
    p.add_argument("--window", type=float, default=600.0, help="window [s] of robot time (default 600)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", metavar="OUT", help="write the results here (JSON, rewritten after every window)")
    p.add_argument("--force", action="store_true", help="overwrite OUT")
    p.set_defaults(func=_soak)


def _soak(args) -> int:
    from tagloc.bench.soak import run_soak

    out = Path(args.json) if args.json else None
    if out is not None and out.exists() and not args.force:
        raise InputError(f"{out} exists (use --force to overwrite)")
    if args.particles < 1:
        raise InputError(f"--particles {args.particles}: must be >= 1")
    r = run_soak(args.hours, args.route, args.particles, args.people, args.camera_hz, args.window, args.seed,
                 json_path=out)
    s = r["summary"]
    print(f"robot time {s['robot_time_s']:.0f} s in {s['wall_s']:.0f} s wall, {s['events']} events "
          f"({s['events_per_wall_s']:.0f}/s wall), RSS {s['rss_first_mb']:.1f} -> {s['rss_last_mb']:.1f} MB "
          f"(growth {100 * s['rss_growth']:+.2f} %, bar < {100 * s['bar_rss_growth']:.0f} %)")
    for name, key, unit in (("wall", "p99", "ms"), ("CPU", "cpu_p99", "ms"), ("CPU p99 over probe", "cpu_p99_rel", "")):
        f = s[f"{key}_flatness"]
        values = s[f"{key}_ms" if unit else key]
        print(f"{name} {unit + ' ' if unit else ''}per window: "
              + " ".join("-" if v is None else f"{v:.2f}" for v in values)
              + ("" if f is None else
                 f" (last/first {f['last_over_first']:.2f}, slope {100 * f['slope_per_h']:+.1f} %/h)"))
    print("probe CPU ms per window: " + " ".join("-" if v is None else f"{v:.2f}" for v in s["probe_cpu_ms"]))
    print("Localizer state items per window: " + " ".join(str(v) for v in s["state_items"]))
    print("load (1 min) per window: " + " ".join(f"{v:.1f}" for v in s["load_1min"]))
    print("error mean m per window: " + " ".join(f"{v:.3f}" for v in s["err_mean_m"]))
    print(f"laser updates {s['laser_updates']}, fixes {s['fixes']}, drops {s['drops']}")
    if out is not None:
        print(f"wrote {out}", file=sys.stderr)
    return 0
