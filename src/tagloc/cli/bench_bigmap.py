"""``tagloc bench bigmap``: a building-sized map (10813 × 6743 cells) through the likelihood field and AMCL."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from tagloc.errors import InputError


def register_bench(bench_subparsers) -> None:
    """Add ``bigmap`` to the ``tagloc bench`` group (created by ``tagloc.cli.bench``)."""
    p = bench_subparsers.add_parser(
        "bigmap", help="load, likelihood field, free-cell index and global localization on a 73 M-cell map",
        description="Draw a procedural building floor of 10813 x 6743 cells at 5 cm (the size of Nav2's and "
                    "beluga's published likelihood-field timings), then time each step in a fresh process: loading "
                    "the PGM, the distance field and the likelihood field (both variants), the free-cell index, and "
                    "global localization with KLD up to --particles. Checks the bars: likelihood field <= 4.5 s, "
                    "peak RSS <= 2 GB.")
    p.add_argument("--json", metavar="OUT", required=True, help="write the results here")
    p.add_argument("--particles", type=int, default=50000, help="max_particles of global localization (default 50000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the map's rooms and of the filter (default 0)")
    p.add_argument("--force", action="store_true", help="overwrite OUT")
    p.set_defaults(func=_bigmap)


def _bigmap(args) -> int:
    from tagloc.atomic import write_text_atomic
    from tagloc.bench.bigmap import report_lines, run_benchmark

    out = Path(args.json)
    if out.exists() and not args.force:
        raise InputError(f"{out} exists (use --force to overwrite)")
    if args.particles < 500:
        raise InputError(f"--particles {args.particles}: must be >= 500 (min_particles)")
    result = run_benchmark(args.particles, args.seed)
    result["command"] = f"tagloc bench bigmap --json {args.json} --particles {args.particles} --seed {args.seed}"
    print("\n".join(report_lines(result)))
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out, json.dumps(result, indent=1, sort_keys=True))
    print(f"wrote {out}", file=sys.stderr)
    return 0
