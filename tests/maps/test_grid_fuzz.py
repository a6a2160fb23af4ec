"""Property-based tests of the map_server YAML + PGM reader and writer (docs/reliability.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tagloc.errors import FormatError
from tagloc.maps import OccupancyGrid, load_map, save_map
from tagloc.maps.grid import read_image
from tests.fuzzing import dump_yaml, finite_floats, int_arrays, mutated_bytes, mutated_tree, read_or_error

grids = st.builds(
    OccupancyGrid,
    int_arrays(-1, 100, max_side=12),
    st.floats(min_value=1e-4, max_value=1e3, allow_subnormal=False),
    st.tuples(finite_floats, finite_floats, st.floats(-math.pi, math.pi)),
)


def saved_trinary(data: np.ndarray) -> np.ndarray:
    """What map_saver's three bands give back after a save and a trinary load."""
    d = data.astype(int)
    return np.where(d >= 65, 100, np.where((d >= 0) & (d <= 25), 0, -1))


def pgm_bytes(pixels: np.ndarray, maxval: int, binary: bool, comment: str) -> bytes:
    """A PGM file (P5 binary or P2 text) with comments in its header."""
    h, w = pixels.shape
    header = f"{'P5' if binary else 'P2'}\n#{comment}\n{w} {h}\n# size\n{maxval}\n".encode()
    if binary:
        return header + pixels.astype(np.uint8).tobytes()
    return header + "\n".join(" ".join(str(v) for v in row) for row in pixels).encode() + b"\n"


@st.composite
def pgm_images(draw):
    maxval = draw(st.integers(1, 255))
    pixels = draw(int_arrays(0, maxval, max_side=10))
    comment = draw(st.sampled_from(["", " a comment", "#", "P5 1 1 255", "\t9"]))
    return pixels, maxval, draw(st.booleans()), comment


def check_grid(grid: OccupancyGrid) -> None:
    """What a loaded map must satisfy, whatever the file held."""
    assert grid.data.dtype == np.int8 and grid.data.ndim == 2 and grid.data.size > 0
    assert math.isfinite(grid.resolution) and grid.resolution > 0
    assert len(grid.origin) == 3 and all(math.isfinite(v) for v in grid.origin)


@given(grid=grids, image=pgm_images(), data=st.data())
def test_map_round_trip_and_mutations(fuzz_dir, grid, image, data):
    # Round trip: save_map then load_map gives the map_saver bands back, and a hand-written PGM
    # (P2 or P5, any maxval, header comments) reads as its pixels scaled to 0..255.
    back = load_map(save_map(grid, fuzz_dir / "rt.yaml"))
    np.testing.assert_array_equal(back.data, saved_trinary(grid.data))
    assert back.resolution == grid.resolution and back.origin == grid.origin

    pixels, maxval, binary, comment = image
    pgm = pgm_bytes(pixels, maxval, binary, comment)
    (fuzz_dir / "m.pgm").write_bytes(pgm)
    np.testing.assert_array_equal(read_image(fuzz_dir / "m.pgm"), np.rint(pixels * 255.0 / maxval))

    # Mutation: damage the YAML bytes, the parsed YAML or the PGM bytes, in any mode.
    meta = {"image": "m.pgm", "resolution": 0.05, "origin": [-1.0, 2.5, 0.1], "negate": 0, "occupied_thresh": 0.65,
            "free_thresh": 0.196, "mode": data.draw(st.sampled_from(["trinary", "scale", "raw"]))}
    text = dump_yaml(meta)
    target = data.draw(st.sampled_from(["yaml bytes", "yaml tree", "pgm bytes"]))
    if target == "yaml bytes":
        text = data.draw(mutated_bytes(text))
    elif target == "yaml tree":
        text = dump_yaml(data.draw(mutated_tree(meta)))
    else:
        pgm = data.draw(mutated_bytes(pgm))
    (fuzz_dir / "m.pgm").write_bytes(pgm)
    (fuzz_dir / "m.yaml").write_bytes(text)
    grid = read_or_error(load_map, fuzz_dir / "m.yaml")
    if grid is not None:
        check_grid(grid)


# Regressions: the smallest failing cases the fuzzing found.


def test_unknown_keys_of_mixed_types(tmp_path):
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnull: 1\nfoo: 2\n")
    with pytest.raises(FormatError, match=r"unknown map field\(s\) None, foo$"):
        load_map(tmp_path / "m.yaml")


@pytest.mark.parametrize(
    "body, match",
    [
        (b"P2\n1 1\n255\n99999999999999999999999999\n", "non-numeric PGM data"),  # was OverflowError
        (b"P2\n1 1\n255\n300\n", "PGM value 300 exceeds maxval 255"),  # was read as 300 % 256 = 44
        (b"P2\n1 1\n255\n-5\n", "PGM value -5 is negative"),
        (b"P5\n2 1\n100\n\x00\xc8", "PGM value 200 exceeds maxval 100"),  # was scaled to 510 % 256
    ],
)
def test_pgm_values_outside_0_maxval(tmp_path, body, match):
    (tmp_path / "m.pgm").write_bytes(body)
    with pytest.raises(FormatError, match=match):
        read_image(tmp_path / "m.pgm")


def test_empty_image_file(tmp_path):
    (tmp_path / "m.pgm").write_bytes(b"")  # OpenCV's imdecode asserted on the empty buffer (cv2.error)
    with pytest.raises(FormatError, match="not a readable image"):
        read_image(tmp_path / "m.pgm")


@pytest.mark.parametrize(
    "fields, match",
    [
        ("resolution: 1" + "0" * 400, "field 'resolution' has invalid value"),  # was OverflowError
        ("resolution: 0.05\nnegate: .inf", "field 'negate' has invalid value inf"),  # int(inf): OverflowError
    ],
)
def test_numbers_beyond_the_float_range(tmp_path, fields, match):
    (tmp_path / "m.yaml").write_text(f"image: m.pgm\norigin: [0, 0, 0]\n{fields}\n")
    with pytest.raises(FormatError, match=match):
        load_map(tmp_path / "m.yaml")
