"""Simulated worlds: walls, doors, obstacles and ceiling markers as 2D geometry.

A world is loaded from a YAML file (format in ``docs/sim.md``) or by the name of a built-in
world in ``tagloc/data/worlds`` (``cedri``). All geometry is in the map frame [m]. Everything
a LiDAR can hit is flattened into one array of segments, with a flag for glass panes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numba
import numpy as np

from tagloc.errors import ConfigError, FormatError
from tagloc.maps.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from tagloc.planning.graph import WaypointGraph, floats_field, graph_from_mapping
from tagloc.yamlio import key_names, read_yaml

#: Segment kinds in :attr:`World.segment_kind`.
WALL, DOOR, OBSTACLE, ROOM = 0, 1, 2, 3

_TOP_KEYS = {"name", "ceiling_height", "outline", "walls", "doors", "rooms", "obstacles", "markers", "waypoints"}
_EPS = 1e-9
#: Largest |coordinate| [m] in a world file: beyond any building, and small enough that products of
#: coordinates (lengths squared, cross products) stay finite.
MAX_COORDINATE = 1e6


@dataclass(frozen=True)
class Door:
    """A door on a wall: ``points`` (2, 2) [m]; glass panes at LiDAR height when ``glass``."""

    name: str
    points: np.ndarray
    glass: bool


@dataclass(frozen=True)
class Obstacle:
    """A static obstacle (cabinet, vehicle, ...): closed ``polygon`` (K, 2) [m]."""

    name: str
    kind: str
    polygon: np.ndarray


@dataclass(frozen=True, eq=False)
class World:
    """A simulated indoor world.

    Attributes
    ----------
    name : str
    ceiling_height : float
        [m] above the floor.
    outline : ndarray, shape (K, 2)
        Closed polygon of the walkable floor in the map frame [m]; its edges are walls.
    segments : ndarray, shape (S, 4)
        Every LiDAR-blocking segment ``[x0, y0, x1, y1]`` in the map frame [m]: walls (with the
        doors cut out), doors, obstacle edges and room walls.
    segment_kind : ndarray, shape (S,), int8
        :data:`WALL`, :data:`DOOR`, :data:`OBSTACLE` or :data:`ROOM` per segment.
    segment_glass : ndarray, shape (S,), bool
        True for glass door panes (see-through for a LiDAR with ``see_through_glass``).
    doors, obstacles : tuple
        :class:`Door` and :class:`Obstacle` records, for drawing.
    wall_polylines, room_polylines : tuple of ndarray (K, 2)
        The inner walls and the rooms behind glass doors, as given.
    marker_ids : ndarray, shape (M,), int
    marker_poses : ndarray, shape (M, 4)
        x, y, z [m] and yaw [rad] of each ceiling marker in the map frame, facing down; yaw 0 has
        the printed right edge along map +x (the convention of ``tagloc.markers.database``).
    marker_sizes : ndarray, shape (M,)
        Black-square side [m].
    marker_dictionary : str
        OpenCV ArUco dictionary name, e.g. ``DICT_APRILTAG_36h11``.
    waypoints : WaypointGraph or None
    """

    name: str
    ceiling_height: float
    outline: np.ndarray
    segments: np.ndarray
    segment_kind: np.ndarray
    segment_glass: np.ndarray
    doors: tuple
    obstacles: tuple
    wall_polylines: tuple
    room_polylines: tuple
    marker_ids: np.ndarray
    marker_poses: np.ndarray
    marker_sizes: np.ndarray
    marker_dictionary: str
    waypoints: WaypointGraph | None

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) [m] of the outline."""
        return (
            float(self.outline[:, 0].min()),
            float(self.outline[:, 0].max()),
            float(self.outline[:, 1].min()),
            float(self.outline[:, 1].max()),
        )

    def contains(self, xy) -> np.ndarray:
        """True where points ``(..., 2)`` [m] lie inside the outline and outside every obstacle."""
        xy = np.asarray(xy, float)
        inside = points_in_polygon(xy, self.outline)
        for ob in self.obstacles:
            inside &= ~points_in_polygon(xy, ob.polygon)
        return inside

    def clearance(self, xy) -> np.ndarray:
        """Distance [m] from points ``(..., 2)`` to the nearest blocking segment (doors included)."""
        return point_segment_distance(np.asarray(xy, float), self.segments).min(axis=-1)

    def clearance_at(self, x: float, y: float) -> float:
        """:meth:`clearance` of one point (x, y) [m], compiled (for the physics loop)."""
        return _min_segment_distance(float(x), float(y), self.segments)

    def marker_database(self):
        """The markers as a :class:`tagloc.markers.database.MarkerDatabase` (frame convention: docs/markers.md)."""
        from tagloc.markers.database import Marker, MarkerDatabase

        return MarkerDatabase(
            [
                Marker(
                    int(i),
                    float(x),
                    float(y),
                    float(z),
                    yaw=float(yaw),
                    size=float(s),
                    dictionary=self.marker_dictionary,
                )
                for i, (x, y, z, yaw), s in zip(self.marker_ids, self.marker_poses, self.marker_sizes, strict=True)
            ],
            source=f"world {self.name}",
        )

    def marker_table(self) -> list[dict]:
        """Markers as plain records ``{id, x, y, z, yaw, size}`` (SI units), sorted by id."""
        rows = []
        for i, (x, y, z, yaw), s in zip(self.marker_ids, self.marker_poses, self.marker_sizes, strict=True):
            rows.append(
                {"id": int(i), "x": float(x), "y": float(y), "z": float(z), "yaw": float(yaw), "size": float(s)}
            )
        return rows


def points_in_polygon(xy: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd test: True where points ``(..., 2)`` lie inside ``polygon`` (K, 2)."""
    x, y = xy[..., 0][..., None], xy[..., 1][..., None]
    x0, y0 = polygon[:, 0], polygon[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    crosses = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # x_at only matters where crosses
        x_at = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return np.count_nonzero(crosses & (x < x_at), axis=-1) % 2 == 1


def point_segment_distance(xy: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distances ``(..., S)`` [m] from points ``(..., 2)`` to segments ``(S, 4)``."""
    p = xy[..., None, :]
    a = segments[:, :2]
    d = segments[:, 2:] - a
    len2 = np.maximum(np.sum(d * d, axis=-1), _EPS)
    t = np.clip(np.sum((p - a) * d, axis=-1) / len2, 0.0, 1.0)
    closest = a + t[..., None] * d
    return np.linalg.norm(p - closest, axis=-1)


@numba.njit(cache=True, nogil=True)
def _min_segment_distance(px, py, segs):
    best = math.inf
    for j in range(segs.shape[0]):
        ax, ay = segs[j, 0], segs[j, 1]
        dx, dy = segs[j, 2] - ax, segs[j, 3] - ay
        len2 = dx * dx + dy * dy
        t = ((px - ax) * dx + (py - ay) * dy) / len2 if len2 > 0.0 else 0.0
        t = min(max(t, 0.0), 1.0)
        ex, ey = ax + t * dx - px, ay + t * dy - py
        best = min(best, math.sqrt(ex * ex + ey * ey))
    return best


def polyline_segments(points: np.ndarray, closed: bool) -> np.ndarray:
    """Segments ``(≤ K or ≤ K-1, 4)`` of a polyline ``(K, 2)``; a repeated point gives no zero-length segment."""
    end = np.roll(points, -1, axis=0) if closed else points[1:]
    start = points if closed else points[:-1]
    segments = np.concatenate([start, end], axis=1)
    return segments[np.any(start != end, axis=1)]


def _cut_doors(walls: np.ndarray, doors: list[Door], source: str) -> np.ndarray:
    """Remove from ``walls`` (S, 4) the stretches that ``doors`` cover; each door must lie on a wall."""
    pieces = [[(0.0, 1.0)] for _ in range(len(walls))]
    for door in doors:
        p, q = door.points
        placed = False
        for k, (x0, y0, x1, y1) in enumerate(walls):
            d = np.array([x1 - x0, y1 - y0])
            length = float(np.hypot(*d))
            normal = np.array([-d[1], d[0]]) / length
            if abs(np.dot(p - (x0, y0), normal)) > 1e-6 or abs(np.dot(q - (x0, y0), normal)) > 1e-6:
                continue
            t = sorted(float(np.dot(v - (x0, y0), d)) / length**2 for v in (p, q))
            if t[0] < -1e-9 or t[1] > 1 + 1e-9:
                continue
            pieces[k] = [
                part
                for lo, hi in pieces[k]
                for part in ((lo, min(hi, t[0])), (max(lo, t[1]), hi))
                if part[1] - part[0] > 1e-9
            ]
            placed = True
            break
        if not placed:
            raise FormatError(f"{source}: door {door.name!r} does not lie on a wall of the outline or walls")
    out = []
    for (x0, y0, x1, y1), parts in zip(walls, pieces, strict=True):
        for lo, hi in parts:
            out.append([x0 + lo * (x1 - x0), y0 + lo * (y1 - y0), x0 + hi * (x1 - x0), y0 + hi * (y1 - y0)])
    return np.array(out, float).reshape(-1, 4)


def _points(value, where: str, min_points: int) -> np.ndarray:
    if not isinstance(value, list) or len(value) < min_points:
        raise FormatError(f"{where}: expected a list of at least {min_points} [x, y] points")
    points = np.array([floats_field(v, 2, f"{where}[{k}]") for k, v in enumerate(value)], float)
    if np.abs(points).max() > MAX_COORDINATE:
        raise FormatError(f"{where}: coordinates must be within ±{MAX_COORDINATE:g} m")
    return points


def _record(value, keys: set[str], required: set[str], where: str) -> Mapping:
    if not isinstance(value, Mapping):
        raise FormatError(f"{where}: expected a mapping, got {value!r}")
    unknown = set(value) - keys
    if unknown:
        raise FormatError(f"{where}: unknown key(s) {key_names(unknown)}")
    missing = sorted(required - set(value))
    if missing:
        raise FormatError(f"{where}: missing key(s) {', '.join(missing)}")
    return value


def _list(data: Mapping, key: str, source: str) -> list:
    """``data[key]`` as a list (empty when absent or null); FormatError when it is something else."""
    value = data.get(key)
    if value is None:
        return []
    if not isinstance(value, list):
        raise FormatError(f"{source}: {key} must be a list, got {value!r}")
    return value


def _number(value, where: str, positive: bool = False) -> float:
    x = floats_field([value], 1, where)[0]
    if positive and x <= 0:
        raise FormatError(f"{where}: {x} must be positive")
    return x


def world_from_mapping(data, source: str = "world", base_dir: Path | None = None) -> World:
    """Build a :class:`World` from parsed YAML ``data``.

    ``base_dir`` resolves a ``waypoints`` file name; FormatError messages name ``source``.
    """
    data = _record(data, _TOP_KEYS, {"name", "ceiling_height", "outline"}, source)
    ceiling = _number(data["ceiling_height"], f"{source}: ceiling_height", positive=True)
    outline = _points(data["outline"], f"{source}: outline", 3)
    walls = []
    for k, w in enumerate(_list(data, "walls", source)):
        w = _record(w, {"name", "points"}, {"points"}, f"{source}: walls[{k}]")
        walls.append(_points(w["points"], f"{source}: walls[{k}].points", 2))
    rooms = []
    for k, w in enumerate(_list(data, "rooms", source)):
        w = _record(w, {"name", "points"}, {"points"}, f"{source}: rooms[{k}]")
        rooms.append(_points(w["points"], f"{source}: rooms[{k}].points", 2))
    doors = []
    for k, d in enumerate(_list(data, "doors", source)):
        where = f"{source}: doors[{k}]"
        d = _record(d, {"name", "points", "glass"}, {"points"}, where)
        pts = _points(d["points"], f"{where}.points", 2)
        if len(pts) != 2 or np.hypot(*(pts[1] - pts[0])) <= 0:
            raise FormatError(f"{where}.points: a door is one segment of two distinct points")
        glass = d.get("glass", False)
        if not isinstance(glass, bool):
            raise FormatError(f"{where}.glass: {glass!r} is not true/false")
        doors.append(Door(str(d.get("name", f"door_{k}")), pts, glass))
    obstacles = []
    for k, o in enumerate(_list(data, "obstacles", source)):
        where = f"{source}: obstacles[{k}]"
        o = _record(o, {"name", "kind", "polygon"}, {"polygon"}, where)
        obstacles.append(
            Obstacle(
                str(o.get("name", f"obstacle_{k}")),
                str(o.get("kind", "obstacle")),
                _points(o["polygon"], f"{where}.polygon", 3),
            )
        )

    wall_segs = np.concatenate([polyline_segments(outline, True)] + [polyline_segments(w, False) for w in walls])
    wall_segs = _cut_doors(wall_segs, doors, source)
    parts = [
        (wall_segs, WALL, False),
        *[(d.points.reshape(1, 4), DOOR, d.glass) for d in doors],
        *[(polyline_segments(o.polygon, True), OBSTACLE, False) for o in obstacles],
        *[(polyline_segments(r, False), ROOM, False) for r in rooms],
    ]
    segments = np.concatenate([p[0] for p in parts]).astype(np.float64)
    kind = np.concatenate([np.full(len(p[0]), p[1], np.int8) for p in parts])
    glass = np.concatenate([np.full(len(p[0]), p[2], bool) for p in parts])

    ids, poses, sizes, dictionary = _markers(data.get("markers"), ceiling, outline, source)
    waypoints = None
    if data.get("waypoints") is not None:
        waypoints = _waypoints(data["waypoints"], source, base_dir)
        inside = points_in_polygon(waypoints.poses[:, :2], outline)
        if not inside.all():
            k = int(np.flatnonzero(~inside)[0])
            x, y = waypoints.poses[k, :2]
            raise FormatError(f"{source}: waypoint {waypoints.ids[k]} at ({x:g}, {y:g}) lies outside the walls")
    return World(
        name=str(data["name"]),
        ceiling_height=ceiling,
        outline=outline,
        segments=np.ascontiguousarray(segments),
        segment_kind=kind,
        segment_glass=glass,
        doors=tuple(doors),
        obstacles=tuple(obstacles),
        wall_polylines=tuple(walls),
        room_polylines=tuple(rooms),
        marker_ids=ids,
        marker_poses=poses,
        marker_sizes=sizes,
        marker_dictionary=dictionary,
        waypoints=waypoints,
    )


def _markers(spec, ceiling: float, outline: np.ndarray, source: str):
    if spec is None:
        return np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros(0), "DICT_APRILTAG_36h11"
    spec = _record(spec, {"dictionary", "size", "z", "yaw", "items"}, {"items"}, f"{source}: markers")
    dictionary = spec.get("dictionary", "DICT_APRILTAG_36h11")
    if not isinstance(dictionary, str) or not dictionary.startswith("DICT_"):
        raise FormatError(f"{source}: markers.dictionary {dictionary!r} is not an OpenCV DICT_* name")
    defaults = {
        "size": _number(spec.get("size", 0.2), f"{source}: markers.size", positive=True),
        "z": _number(spec.get("z", ceiling), f"{source}: markers.z"),
        "yaw": _number(spec.get("yaw", 0.0), f"{source}: markers.yaw"),
    }
    items = spec["items"]
    if not isinstance(items, list):
        raise FormatError(f"{source}: markers.items must be a list")
    ids, poses, sizes = [], [], []
    for k, m in enumerate(items):
        where = f"{source}: markers.items[{k}]"
        m = _record(m, {"id", "x", "y", "z", "yaw", "size"}, {"id", "x", "y"}, where)
        mid = m["id"]
        if not isinstance(mid, int) or isinstance(mid, bool) or mid < 0:
            raise FormatError(f"{where}: id {mid!r} is not a non-negative integer")
        if mid in ids:
            raise FormatError(f"{where}: marker id {mid} appears twice")
        x, y = _number(m["x"], f"{where}.x"), _number(m["y"], f"{where}.y")
        z = _number(m.get("z", defaults["z"]), f"{where}.z")
        size = _number(m.get("size", defaults["size"]), f"{where}.size", positive=True)
        if not points_in_polygon(np.array([x, y]), outline):
            raise FormatError(f"{where}: marker {mid} at ({x:g}, {y:g}) lies outside the walls")
        if not 0 < z <= ceiling:
            raise FormatError(
                f"{where}: marker {mid} at z={z:g} is not between the floor and the {ceiling:g} m ceiling"
            )
        ids.append(mid)
        poses.append([x, y, z, _number(m.get("yaw", defaults["yaw"]), f"{where}.yaw")])
        sizes.append(size)
    return np.array(ids, np.int64), np.array(poses, float).reshape(-1, 4), np.array(sizes, float), dictionary


def _waypoints(spec, source: str, base_dir: Path | None) -> WaypointGraph:
    if isinstance(spec, Mapping):
        return graph_from_mapping(spec, f"{source}: waypoints")
    if not isinstance(spec, str):
        raise FormatError(f"{source}: waypoints must be a file name or an inline graph")
    path = Path(spec) if base_dir is None else base_dir / spec
    return graph_from_mapping(read_yaml(path, f"the waypoint graph of {source}"), path.name)


def builtin_worlds() -> list[str]:
    """Names of the worlds shipped in ``tagloc/data/worlds``: ``<name>.yaml`` files without an underscore
    (``<name>_waypoints.yaml`` holds a world's waypoint graph)."""
    folder = resources.files("tagloc") / "data" / "worlds"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml") and "_" not in p.name)


def load_world(name_or_path: str | Path) -> World:
    """Load a built-in world by name (``cedri``) or a world YAML file by path."""
    text = str(name_or_path)
    path = Path(text)
    if not (text.endswith((".yaml", ".yml")) or path.exists()):
        if text not in builtin_worlds():
            raise ConfigError(f"unknown world {text!r} (built-in: {', '.join(builtin_worlds())}; or a YAML file path)")
        path = Path(str(resources.files("tagloc") / "data" / "worlds" / f"{text}.yaml"))
    return world_from_mapping(read_yaml(path, "world"), path.name, path.parent)


def rasterize(world: World, resolution: float = 0.05, margin: float = 1.0) -> OccupancyGrid:
    """Ground-truth occupancy grid of ``world``.

    Cells whose centre lies inside the outline are free; every cell a wall, door or obstacle
    edge touches is occupied, and so is an obstacle's inside; the rest (outside, rooms behind
    doors) is unknown. Doors are drawn as walls, glass or not (the map the real robot built had
    paper strips on the glass). The grid spans the outline plus ``margin`` [m].
    """
    if not (math.isfinite(resolution) and resolution > 0):
        raise ConfigError(f"resolution={resolution} must be a positive number of metres")
    xmin, xmax, ymin, ymax = world.bounds
    ox, oy = xmin - margin, ymin - margin
    w = int(math.ceil((xmax - xmin + 2 * margin) / resolution))
    h = int(math.ceil((ymax - ymin + 2 * margin) / resolution))
    grid = OccupancyGrid(np.full((h, w), UNKNOWN, np.int8), resolution, (ox, oy, 0.0))
    rows, cols = np.mgrid[0:h, 0:w]
    centres = grid.cell_to_world(rows, cols)
    data = np.full((h, w), UNKNOWN, np.int8)
    data[points_in_polygon(centres, world.outline)] = FREE
    for ob in world.obstacles:
        data[points_in_polygon(centres, ob.polygon)] = OCCUPIED
    mapped = world.segments[world.segment_kind != ROOM]
    for x0, y0, x1, y1 in mapped:
        n = max(2, int(math.ceil(math.hypot(x1 - x0, y1 - y0) / (resolution / 4))) + 1)
        t = np.linspace(0.0, 1.0, n)
        r, c = grid.world_to_cell(np.stack([x0 + t * (x1 - x0), y0 + t * (y1 - y0)], axis=-1))
        ok = grid.in_bounds(r, c)
        data[r[ok], c[ok]] = OCCUPIED
    return OccupancyGrid(data, resolution, grid.origin)


def export_map(world: str | World, out_dir: str | Path, resolution: float = 0.05, force: bool = False) -> Path:
    """Write :func:`rasterize` of ``world`` as ``<out_dir>/<name>.yaml`` + ``.pgm``; returns the YAML path."""
    from tagloc.maps.grid import save_map

    world = load_world(world) if not isinstance(world, World) else world
    grid = rasterize(world, resolution)
    yaml_path = Path(out_dir) / f"{world.name}.yaml"
    if not force and (yaml_path.exists() or yaml_path.with_suffix(".pgm").exists()):
        raise ConfigError(f"{yaml_path} exists; pass --force to overwrite it")
    return save_map(grid, yaml_path)
