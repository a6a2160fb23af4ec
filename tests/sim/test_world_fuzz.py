"""Property-based tests of the world YAML reader (docs/reliability.md)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tagloc.errors import FormatError
from tagloc.sim.world import DOOR, OBSTACLE, ROOM, WALL, World, load_world, world_from_mapping
from tests.fuzzing import dump_yaml, mutated_bytes, mutated_tree, read_or_error

# Coarse numbers keep the YAML short: PyYAML's pure-Python scanner is most of the time per case.
coordinate = st.integers(-10**6, 10**6).map(lambda v: v / 1000)
fraction = st.integers(2, 98).map(lambda v: v / 100)


@st.composite
def worlds(draw):
    """A world as parsed YAML in a w × h box, with the wall length it should get (doors cut out)."""
    x0, y0 = draw(coordinate), draw(coordinate)
    w, h = draw(st.integers(2, 50)), draw(st.integers(2, 50))
    corners = [[x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0, y0 + h]]

    def inside():
        return [x0 + draw(fraction) * w, y0 + draw(fraction) * h]

    ceiling = draw(st.integers(1, 10))
    doors, door_length = [], 0.0
    for k in draw(st.lists(st.integers(0, 3), max_size=4, unique=True)):  # at most one door per outline edge
        t0, t1 = sorted(draw(st.lists(fraction, min_size=2, max_size=2, unique=True)))
        a, b = np.array(corners[k]), np.array(corners[(k + 1) % 4])
        points = [list(a + t0 * (b - a)), list(a + t1 * (b - a))]
        doors.append({"name": f"d{k}", "points": [[float(v) for v in p] for p in points],
                      "glass": draw(st.booleans())})
        door_length += math.dist(*doors[-1]["points"])
    walls = [{"points": [inside() for _ in range(draw(st.integers(2, 3)))]} for _ in range(draw(st.integers(0, 1)))]
    rooms = [{"name": "r", "points": [inside(), inside()]} for _ in range(draw(st.integers(0, 1)))]
    obstacles = [{"name": f"o{k}", "kind": "cabinet", "polygon": [inside() for _ in range(3)]}
                 for k in range(draw(st.integers(0, 1)))]
    ids = draw(st.lists(st.integers(0, 586), max_size=3, unique=True))
    markers = [{"id": i, "x": inside()[0], "y": inside()[1], "z": draw(fraction) * ceiling,
                "yaw": draw(fraction) * 6 - 3} for i in ids]
    nodes = [{"id": k, "pose": [*inside(), 0.0]} for k in range(draw(st.integers(1, 2)))]
    tree = {"name": draw(st.text(min_size=1, max_size=6)), "ceiling_height": ceiling, "outline": corners,
            "walls": walls, "doors": doors, "rooms": rooms, "obstacles": obstacles,
            "markers": {"dictionary": "DICT_APRILTAG_36h11", "size": 0.2, "items": markers},
            "waypoints": {"nodes": nodes, "edges": [[k, k + 1] for k in range(len(nodes) - 1)]}}
    inner = sum(math.dist(p, q) for wall in walls for p, q in zip(wall["points"], wall["points"][1:], strict=False))
    return tree, 2 * (w + h) - door_length + inner


def check_world(world: World) -> None:
    s = len(world.segments)
    assert world.segments.shape == (s, 4) and np.all(np.isfinite(world.segments))
    assert world.segment_kind.shape == world.segment_glass.shape == (s,)
    assert set(world.segment_kind.tolist()) <= {WALL, DOOR, OBSTACLE, ROOM}
    assert np.all(np.isfinite(world.outline)) and len(world.outline) >= 3
    assert math.isfinite(world.ceiling_height) and world.ceiling_height > 0
    m = len(world.marker_ids)
    assert world.marker_poses.shape == (m, 4) and world.marker_sizes.shape == (m,)
    assert np.all(np.isfinite(world.marker_poses)) and np.all(world.marker_sizes > 0)
    read_or_error(world.marker_database)  # a world that loads gives its markers, or says why not


@given(world=worlds(), data=st.data())
def test_world_round_trip_and_mutations(fuzz_dir, world, data):
    # Round trip: the YAML loads to its outline, walls with the doors cut out, obstacles and markers.
    tree, wall_length = world
    path = fuzz_dir / "w.yaml"
    path.write_bytes(dump_yaml(tree))
    w = load_world(path)
    np.testing.assert_array_equal(w.outline, tree["outline"])
    walls = w.segments[w.segment_kind == WALL]
    np.testing.assert_allclose(np.hypot(*(walls[:, 2:] - walls[:, :2]).T).sum(), wall_length, rtol=1e-9)
    assert np.count_nonzero(w.segment_kind == DOOR) == len(tree["doors"])
    assert np.count_nonzero(w.segment_glass) == sum(d["glass"] for d in tree["doors"])
    polygons = [o["polygon"] for o in tree["obstacles"]]
    edges = [(p, q) for poly in polygons for p, q in zip(poly, poly[1:] + poly[:1], strict=True)]
    assert np.count_nonzero(w.segment_kind == OBSTACLE) == sum(p != q for p, q in edges)
    items = tree["markers"]["items"]
    assert w.marker_ids.tolist() == [m["id"] for m in items]
    expected = np.array([[m["x"], m["y"], m["z"], m["yaw"]] for m in items]).reshape(-1, 4)
    np.testing.assert_array_equal(w.marker_poses, expected)
    assert [m.id for m in w.marker_database()] == w.marker_ids.tolist()
    assert w.waypoints.ids.tolist() == [n["id"] for n in tree["waypoints"]["nodes"]]
    check_world(w)

    # Mutation: damage the bytes or the parsed YAML.
    raw = data.draw(mutated_bytes(path.read_bytes())) if data.draw(st.booleans()) else dump_yaml(
        data.draw(mutated_tree(tree)))
    path.write_bytes(raw)
    w = read_or_error(load_world, path)
    if w is not None:
        check_world(w)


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
