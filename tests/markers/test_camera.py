"""Camera model: calibration files, projection, undistortion, presets, bad input."""

import cv2
import numpy as np
import pytest

from tagloc.errors import ConfigError, FormatError, InputError
from tagloc.markers.camera import (
    CameraModel,
    camera_preset,
    load_camera,
    load_camera_info,
    save_camera_info,
    save_opencv_calibration,
)

K = np.array([[600.0, 0.0, 322.0], [0.0, 602.0, 236.0], [0.0, 0.0, 1.0]])
DIST = np.array([-0.12, 0.05, 0.001, -0.0005, 0.01])


def test_presets():
    hd = camera_preset("d435i_1080")
    assert (hd.width, hd.height) == (1920, 1080)
    assert 60 < np.degrees(2 * np.arctan(hd.width / 2 / hd.fx)) < 75
    vga = camera_preset("d435i_480")
    assert (vga.width, vga.height) == (640, 480)
    with pytest.raises(ConfigError, match="d435i_720"):
        camera_preset("d435i_720")


@pytest.mark.parametrize("suffix", ["ros.yaml", "cv.yaml", "cv.xml"])
def test_round_trip(tmp_path, suffix):
    cam = CameraModel(640, 480, K, DIST, name="test")
    path = tmp_path / suffix
    (save_camera_info if suffix == "ros.yaml" else save_opencv_calibration)(cam, path)
    back = load_camera(path)
    assert (back.width, back.height) == (640, 480)
    assert np.array_equal(back.K, K) and np.array_equal(back.dist, DIST)


def test_projection_matches_opencv_and_undistort_inverts_it():
    cam = CameraModel(640, 480, K, DIST)
    rng = np.random.default_rng(11)
    pts = np.c_[rng.uniform(-0.8, 0.8, (50, 2)), rng.uniform(1.0, 3.0, 50)]
    uv = cam.project(pts)
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, DIST)
    assert np.allclose(uv, ref.reshape(-1, 2), atol=1e-9)
    assert np.allclose(cam.normalize(uv), pts[:, :2] / pts[:, 2:], atol=1e-8)
    ideal = CameraModel(640, 480, K)
    hand = np.c_[600 * pts[:, 0] / pts[:, 2] + 322, 602 * pts[:, 1] / pts[:, 2] + 236]
    assert np.allclose(ideal.project(pts), hand, atol=1e-9)
    assert np.allclose(ideal.undistort_pixels(hand), hand, atol=1e-9)


def test_zero_focal_length_is_a_clear_error(tmp_path):
    path = tmp_path / "zero.yaml"
    save_camera_info(CameraModel(640, 480, K), path)
    path.write_text(path.read_text().replace("- 600.0", "- 0.0"))
    with pytest.raises(FormatError, match=r"zero.yaml: .*focal length fx=0.0"):
        load_camera_info(path)


def test_missing_field_and_unreadable(tmp_path):
    path = tmp_path / "cam.yaml"
    path.write_text("image_width: 640\ncamera_matrix: {rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}\n")
    with pytest.raises(FormatError, match="missing field image_height"):
        load_camera(path)
    with pytest.raises(FormatError, match="cannot read"):
        load_camera(tmp_path / "absent.yaml")


def test_wrong_image_size():
    cam = camera_preset("d435i_480")
    cam.check_image(np.zeros((480, 640), np.uint8))
    cam.check_image(np.zeros((480, 640, 3), np.uint8))
    with pytest.raises(InputError, match="1920x1080 but camera d435i_480 is calibrated for 640x480"):
        cam.check_image(np.zeros((1080, 1920), np.uint8))
