"""Property-based tests of the camera_info and OpenCV calibration readers and writers (docs/reliability.md)."""

from __future__ import annotations

import pytest

from tagloc.errors import FormatError
from tagloc.markers.camera import load_camera_info

# Regressions: the smallest failing cases the fuzzing found.

K = "camera_matrix: {rows: 3, cols: 3, data: [500, 0, 320, 0, 500, 240, 0, 0, 1]}\n"


@pytest.mark.parametrize(
    "text, match",
    [
        ("camera_matrix: {data: [1e400, 0, 320, 0, 500, 240, 0, 0, 1]}\n".replace("1e400", "1" + "0" * 400),
         "camera_matrix.data is not a list of numbers"),  # was OverflowError
        (K + "distortion_model: {a: 1}\n", r"distortion_model=\{'a': 1\} is not one of"),  # was TypeError: unhashable
    ],
)
def test_camera_info_bad_values(tmp_path, text, match):
    path = tmp_path / "cam.yaml"
    path.write_text("image_width: 640\nimage_height: 480\n" + text)
    with pytest.raises(FormatError, match=match):
        load_camera_info(path)
