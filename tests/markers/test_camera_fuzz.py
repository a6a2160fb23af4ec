"""Property-based tests of the camera_info and OpenCV calibration readers and writers (docs/reliability.md)."""

from __future__ import annotations

import numpy as np
import pytest

from tagloc.errors import FormatError
from tagloc.markers.camera import load_camera_info, load_opencv_calibration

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


def test_opencv_matrix_without_cols(tmp_path):
    # cv2.FileStorage (OpenCV 5.1) corrupts the heap on this file and the process aborts
    # ("malloc(): invalid size"), so the calibration reader no longer uses it.
    path = tmp_path / "calib.yml"
    path.write_text("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n"
                    "   rows: 3\n   dt: d\n   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]\n")
    with pytest.raises(FormatError, match="camera_matrix must be an opencv-matrix with rows, cols and data"):
        load_opencv_calibration(path)


def test_opencv_files_in_both_dialects(tmp_path):
    # OpenCV 4 writes "%YAML:1.0", OpenCV 5 "%YAML 1.2"; XML has the numbers as text.
    k = "[ 500., 0., 320., 0., 510., 240., 0., 0., 1. ]"
    d = "[ 1.0000000000000001e-05, -2., 0., 0., 3. ]"
    yaml_body = (f"---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n"
                 f"   dt: d\n   data: {k}\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n"
                 f"   dt: d\n   data: {d}\n")
    xml = ("<?xml version=\"1.0\"?>\n<opencv_storage>\n<image_width>640</image_width>\n"
           "<image_height>480</image_height>\n<camera_matrix type_id=\"opencv-matrix\"><rows>3</rows><cols>3</cols>"
           f"<dt>d</dt><data>{k[1:-1].replace(',', '')}</data></camera_matrix>\n"
           "<distortion_coefficients type_id=\"opencv-matrix\"><rows>1</rows><cols>5</cols><dt>d</dt>"
           f"<data>{d[1:-1].replace(',', '')}</data></distortion_coefficients>\n</opencv_storage>\n")
    files = {"a.yml": "%YAML:1.0\n" + yaml_body, "b.yml": "%YAML 1.2\n" + yaml_body, "c.xml": xml}
    for name, text in files.items():
        (tmp_path / name).write_text(text)
        cam = load_opencv_calibration(tmp_path / name)
        assert cam.size == (640, 480) and (cam.fx, cam.fy, cam.cx, cam.cy) == (500.0, 510.0, 320.0, 240.0), name
        np.testing.assert_array_equal(cam.dist, [1.0000000000000001e-05, -2.0, 0.0, 0.0, 3.0])
