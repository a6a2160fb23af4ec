"""Property-based tests of the map_server YAML + PGM reader and writer (docs/reliability.md)."""

from __future__ import annotations

import pytest

from tagloc.errors import FormatError
from tagloc.maps import load_map

# Regressions: the smallest failing cases the fuzzing found.


def test_unknown_keys_of_mixed_types(tmp_path):
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnull: 1\nfoo: 2\n")
    with pytest.raises(FormatError, match=r"unknown map field\(s\) None, foo$"):
        load_map(tmp_path / "m.yaml")
