"""The Localizer's fault matrix in the simulator (issue 16, part 3): faults F1-F9, each with markers and AMCL alone.

    .venv/bin/python benchmarks/faults.py --routes 1,2,3 --seeds 0,1,2 --json faults.json

Runs every fault with markers first (route by route, in the order given), then the AMCL-only
twins. Prints one row per run as it finishes and rewrites the JSON (``runs`` and the per-fault
``summary``) after each; ``--resume`` keeps the runs already in the JSON and does only the rest.
The faults are in :mod:`tagloc.bench.faults`.
"""

import argparse
import json
import sys
from pathlib import Path

from tagloc.atomic import write_text_atomic as write_atomic
from tagloc.bench.faults import FAULTS, run_fault, summarize


def _ints(text):
    return [int(v) for v in text.split(",") if v.strip()]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--faults", default=",".join(FAULTS), help="e.g. F1,F4")
    p.add_argument("--routes", type=_ints, default=[1, 2, 3])
    p.add_argument("--seeds", type=_ints, default=[0, 1, 2])
    p.add_argument("--particles", type=int, default=1000)
    p.add_argument("--json", help="write the runs here")
    p.add_argument("--resume", action="store_true", help="keep the runs in --json and skip them")
    args = p.parse_args()
    runs = json.loads(Path(args.json).read_text())["runs"] if args.resume else []
    done = {(r["fault"], r["markers"], r["route"], r["seed"]) for r in runs}
    print("| run | max err [m] | recovered after [s] | after the next fix [s] | goal | fixes |")
    print("|---|---|---|---|---|---|")
    for markers in (True, False):
        for route in args.routes:
            for fault in args.faults.split(","):
                for seed in args.seeds:
                    if (fault, markers, route, seed) in done:
                        continue
                    r = run_fault(fault, markers, route, seed, args.particles)
                    runs.append(r)
                    name = f"{fault}{'' if markers else '-amcl'} r{route} s{seed}"
                    rec = "never" if r["recovered_after_s"] is None else f"{r['recovered_after_s']:.2f}"
                    fix = "-" if r["recovered_after_fix_s"] is None else f"{r['recovered_after_fix_s']:.2f}"
                    print(f"| {name} | {r['max_err_m']:.3f} | {rec} | {fix} | {r['goal_reached']} | "
                          f"{r['fixes_applied']} |", flush=True)
                    if args.json:
                        write_atomic(args.json, json.dumps({"summary": summarize(runs), "runs": runs}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
