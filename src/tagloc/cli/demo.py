"""``tagloc demo``: for now, the AMCL benchmark on the shared hallway log.

The dissertation experiment (AMCL corrected by ceiling markers) is not built yet; until it
is, this command says so and runs ``tagloc bench amcl`` on ``shared/bench/data/hallway_log.npz``.
"""

from __future__ import annotations

import os
from pathlib import Path

from tagloc.errors import InputError

NOTE = ("tagloc demo: the dissertation experiment (AMCL + ceiling-marker correction) is not built yet.\n"
        "Running the AMCL benchmark on the shared hallway log instead (tagloc bench amcl).")


def hallway_log_path(candidates: list[Path] | None = None) -> Path:
    """``bench/data/hallway_log.npz`` in the first of ``candidates`` that has it.

    By default the candidates are ``<repo>/../shared`` and ``$TAGLOC_SHARED``.
    """
    if candidates is None:
        candidates = [Path(__file__).resolve().parents[3].parent / "shared"]
        if os.environ.get("TAGLOC_SHARED"):
            candidates.append(Path(os.environ["TAGLOC_SHARED"]))
    for base in candidates:
        path = base / "bench" / "data" / "hallway_log.npz"
        if path.is_file():
            return path
    looked = ", ".join(str(b / "bench" / "data" / "hallway_log.npz") for b in candidates)
    raise InputError(f"hallway log not found (looked in {looked}); set TAGLOC_SHARED to the shared/ folder")


def register(subparsers) -> None:
    p = subparsers.add_parser("demo", help="the main job; for now the AMCL benchmark on the hallway log",
                              description=NOTE)
    p.add_argument("--json", help="also write the benchmark JSON here")
    p.add_argument("--force", action="store_true", help="overwrite an existing --json file")
    p.set_defaults(func=_demo)


def _demo(args) -> int:
    import argparse

    from tagloc.cli.bench import amcl_bench

    log = hallway_log_path()
    print(NOTE, flush=True)
    bench_args = argparse.Namespace(log=str(log), model="likelihood_field", particles=[2000, 10000], beams=[60],
                                    modes=["tracking", "global"], repeats=1, max_updates=None, param=[],
                                    json=args.json, force=args.force, compare=None)
    amcl_bench(bench_args)
    print("(AMCL benchmark only: the marker experiment will replace this output.)")
    return 0
