"""World loading, validation and the ground-truth map."""

import copy

import numpy as np
import pytest
import yaml

from tagloc.errors import ConfigError, FormatError
from tagloc.maps import load_map, raycast
from tagloc.markers.database import load_marker_db
from tagloc.sim.lidar import Lidar, LidarConfig
from tagloc.sim.world import export_map, load_world, rasterize, world_from_mapping

ROOM = {
    "name": "room",
    "ceiling_height": 2.5,
    "outline": [[0, 0], [10, 0], [10, 6], [0, 6]],
    "markers": {"size": 0.2, "items": [{"id": 0, "x": 1.0, "y": 1.0}, {"id": 1, "x": 5.0, "y": 3.0}]},
}


def _shoelace(p):
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def test_cedri_has_table_4_1_markers_and_the_dissertation_layout():
    world = load_world("cedri")
    db = load_marker_db("cedri")
    assert list(world.marker_ids) == list(range(20))
    for mid, (x, y, z, yaw), size in zip(world.marker_ids, world.marker_poses, world.marker_sizes, strict=True):
        m = db[int(mid)]
        assert (x, y, z, yaw, size) == (m.x, m.y, m.z, m.yaw, m.size)
    assert tuple(world.marker_poses[0, :3]) == (0.0, 0.0, 2.5)
    xmin, xmax, ymin, ymax = world.bounds
    assert 24 <= xmax - xmin <= 28 and 18 <= ymax - ymin <= 22
    # The narrow door: a 1.0 m gap in the side hallway's entrance, centred near x = 19.65.
    assert world.clearance(np.array([19.65, -1.25])) == pytest.approx(0.5, abs=1e-9)
    assert world.segment_glass.sum() == 10
    db_world = world.marker_database()
    assert db_world[12].x == 19.5 and db_world[12].y == -1.5


def test_rasterised_free_area_matches_the_polygon_area():
    world = load_world("cedri")
    res = 0.05
    grid = rasterize(world, res)
    area = _shoelace(world.outline) - sum(_shoelace(o.polygon) for o in world.obstacles)
    perimeter = np.sum(np.hypot(*(world.segments[:, 2:] - world.segments[:, :2]).T))
    free = grid.free.sum() * res * res
    # Cells along every segment are occupied: at most ~2 cells' width lost along each.
    assert area - 2 * res * perimeter <= free <= area


def test_export_map_round_trips_and_agrees_with_exact_ray_casting(tmp_path):
    world = load_world("cedri")
    path = export_map("cedri", tmp_path, 0.05)
    grid = load_map(path)
    with pytest.raises(ConfigError, match="exists"):
        export_map("cedri", tmp_path, 0.05)
    assert np.array_equal(grid.data, rasterize(world, 0.05).data)
    # The grid's hits lie within one cell diagonal of the true geometry; the exact hits on it.
    lidar = Lidar(LidarConfig(range_sigma=0.0, range_max=8.0), world)
    rng = np.random.default_rng(4)
    for _ in range(5):
        node = world.waypoints.poses[rng.integers(len(world.waypoints.ids)), :2]
        pose = np.array([node[0], node[1], rng.uniform(-np.pi, np.pi)])
        exact = lidar.true_ranges(pose)
        grid_r = raycast(grid, pose[0], pose[1], pose[2] + lidar.config.angles, 8.0)
        both = np.isfinite(exact) & np.isfinite(grid_r)
        assert both.mean() > 0.8
        ang = pose[2] + lidar.config.angles[both]
        for r, tol in ((grid_r[both], 0.05 * np.sqrt(2) + 1e-6), (exact[both], 1e-9)):
            hits = pose[:2] + r[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
            assert world.clearance(hits).max() <= tol
        assert np.all(grid_r[both] <= exact[both] + 1e-9)


def test_duplicate_marker_id_is_one_line_error():
    data = copy.deepcopy(ROOM)
    data["markers"]["items"].append({"id": 1, "x": 2.0, "y": 2.0})
    with pytest.raises(FormatError, match=r"room.yaml: markers.items\[2\]: marker id 1 appears twice"):
        world_from_mapping(data, "room.yaml")


def test_marker_outside_the_walls_is_an_error():
    data = copy.deepcopy(ROOM)
    data["markers"]["items"][1]["x"] = 12.0
    with pytest.raises(FormatError, match=r"marker 1 at \(12, 3\) lies outside the walls"):
        world_from_mapping(data, "room.yaml")


def test_other_bad_worlds(tmp_path):
    with pytest.raises(ConfigError, match="unknown world 'nowhere'"):
        load_world("nowhere")
    data = copy.deepcopy(ROOM)
    data["doors"] = [{"name": "d", "points": [[3, 3], [4, 3]]}]
    with pytest.raises(FormatError, match="door 'd' does not lie on a wall"):
        world_from_mapping(data, "room.yaml")
    data = copy.deepcopy(ROOM)
    data["colour"] = "blue"
    with pytest.raises(FormatError, match="unknown key"):
        world_from_mapping(data, "room.yaml")
    data = copy.deepcopy(ROOM)
    data["markers"]["items"][0]["z"] = 3.0
    with pytest.raises(FormatError, match="ceiling"):
        world_from_mapping(data, "room.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(FormatError, match="not valid YAML"):
        load_world(bad)
    good = tmp_path / "room.yaml"
    good.write_text(yaml.safe_dump(ROOM))
    assert load_world(good).name == "room"


def test_compiled_clearance_equals_the_vectorised_one():
    world = load_world("cedri")
    pts = np.random.default_rng(9).uniform([-2, -18], [26, 4], (200, 2))
    fast = np.array([world.clearance_at(x, y) for x, y in pts])
    np.testing.assert_allclose(fast, world.clearance(pts), atol=1e-12)
