"""``tagloc bench markers``: detection + pose timing and accuracy on rendered ceiling images."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from tagloc.atomic import write_text_atomic
from tagloc.errors import InputError


def register_bench(bench_subparsers) -> None:
    """Add ``markers`` to the ``tagloc bench`` group (created by ``tagloc.cli.bench``)."""
    p = bench_subparsers.add_parser("markers", help="marker detection + pose time and accuracy (rendered images)")
    p.add_argument("--json", required=True, metavar="OUT", help="write the results here (JSON)")
    p.add_argument("--frames", type=int, default=40, help="rendered frames per case (default 40)")
    p.add_argument("--cameras", nargs="+", default=["d435i_480", "d435i_1080"], help="camera presets")
    p.add_argument("--realistic", action="store_true", help="use the realistic-noise camera preset")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--force", action="store_true", help="overwrite OUT")
    p.set_defaults(func=_bench)


def _bench(args) -> int:
    import numpy as np

    from tagloc.bench.markers import BenchConfig, run_benchmark

    out = Path(args.json)
    if out.exists() and not args.force:
        raise InputError(f"{out} exists (use --force to overwrite)")
    if args.frames < 1:
        raise InputError(f"--frames {args.frames}: must be >= 1")
    config = BenchConfig(cameras=tuple(args.cameras), frames=args.frames, realistic=args.realistic)

    def progress(row):
        print(
            f"{row['width']}x{row['height']} markers={row['markers']} {row['mode']:9s} threads={row['threads']}: "
            f"median {row['time_med_ms']:.2f} ms, p95 {row['time_p95_ms']:.2f} ms",
            file=sys.stderr,
        )

    result = run_benchmark(config, np.random.default_rng(args.seed), progress)
    write_text_atomic(out, json.dumps(result, indent=1))
    print(f"wrote {out}")
    return 0
