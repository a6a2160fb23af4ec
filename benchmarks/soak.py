"""Soak the Localizer: hours of simulated robot time, RSS, per-window p99 latency and error (issue 16).

    .venv/bin/python benchmarks/soak.py --hours 2 --json soak.json

The same as ``tagloc bench soak``; the JSON is rewritten after every 10-minute window.
"""

import sys

from tagloc.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "soak", *sys.argv[1:]]))
