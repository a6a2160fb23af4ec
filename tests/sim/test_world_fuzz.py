"""Property-based tests of the world YAML reader (docs/reliability.md)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from tagloc.errors import FormatError
from tagloc.sim.world import WALL, world_from_mapping

BOX = {"name": "box", "ceiling_height": 2.5, "outline": [[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]]}

# Regressions: the smallest failing cases the fuzzing found.


def test_unknown_keys_of_mixed_types():
    with pytest.raises(FormatError, match=r"w: unknown key\(s\) 1, zz$"):
        world_from_mapping({**BOX, 1: 2, "zz": 3}, "w")


def test_repeated_outline_point_with_a_door():
    # The zero-length wall from the repeated corner took the door (0/0 in its normal, a RuntimeWarning),
    # and the real wall kept its full length.
    outline = [[0.0, 0.0], [0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]
    door = {"name": "d0", "points": [[1.0, 0.0], [1.5, 0.0]]}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        world = world_from_mapping({**BOX, "outline": outline, "doors": [door]}, "w")
    walls = world.segments[world.segment_kind == WALL]
    assert np.hypot(*(walls[:, 2:] - walls[:, :2]).T).sum() == pytest.approx(8.0 - 0.5, abs=1e-12)
    assert len(walls) == 5  # four sides, the bottom one cut in two


@pytest.mark.parametrize("key", ["walls", "rooms", "doors", "obstacles"])
def test_parts_that_are_not_lists(key):
    with pytest.raises(FormatError, match=f"w: {key} must be a list, got 0.5$"):  # was TypeError: not iterable
        world_from_mapping({**BOX, key: 0.5}, "w")


def test_coordinates_beyond_a_building():
    # A door on a wall at 1e308 m squared its length: OverflowError.
    outline = [[0.0, 0.0], [1e308, 0.0], [1e308, 2.0], [0.0, 2.0]]
    door = {"points": [[1.0, 0.0], [1.5, 0.0]]}
    with pytest.raises(FormatError, match=r"w: outline: coordinates must be within ±1e\+06 m$"):
        world_from_mapping({**BOX, "outline": outline, "doors": [door]}, "w")


def test_marker_far_outside_is_outside():
    # 1e308 in the inside test overflowed (a RuntimeWarning) before the answer "outside".
    markers = {"items": [{"id": 0, "x": 1.0, "y": 1e308}]}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(FormatError, match="lies outside the walls"):
            world_from_mapping({**BOX, "markers": markers}, "w")
