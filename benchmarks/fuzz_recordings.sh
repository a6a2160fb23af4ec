#!/usr/bin/env bash
# The recording-decoding property test (tests/io/test_recordings_fuzz.py) at its full count:
# 1000 cases, or the count given as $1 (the suite runs 100). docs/reliability.md has the figures.
set -euo pipefail
cd "$(dirname "$0")/.."
TAGLOC_FUZZ_BAG_EXAMPLES="${1:-1000}" exec .venv/bin/python -m pytest tests/io/test_recordings_fuzz.py -q \
    -p no:cacheprovider --hypothesis-show-statistics
