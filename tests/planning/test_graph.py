"""Dijkstra over waypoint graphs, checked against scipy's csgraph."""

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from tagloc.errors import FormatError, InputError
from tagloc.planning.graph import graph_from_mapping
from tagloc.sim.world import load_world


def _random_graph(rng, n=30, extra=25):
    poses = np.c_[rng.uniform(0, 20, (n, 2)), np.zeros(n)]
    edges = [[int(i), int(rng.integers(i))] for i in range(1, n)]  # a spanning tree
    edges += [[int(a), int(b)] for a, b in rng.integers(n, size=(extra, 2)) if a != b]
    nodes = [{"id": 100 + i, "name": f"n{i}", "pose": p.tolist()} for i, p in enumerate(poses)]
    return graph_from_mapping({"nodes": nodes, "edges": [[100 + a, 100 + b] for a, b in edges]})


def test_dijkstra_costs_equal_scipy():
    rng = np.random.default_rng(2024)
    g = _random_graph(rng)
    n = len(g.ids)
    dense = np.full((n, n), np.inf)
    for (a, b), c in zip(g.edges, g.costs, strict=True):
        dense[a, b] = dense[b, a] = min(dense[a, b], c)
    dense[np.isinf(dense)] = 0.0  # csgraph: 0 = no edge
    ref = dijkstra(csr_matrix(dense), directed=False, indices=0)
    for goal in range(n):
        path = g.shortest_path(100, 100 + goal)
        assert path[0] == 100 and path[-1] == 100 + goal
        assert g.path_length(path) == pytest.approx(ref[goal], abs=1e-9)


def test_coverage_tour_drives_every_edge_and_returns():
    g = _random_graph(np.random.default_rng(5))
    tour = g.coverage_tour(100)
    steps = {tuple(sorted((g.index(u), g.index(v)))) for u, v in zip(tour, tour[1:], strict=False)}
    edges = {tuple(sorted(e)) for e in g.edges.tolist()}
    assert steps == edges
    assert tour[0] == tour[-1] == 100


def test_cedri_routes():
    g = load_world("cedri").waypoints
    route2 = g.route("2")
    assert {12, 13, 20} <= set(route2)
    assert tuple(g.poses[g.index(20), :2]) == (19.75, 0.0)
    assert g.route("1")[0] == 0 and g.route("3")[-1] == 4
    assert g.route("0:19") == [0, 1, 3, 5, 7, 9, 10, 11, 20, 18, 19]
    with pytest.raises(InputError, match="unknown route 'x'"):
        g.route("x")


def test_route_between_unconnected_waypoints_is_an_error():
    data = {
        "nodes": [{"id": i, "name": f"n{i}", "pose": [float(i), 0.0, 0.0]} for i in range(4)],
        "edges": [[0, 1], [2, 3]],
        "routes": {"far": {"start": 0, "goal": 3}},
    }
    g = graph_from_mapping(data, "g.yaml")
    with pytest.raises(InputError, match=r"no route from waypoint 0 \(n0\) to 3 \(n3\): they are not connected"):
        g.route("far")


def test_bad_graphs():
    node = {"id": 1, "name": "a", "pose": [0.0, 0.0, 0.0]}
    with pytest.raises(FormatError, match="node id 1 appears twice"):
        graph_from_mapping({"nodes": [node, node], "edges": []}, "g.yaml")
    with pytest.raises(FormatError, match=r"edges\[0\]: unknown node id 7"):
        graph_from_mapping({"nodes": [node], "edges": [[1, 7]]}, "g.yaml")
    with pytest.raises(FormatError, match="pose: expected 3 numbers"):
        graph_from_mapping({"nodes": [{"id": 1, "pose": [0.0]}]}, "g.yaml")
    with pytest.raises(FormatError, match="routes.r.goal: unknown node id 9"):
        graph_from_mapping({"nodes": [node], "routes": {"r": {"start": 1, "goal": 9}}}, "g.yaml")
