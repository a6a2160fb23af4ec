"""Property-based tests of the marker database YAML reader and writer (docs/reliability.md)."""

from __future__ import annotations

import pytest

from tagloc.errors import FormatError
from tagloc.markers.database import marker_db_from_mapping

# Regressions: the smallest failing cases the fuzzing found.


def test_unknown_keys_of_mixed_types():
    with pytest.raises(FormatError, match=r"db: unknown key\(s\) 1, x$"):
        marker_db_from_mapping({"markers": [], 1: 0, "x": 0}, "db")
    with pytest.raises(FormatError, match=r"db: markers\[0\]: unknown key\(s\) None, q$"):
        marker_db_from_mapping({"markers": [{"id": 0, "x": 0, "y": 0, "z": 2, None: 1, "q": 2}]}, "db")


def test_coordinate_beyond_the_float_range():
    with pytest.raises(FormatError, match=r"markers\[0\]: marker 0: x=1000\d+ must be finite"):  # was OverflowError
        marker_db_from_mapping({"markers": [{"id": 0, "x": 10**400, "y": 0, "z": 2}]}, "db")
