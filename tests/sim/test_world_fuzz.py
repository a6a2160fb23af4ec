"""Property-based tests of the world YAML reader (docs/reliability.md)."""

from __future__ import annotations

import pytest

from tagloc.errors import FormatError
from tagloc.sim.world import world_from_mapping

BOX = {"name": "box", "ceiling_height": 2.5, "outline": [[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]]}

# Regressions: the smallest failing cases the fuzzing found.


def test_unknown_keys_of_mixed_types():
    with pytest.raises(FormatError, match=r"w: unknown key\(s\) 1, zz$"):
        world_from_mapping({**BOX, 1: 2, "zz": 3}, "w")
