"""Waypoint graph and Dijkstra routing (the dissertation's ``/robot_cedri`` node).

A graph has nodes with an integer id, a name and a pose ``[x, y, yaw]`` in the map frame,
and undirected edges whose cost defaults to their Euclidean length [m]. The YAML format is
documented in ``docs/sim.md``.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tagloc.errors import FormatError, InputError
from tagloc.yamlio import finite_number, key_names, read_yaml


@dataclass(frozen=True, eq=False)
class WaypointGraph:
    """Waypoints and the corridors between them.

    Parameters
    ----------
    ids : ndarray, shape (N,), int
        Node ids, unique.
    names : tuple of str, length N
        Node names.
    poses : ndarray, shape (N, 3)
        Node poses in the map frame; x, y [m], yaw [rad].
    edges : ndarray, shape (E, 2), int
        Undirected edges as pairs of node *indices* (not ids).
    costs : ndarray, shape (E,)
        Edge costs (default: length [m]).
    routes : dict
        Named routes, ``name -> (start id, goal id)``.
    """

    ids: np.ndarray
    names: tuple
    poses: np.ndarray
    edges: np.ndarray
    costs: np.ndarray
    routes: dict

    def index(self, node_id: int) -> int:
        """Index of the node with id ``node_id``; InputError when there is none."""
        hits = np.flatnonzero(self.ids == node_id)
        if hits.size == 0:
            raise InputError(f"waypoint graph has no node with id {node_id!r}")
        return int(hits[0])

    def label(self, node_id: int) -> str:
        """``"<id> (<name>)"`` for messages."""
        return f"{node_id} ({self.names[self.index(node_id)]})"

    def neighbours(self) -> list[list[tuple[int, float]]]:
        """Adjacency lists over node indices: ``adj[i] = [(j, cost), ...]`` sorted by j."""
        adj: list[list[tuple[int, float]]] = [[] for _ in range(len(self.ids))]
        for (a, b), c in zip(self.edges.tolist(), self.costs.tolist(), strict=True):
            adj[a].append((b, c))
            adj[b].append((a, c))
        for row in adj:
            row.sort()
        return adj

    def shortest_path(self, start_id: int, goal_id: int) -> list[int]:
        """Node ids from ``start_id`` to ``goal_id`` (both included) by Dijkstra.

        Raises InputError when either node is unknown or the two are not connected.
        """
        start, goal = self.index(start_id), self.index(goal_id)
        dist = [math.inf] * len(self.ids)
        prev = [-1] * len(self.ids)
        dist[start] = 0.0
        heap = [(0.0, start)]
        adj = self.neighbours()
        while heap:
            d, u = heapq.heappop(heap)
            if d > dist[u]:
                continue
            if u == goal:
                break
            for v, c in adj[u]:
                if d + c < dist[v]:
                    dist[v] = d + c
                    prev[v] = u
                    heapq.heappush(heap, (d + c, v))
        if not math.isfinite(dist[goal]):
            raise InputError(
                f"no route from waypoint {self.label(start_id)} to {self.label(goal_id)}: they are not connected"
            )
        path = [goal]
        while path[-1] != start:
            path.append(prev[path[-1]])
        return [int(self.ids[i]) for i in reversed(path)]

    def nearest(self, xy) -> int:
        """Id of the node nearest to the point ``xy`` (2,) [m, map frame]."""
        xy = np.asarray(xy, float)
        return int(self.ids[np.argmin(np.hypot(*(self.poses[:, :2] - xy).T))])

    def plan(self, xy, goal_id: int) -> list[int]:
        """Dijkstra route from the node nearest ``xy`` (2,) [m] to ``goal_id``, as ``/robot_cedri`` plans
        from the ``/amcl_pose`` estimate."""
        return self.shortest_path(self.nearest(xy), goal_id)

    def path_length(self, node_ids: list[int]) -> float:
        """Euclidean length [m] of the polyline through ``node_ids``."""
        xy = self.poses[[self.index(i) for i in node_ids], :2]
        return float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))

    def coverage_tour(self, start_id: int) -> list[int]:
        """A closed walk from ``start_id`` that drives along every edge of its component.

        Depth-first over edges in id order: each edge is driven there and back, as a
        teleoperated mapping run through every corridor would.
        """
        adj = self.neighbours()
        used: set[tuple[int, int]] = set()
        seen = {self.index(start_id)}
        tour = [self.index(start_id)]

        def visit(u: int) -> None:
            for v, _ in adj[u]:
                key = (min(u, v), max(u, v))
                if key in used:
                    continue
                used.add(key)
                tour.append(v)
                if v not in seen:
                    seen.add(v)
                    visit(v)
                tour.append(u)

        visit(tour[0])
        return [int(self.ids[i]) for i in tour]

    def route(self, name: str) -> list[int]:
        """Node ids of the named route (see ``routes``), by Dijkstra; ``mapping`` is the coverage tour.

        ``name`` may also be ``"<start>:<goal>"`` with two node ids.
        """
        name = str(name)
        if name == "mapping":
            return self.coverage_tour(int(self.ids[0]))
        if name in self.routes:
            return self.shortest_path(*self.routes[name])
        if ":" in name:
            a, _, b = name.partition(":")
            try:
                return self.shortest_path(int(a), int(b))
            except ValueError:
                pass
        known = ", ".join([*sorted(self.routes), "mapping"])
        raise InputError(f"unknown route {name!r} (known: {known}, or START:GOAL node ids)")


def graph_from_mapping(data, source: str = "waypoint graph") -> WaypointGraph:
    """Build a :class:`WaypointGraph` from the parsed YAML ``data``; FormatError names ``source``."""
    if not isinstance(data, Mapping):
        raise FormatError(f"{source}: expected a mapping with 'nodes' and 'edges'")
    unknown = set(data) - {"nodes", "edges", "routes"}
    if unknown:
        raise FormatError(f"{source}: unknown key(s) {key_names(unknown)}")
    nodes = data.get("nodes")
    if not isinstance(nodes, list) or not nodes:
        raise FormatError(f"{source}: 'nodes' must be a non-empty list")
    ids, names, poses = [], [], []
    for k, node in enumerate(nodes):
        where = f"{source}: nodes[{k}]"
        if not isinstance(node, Mapping) or set(node) - {"id", "name", "pose"} or "id" not in node:
            raise FormatError(f"{where}: expected {{id, name, pose}}, got {node!r}")
        node_id = node["id"]
        if not isinstance(node_id, int) or isinstance(node_id, bool):
            raise FormatError(f"{where}: id {node_id!r} is not an integer")
        if node_id in ids:
            raise FormatError(f"{where}: node id {node_id} appears twice")
        pose = floats_field(node.get("pose"), 3, f"{where}.pose")
        ids.append(node_id)
        names.append(str(node.get("name", node_id)))
        poses.append(pose)
    poses_arr = np.array(poses, float)
    index = {i: k for k, i in enumerate(ids)}
    edges, costs = [], []
    raw_edges = data.get("edges") or []
    if not isinstance(raw_edges, list):
        raise FormatError(f"{source}: 'edges' must be a list")
    for k, edge in enumerate(raw_edges):
        where = f"{source}: edges[{k}]"
        cost = None
        if isinstance(edge, Mapping):
            if set(edge) - {"from", "to", "cost"}:
                raise FormatError(f"{where}: expected {{from, to, cost}}, got {edge!r}")
            pair, cost = [edge.get("from"), edge.get("to")], edge.get("cost")
        else:
            pair = edge
        if not isinstance(pair, list) or len(pair) != 2:
            raise FormatError(f"{where}: expected [from, to], got {edge!r}")
        for node_id in pair:
            if not _known_id(node_id, index):
                raise FormatError(f"{where}: unknown node id {node_id!r}")
        a, b = index[pair[0]], index[pair[1]]
        if a == b:
            raise FormatError(f"{where}: edge from node {pair[0]} to itself")
        length = float(np.hypot(*(poses_arr[a, :2] - poses_arr[b, :2])))
        if cost is not None:
            cost = floats_field([cost], 1, f"{where}.cost")[0]
            if cost < 0:
                raise FormatError(f"{where}: cost {cost} is negative")
        edges.append((a, b))
        costs.append(length if cost is None else cost)
    routes = {}
    raw_routes = data.get("routes") or {}
    if not isinstance(raw_routes, Mapping):
        raise FormatError(f"{source}: 'routes' must be a mapping name -> {{start, goal}}")
    for name, spec in raw_routes.items():
        where = f"{source}: routes.{name}"
        if not isinstance(spec, Mapping) or set(spec) != {"start", "goal"}:
            raise FormatError(f"{where}: expected {{start, goal}}, got {spec!r}")
        for key in ("start", "goal"):
            if not _known_id(spec[key], index):
                raise FormatError(f"{where}.{key}: unknown node id {spec[key]!r}")
        if str(name) == "mapping":
            raise FormatError(f"{where}: the name 'mapping' is reserved for the coverage tour")
        routes[str(name)] = (int(spec["start"]), int(spec["goal"]))
    return WaypointGraph(
        ids=np.array(ids, np.int64),
        names=tuple(names),
        poses=poses_arr,
        edges=np.array(edges, np.int64).reshape(-1, 2),
        costs=np.array(costs, float),
        routes=routes,
    )


def _known_id(value, index: dict) -> bool:
    """True when ``value`` is an integer node id in ``index`` (a list or mapping is not an id)."""
    return isinstance(value, int) and not isinstance(value, bool) and value in index


def load_graph(path: str | Path) -> WaypointGraph:
    """Read a waypoint graph YAML file (format in ``docs/sim.md``)."""
    return graph_from_mapping(read_yaml(path, "waypoint graph"), str(path))


def floats_field(value, n: int, where: str) -> list[float]:
    """``value`` as a list of ``n`` finite floats, or FormatError naming ``where``."""
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise FormatError(f"{where}: expected {n} numbers, got {value!r}")
    out = []
    for v in value:
        if not isinstance(v, (int, float)) or not finite_number(v):
            raise FormatError(f"{where}: {v!r} is not a finite number")
        out.append(float(v))
    return out
