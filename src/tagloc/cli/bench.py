"""``tagloc bench``: benchmarks. ``tagloc bench amcl`` replays the shared hallway log.

Other modules add ``tagloc bench <name>`` subcommands: ``tagloc/cli/bench_markers.py``, when
it exists, defines ``register_bench(bench_subparsers)`` and is listed in
:data:`BENCH_REGISTRARS` (it must not define ``register``, which would make it a top-level
command).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from tagloc.atomic import write_text_atomic
from tagloc.errors import InputError


def _int_list(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected positive integers, got {text!r}")
    return values


def _str_list(text: str) -> list[str]:
    return [v.strip() for v in text.split(",") if v.strip()]


def _param(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return key.strip(), value.strip()


def _register_amcl(sub) -> None:
    p = sub.add_parser(
        "amcl", help="replay the hallway log with tagloc's AMCL and score it like the peer harness",
        description="Replay shared/bench/data/hallway_log.npz scan by scan, as shared/bench/peer_nav2_amcl.py does, "
        "time every update and score the estimates with the peer's rules.")
    p.add_argument("--log", required=True, help="hallway_log.npz")
    p.add_argument("--model", default="likelihood_field",
                   help="laser model(s), comma-separated: likelihood_field, beam, likelihood_field_prob")
    p.add_argument("--particles", type=_int_list, default=[500, 2000, 5000, 10000], help="e.g. 500,2000,5000,10000")
    p.add_argument("--beams", type=_int_list, default=[60, 180], help="laser_max_beams values, e.g. 60,180")
    p.add_argument("--modes", type=_str_list, default=["tracking", "global"], help="tracking,global")
    p.add_argument("--repeats", type=int, default=1, help="runs per configuration (seeds 1..R)")
    p.add_argument("--max-updates", type=int, default=None, help="stop each run after K updates")
    p.add_argument("--param", type=_param, action="append", default=[], metavar="NAME=VALUE",
                   help="override an AmclConfig parameter in every configuration (repeatable)")
    p.add_argument("--json", help="write the results JSON here")
    p.add_argument("--force", action="store_true", help="overwrite an existing --json file")
    p.add_argument("--compare", help="peer harness JSON (peer_nav2_amcl.py --out) to show beside ours")
    p.set_defaults(func=_amcl)


BENCH_REGISTRARS = [_register_amcl]
try:
    _markers = importlib.import_module("tagloc.cli.bench_markers")
except ModuleNotFoundError as _exc:
    if _exc.name != "tagloc.cli.bench_markers":
        raise
else:
    BENCH_REGISTRARS.append(_markers.register_bench)
BENCH_REGISTRARS.append(importlib.import_module("tagloc.cli.bench_localizer").register_bench)
BENCH_REGISTRARS.append(importlib.import_module("tagloc.cli.bench_soak").register_bench)
BENCH_REGISTRARS.append(importlib.import_module("tagloc.cli.bench_ros").register_bench)
BENCH_REGISTRARS.append(importlib.import_module("tagloc.cli.bench_bigmap").register_bench)


def register(subparsers) -> None:
    p = subparsers.add_parser("bench", help="benchmarks (tagloc bench amcl ...)")
    sub = p.add_subparsers(dest="bench_command", metavar="BENCH")
    for registrar in BENCH_REGISTRARS:
        registrar(sub)

    def usage(args) -> int:
        p.print_help()
        return 2

    p.set_defaults(func=usage)


def _parse_params(pairs) -> dict:
    """``--param NAME=VALUE`` pairs with YAML-typed values (checked by the AmclConfig)."""
    import yaml

    return {key: yaml.safe_load(text) for key, text in pairs}


def amcl_bench(args) -> dict:
    """Run the AMCL benchmark for parsed CLI ``args``; prints progress and the table."""
    import json
    from pathlib import Path

    from tqdm import tqdm

    from tagloc.bench.amcl import TABLE_NOTES, format_table, load_peer_summary, run_benchmark
    from tagloc.models.lidar import LASER_MODELS

    models = _str_list(args.model)
    for m in models:
        if m not in LASER_MODELS:
            raise InputError(f"--model {m!r} is not one of {', '.join(LASER_MODELS)}")
    out = Path(args.json) if args.json else None
    if out is not None and out.exists() and not args.force:
        raise InputError(f"{out} exists; pass --force to overwrite it")
    peer = load_peer_summary(args.compare) if args.compare else None
    params = _parse_params(args.param)
    n_runs = len(models) * len(args.modes) * len(args.particles) * len(args.beams) * args.repeats
    bar = tqdm(total=n_runs, file=sys.stderr, desc="bench amcl", leave=False)

    def progress(line):
        bar.update(1)
        bar.write(line, file=sys.stderr)

    try:
        result = run_benchmark(args.log, models=models, particles=args.particles, beams=args.beams, modes=args.modes,
                               repeats=args.repeats, max_updates=args.max_updates, params=params, progress=progress)
    finally:
        bar.close()
    table = format_table(result["summary"], peer)
    result["table"] = table
    if args.compare:
        result["compare"] = dict(peer_json=str(args.compare), peer_summary=peer)
    print(table)
    print(TABLE_NOTES)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(out, json.dumps(result, indent=1))
        print(f"wrote {out}")
    return result


def _amcl(args) -> int:
    amcl_bench(args)
    return 0
