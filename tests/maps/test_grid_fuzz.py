"""Property-based tests of the map_server YAML + PGM reader and writer (docs/reliability.md)."""

from __future__ import annotations

import pytest

from tagloc.errors import FormatError
from tagloc.maps import load_map
from tagloc.maps.grid import read_image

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
