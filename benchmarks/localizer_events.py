"""The Localizer's adversarial event stream at the full case count (issue 16, part 2).

    .venv/bin/python benchmarks/localizer_events.py --examples 2000 --json events.json

Runs tests/test_localizer_events.py with ``TAGLOC_FUZZ_EXAMPLES`` streams (the suite runs 60)
and prints what the streams exercised: events by kind, frame fates and counted drops. Every
invariant of that test is checked after every event; the run fails if one breaks.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tagloc.atomic import write_text_atomic as write_atomic

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--examples", type=int, default=2000, help="generated streams (default 2000)")
    p.add_argument("--json", help="write the tally here")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        stats = Path(tmp) / "stats.json"
        env = dict(os.environ, TAGLOC_FUZZ_EXAMPLES=str(args.examples), TAGLOC_FUZZ_STATS=str(stats))
        t0 = time.perf_counter()
        rc = subprocess.call([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider",
                              "tests/test_localizer_events.py"], cwd=REPO, env=env)
        wall = time.perf_counter() - t0
        tally = json.loads(stats.read_text()) if stats.exists() else {}
    events = {k.split(":", 1)[1]: sum(v.values()) for k, v in tally.items() if k.startswith("event:")}
    result = {"examples": args.examples, "passed": rc == 0, "wall_s": wall,
              "streams": sum(tally.get("streams", {}).values()), "events": tally.get("checks", {}).get("events", 0),
              "events_by_kind": events, "fates": tally.get("fate", {}), "drops": tally.get("drop", {}),
              "streams_by_config": tally.get("streams", {})}
    print(f"{result['streams']} streams, {result['events']} events, each followed by the invariant checks; "
          f"{'passed' if rc == 0 else 'FAILED'} in {wall:.0f} s")
    print("| event | count |\n|---|---|")
    for k, v in sorted(events.items()):
        print(f"| {k} | {v} |")
    print("| frame fate | count |\n|---|---|")
    for k, v in sorted(result["fates"].items()):
        print(f"| {k} | {v} |")
    print("| drop (status().drops) | count |\n|---|---|")
    for k, v in sorted(result["drops"].items()):
        print(f"| {k} | {v} |")
    if args.json:
        write_atomic(args.json, json.dumps(result, indent=1) + "\n")
    return rc


if __name__ == "__main__":
    sys.exit(main())
