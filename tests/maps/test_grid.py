import numpy as np
import pytest

from tagloc.errors import FormatError
from tagloc.maps import OccupancyGrid, load_map, save_map


def write_map(tmp_path, pixels, **fields):
    h, w = pixels.shape
    pgm = tmp_path / "m.pgm"
    pgm.write_bytes(f"P5\n{w} {h}\n255\n".encode() + pixels.astype(np.uint8).tobytes())
    meta = {"image": "m.pgm", "resolution": 0.1, "origin": "[1.0, 2.0, 0.0]"}
    meta.update(fields)
    text = "\n".join(f"{k}: {v}" for k, v in meta.items())
    (tmp_path / "m.yaml").write_text(text + "\n")
    return tmp_path / "m.yaml"


PIXELS = np.array([[0, 254, 205], [100, 200, 10]], dtype=np.uint8)


def test_trinary_with_flip(tmp_path):
    grid = load_map(write_map(tmp_path, PIXELS))
    # image top row is the map's highest y: data row 0 is the image's last row.
    # p = (255-v)/255: 100 -> 0.608 (unknown), 200 -> 0.216 (unknown), 10 -> 0.96 (occupied)
    np.testing.assert_array_equal(grid.data, [[-1, -1, 100], [100, 0, -1]])
    assert grid.resolution == 0.1 and grid.origin == (1.0, 2.0, 0.0)


def test_negate(tmp_path):
    grid = load_map(write_map(tmp_path, PIXELS, negate=1))
    # p = v/255: 100 -> 0.39 unknown, 200 -> 0.78 occupied, 10 -> 0.04 free, 205 -> 0.80 occupied
    np.testing.assert_array_equal(grid.data, [[-1, 100, 0], [0, 100, 100]])


def test_scale(tmp_path):
    grid = load_map(write_map(tmp_path, PIXELS, mode="scale"))
    p = (255 - 100) / 255
    expected_mid = int(1 + 98 * (p - 0.196) / (0.65 - 0.196))
    p2 = (255 - 200) / 255
    expected_mid2 = int(1 + 98 * (p2 - 0.196) / (0.65 - 0.196))
    # 205 -> p = 0.19608, just above free_thresh: 1 + 98 * 0.0002 -> 1
    np.testing.assert_array_equal(grid.data, [[expected_mid, expected_mid2, 100], [100, 0, 1]])


def test_raw(tmp_path):
    px = np.array([[0, 100], [50, 1]], dtype=np.uint8)
    grid = load_map(write_map(tmp_path, px, mode="raw"))
    np.testing.assert_array_equal(grid.data, [[50, 1], [0, 100]])


def test_raw_stores_bytes_as_map_server_does(tmp_path):
    """map_server's raw mode puts the byte into int8 data: 255 is -1 (unknown), and negate applies."""
    px = np.array([[255, 200, 128, 127]], dtype=np.uint8)
    np.testing.assert_array_equal(load_map(write_map(tmp_path, px, mode="raw")).data, [[-1, -56, -128, 127]])
    np.testing.assert_array_equal(load_map(write_map(tmp_path, px, mode="raw", negate=1)).data, [[0, 55, 127, -128]])


def test_alpha_channel_follows_map_server():
    """Trinary averages alpha in with the colours; scale leaves it out and marks alpha 0 unknown."""
    from tagloc.maps.grid import pixels_to_occupancy

    rgba = np.array([[[0, 0, 0, 255], [100, 100, 100, 0], [254, 254, 254, 0]]], dtype=np.uint8)
    kw = dict(negate=False, occupied_thresh=0.65, free_thresh=0.196)
    # trinary: means 63.75 (p 0.75, occupied), 75 (p 0.71, occupied), 190.5 (p 0.25, unknown)
    np.testing.assert_array_equal(pixels_to_occupancy(rgba, mode="trinary", **kw), [[100, 100, -1]])
    # scale: means 0 (occupied), 100 (p 0.61, in between but alpha 0: unknown), 254 (free)
    np.testing.assert_array_equal(pixels_to_occupancy(rgba, mode="scale", **kw), [[100, -1, 0]])
    opaque = rgba.copy()
    opaque[..., 3] = 255
    expected = int(1 + 98 * ((255 - 100) / 255 - 0.196) / (0.65 - 0.196))
    np.testing.assert_array_equal(pixels_to_occupancy(opaque, mode="scale", **kw), [[100, expected, 0]])


def test_thresholds_honoured(tmp_path):
    # 100 -> p=0.608 is occupied once occupied_thresh is 0.5; 200 and 205 (p~0.2) become free
    grid = load_map(write_map(tmp_path, PIXELS, occupied_thresh=0.5, free_thresh=0.25))
    np.testing.assert_array_equal(grid.data, [[100, 0, 100], [100, 0, 0]])


def test_roundtrip(tmp_path):
    data = np.array([[0, 100, -1], [100, 0, 0]], dtype=np.int8)
    g = OccupancyGrid(data, 0.05, (-1.0, 0.5, 0.1))
    save_map(g, tmp_path / "out" / "map.yaml")
    back = load_map(tmp_path / "out" / "map.yaml")
    np.testing.assert_array_equal(back.data, data)
    assert back.origin == pytest.approx((-1.0, 0.5, 0.1))


def test_world_cell_corner_convention():
    g = OccupancyGrid(np.zeros((4, 5), np.int8), 0.5, (1.0, 2.0, 0.0))
    r, c = g.world_to_cell(np.array([[1.0, 2.0], [1.49, 2.51], [0.99, 2.0]]))
    np.testing.assert_array_equal(r, [0, 1, 0])
    np.testing.assert_array_equal(c, [0, 0, -1])
    np.testing.assert_allclose(g.cell_to_world(1, 2), [2.25, 2.75])


def test_world_cell_with_origin_yaw():
    g = OccupancyGrid(np.zeros((4, 4), np.int8), 1.0, (0.0, 0.0, np.pi / 2))
    # with the grid turned 90 deg, world +y is the grid's +x (columns)
    r, c = g.world_to_cell(np.array([[-0.5, 2.5]]))
    assert (r[0], c[0]) == (0, 2)
    np.testing.assert_allclose(g.cell_to_world(0, 2), [-0.5, 2.5], atol=1e-12)


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"resolution": -1}, "resolution"),
        ({"resolution": "abc"}, "resolution"),
        ({"origin": "[1, 2]"}, "origin"),
        ({"mode": "fancy"}, "mode"),
        ({"negate": 2}, "negate"),
        ({"occupied_thresh": 0.1}, "free_thresh < occupied_thresh"),
        ({"colour": 3}, "unknown map field"),
    ],
)
def test_malformed_yaml_fields(tmp_path, fields, message):
    with pytest.raises(FormatError, match=message):
        load_map(write_map(tmp_path, PIXELS, **fields))


def test_malformed_files(tmp_path):
    with pytest.raises(FormatError, match="cannot read"):
        load_map(tmp_path / "missing.yaml")
    (tmp_path / "bad.yaml").write_text("image: [unclosed\n")
    with pytest.raises(FormatError, match="not valid YAML"):
        load_map(tmp_path / "bad.yaml")
    path = write_map(tmp_path, PIXELS)
    (tmp_path / "m.pgm").write_bytes(b"P5\n3 2\n255\n\x00\x01")
    with pytest.raises(FormatError, match="truncated"):
        load_map(path)
    (tmp_path / "m.pgm").write_bytes(b"P5\n3 x\n255\n")
    with pytest.raises(FormatError, match="malformed PGM header"):
        load_map(path)
    (tmp_path / "m.pgm").write_bytes(b"not an image at all")
    with pytest.raises(FormatError, match="not a readable image"):
        load_map(path)


def test_grey_image_lookup_equals_the_per_pixel_rule():
    """8-bit grey images go through a 256-entry lookup; it must equal the general per-pixel path."""
    from tagloc.maps.grid import pixels_to_occupancy

    px = np.random.default_rng(8380).integers(0, 256, (40, 50)).astype(np.uint8)
    for mode in ("trinary", "scale", "raw"):
        for negate in (False, True):
            kw = dict(negate=negate, occupied_thresh=0.65, free_thresh=0.196, mode=mode)
            fast, general = pixels_to_occupancy(px, **kw), pixels_to_occupancy(px.astype(np.int16), **kw)
            assert fast.dtype == general.dtype == np.int8
            np.testing.assert_array_equal(fast, general)
            assert len(np.unique(fast)) >= 3
