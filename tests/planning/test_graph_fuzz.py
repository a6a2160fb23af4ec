"""Property-based tests of the waypoint graph YAML reader (docs/reliability.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tagloc.errors import FormatError
from tagloc.planning.graph import WaypointGraph, graph_from_mapping, load_graph
from tests.fuzzing import dump_yaml, finite_floats, mutated_bytes, mutated_tree, read_or_error


@st.composite
def graphs(draw):
    """A waypoint graph as parsed YAML, with the edge costs it should get."""
    ids = draw(st.lists(st.integers(-10**6, 10**6), min_size=1, max_size=5, unique=True))
    nodes = [{"id": i, "name": draw(st.text(max_size=6)), "pose": [draw(finite_floats) for _ in range(3)]}
             for i in ids]
    edges, costs = [], []
    if len(ids) > 1:
        for _ in range(draw(st.integers(0, 6))):
            a, b = draw(st.lists(st.sampled_from(ids), min_size=2, max_size=2, unique=True))
            cost = draw(st.none() | st.floats(0.0, 1e6))
            edges.append([a, b] if cost is None else {"from": a, "to": b, "cost": cost})
            pa, pb = nodes[ids.index(a)]["pose"], nodes[ids.index(b)]["pose"]
            costs.append(math.hypot(pa[0] - pb[0], pa[1] - pb[1]) if cost is None else cost)
    names = draw(st.lists(st.text(min_size=1, max_size=5).filter(lambda n: n != "mapping"), max_size=2, unique=True))
    routes = {n: {"start": draw(st.sampled_from(ids)), "goal": draw(st.sampled_from(ids))} for n in names}
    return {"nodes": nodes, "edges": edges, "routes": routes}, costs


def check_graph(g: WaypointGraph) -> None:
    n = len(g.ids)
    assert n > 0 and len(set(g.ids.tolist())) == n and len(g.names) == n and g.poses.shape == (n, 3)
    assert np.all(np.isfinite(g.poses)) and np.all(np.isfinite(g.costs)) and np.all(g.costs >= 0)
    assert g.edges.shape == (len(g.costs), 2) and np.all((g.edges >= 0) & (g.edges < n))
    assert np.all(g.edges[:, 0] != g.edges[:, 1])
    for start, goal in g.routes.values():
        assert start in g.ids and goal in g.ids


@given(graph=graphs(), data=st.data())
def test_waypoint_graph_round_trip_and_mutations(fuzz_dir, graph, data):
    # Round trip: the YAML loads to the same nodes, edges (default cost: length), and routes.
    tree, costs = graph
    path = fuzz_dir / "g.yaml"
    path.write_bytes(dump_yaml(tree))
    g = load_graph(path)
    ids = [n["id"] for n in tree["nodes"]]
    assert g.ids.tolist() == ids and list(g.names) == [n["name"] for n in tree["nodes"]]
    np.testing.assert_array_equal(g.poses, [n["pose"] for n in tree["nodes"]])
    pairs = [e if isinstance(e, list) else [e["from"], e["to"]] for e in tree["edges"]]
    assert g.edges.tolist() == [[ids.index(a), ids.index(b)] for a, b in pairs]
    np.testing.assert_allclose(g.costs, costs, rtol=1e-15, atol=0)
    assert g.routes == {n: (r["start"], r["goal"]) for n, r in tree["routes"].items()}
    check_graph(g)

    # Mutation: damage the bytes or the parsed YAML.
    raw = data.draw(mutated_bytes(path.read_bytes())) if data.draw(st.booleans()) else dump_yaml(
        data.draw(mutated_tree(tree)))
    path.write_bytes(raw)
    g = read_or_error(load_graph, path)
    if g is not None:
        check_graph(g)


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
