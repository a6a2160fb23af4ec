"""Property-based tests of the waypoint graph YAML reader (docs/reliability.md)."""

from __future__ import annotations

import pytest

from tagloc.errors import FormatError
from tagloc.planning.graph import graph_from_mapping

NODES = [{"id": 1, "pose": [0.0, 0.0, 0.0]}, {"id": 2, "pose": [1.0, 0.0, 0.0]}]

# Regressions: the smallest failing cases the fuzzing found.


def test_unknown_keys_of_mixed_types():
    with pytest.raises(FormatError, match=r"g: unknown key\(s\) None, x$"):
        graph_from_mapping({"nodes": NODES, None: 1, "x": 2}, "g")


def test_pose_beyond_the_float_range():
    nodes = [{"id": 1, "pose": [10**400, 0.0, 0.0]}]
    with pytest.raises(FormatError, match=r"nodes\[0\].pose: 1000\d+ is not a finite number"):  # was OverflowError
        graph_from_mapping({"nodes": nodes}, "g")


def test_edges_not_a_list():
    with pytest.raises(FormatError, match="g: 'edges' must be a list$"):  # was TypeError: not iterable
        graph_from_mapping({"nodes": NODES, "edges": float("nan")}, "g")


@pytest.mark.parametrize(
    "extra, match",
    [
        ({"edges": [[[], 2]]}, r"edges\[0\]: unknown node id \[\]"),  # was TypeError: unhashable type: 'list'
        ({"routes": {"r": {"start": {}, "goal": 2}}}, r"routes.r.start: unknown node id \{\}"),
        ({"edges": [[True, 2]]}, r"edges\[0\]: unknown node id True"),  # True == 1 was node 1
    ],
)
def test_node_references_that_are_not_ids(extra, match):
    with pytest.raises(FormatError, match=match):
        graph_from_mapping({"nodes": NODES, **extra}, "g")
