"""Property-based tests of the camera_info and OpenCV calibration readers and writers (docs/reliability.md)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from tagloc.errors import FormatError
from tagloc.markers.camera import (
    CameraModel,
    load_camera,
    load_camera_info,
    load_opencv_calibration,
    save_camera_info,
    save_opencv_calibration,
)
from tests.fuzzing import dump_yaml, mutated_bytes, mutated_text, mutated_tree, read_or_error

positive = st.floats(min_value=1e-3, max_value=1e6, allow_subnormal=False)
coefficient = st.floats(min_value=-10.0, max_value=10.0, allow_subnormal=False)


@st.composite
def cameras(draw):
    model = draw(st.sampled_from(["plumb_bob", "rational_polynomial"]))
    n = draw(st.sampled_from([4, 5] if model == "plumb_bob" else [4, 5, 8]))
    k = [[draw(positive), draw(coefficient), draw(positive)], [0.0, draw(positive), draw(positive)], [0.0, 0.0, 1.0]]
    name = draw(st.text(max_size=8))
    return CameraModel(draw(st.integers(1, 10000)), draw(st.integers(1, 10000)), k,
                       draw(st.lists(coefficient, min_size=n, max_size=n)), model, name)


def check_camera(cam: CameraModel) -> None:
    assert isinstance(cam.width, int) and cam.width > 0 and isinstance(cam.height, int) and cam.height > 0
    assert cam.K.shape == (3, 3) and np.all(np.isfinite(cam.K)) and cam.fx > 0 and cam.fy > 0
    assert cam.dist.size in (4, 5, 8) and np.all(np.isfinite(cam.dist))
    assert isinstance(cam.name, str)


@given(cam=cameras(), data=st.data())
def test_camera_info_round_trip_and_mutations(fuzz_dir, cam, data):
    # Round trip: save_camera_info then load_camera gives the same camera.
    path = fuzz_dir / "cam.yaml"
    save_camera_info(cam, path)
    back = load_camera(path)
    assert (back.size, back.name, back.distortion_model) == (cam.size, cam.name, cam.distortion_model)
    np.testing.assert_array_equal(back.K, cam.K)
    np.testing.assert_array_equal(back.dist, cam.dist)

    # Mutation: damage the bytes or the parsed YAML.
    raw = path.read_bytes()
    if data.draw(st.booleans()):
        raw = data.draw(mutated_bytes(raw))
    else:
        raw = dump_yaml(data.draw(mutated_tree(yaml.safe_load(raw))))
    path.write_bytes(raw)
    cam = read_or_error(load_camera_info, path)
    if cam is not None:
        check_camera(cam)


@given(cam=cameras(), suffix=st.sampled_from([".yml", ".xml"]), data=st.data())
def test_opencv_calibration_round_trip_and_mutations(fuzz_dir, cam, suffix, data):
    # Round trip: save_opencv_calibration then load_camera gives the same size, K and coefficients.
    path = fuzz_dir / f"calib{suffix}"
    save_opencv_calibration(cam, path)
    back = load_camera(path)
    assert back.size == cam.size
    np.testing.assert_array_equal(back.K, cam.K)
    np.testing.assert_array_equal(back.dist, cam.dist)

    # Mutation: damage the bytes or the tokens of the text.
    raw = path.read_bytes()
    if data.draw(st.booleans()):
        raw = data.draw(mutated_bytes(raw))
    else:
        raw = data.draw(mutated_text(raw.decode())).encode()
    path.write_bytes(raw)
    cam = read_or_error(load_opencv_calibration, path)
    if cam is not None:
        check_camera(cam)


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
