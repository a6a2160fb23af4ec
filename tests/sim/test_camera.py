"""Ceiling camera renderer: exact perspective checked against the analytic projection and solvePnP."""

import time

import cv2
import numpy as np
import pytest

from tagloc.config import config_from_mapping
from tagloc.errors import ConfigError
from tagloc.geometry import invert, transform_from_rvec
from tagloc.markers.camera import CameraModel, save_camera_info
from tagloc.markers.database import Marker, MarkerDatabase, load_marker_db
from tagloc.sim.camera import CeilingCamera, CeilingCameraConfig


def _detector():
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), params)


def _detect(img):
    corners, ids, _ = _detector().detectMarkers(img)
    if ids is None:
        return {}
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-3)
    return {
        int(i): cv2.cornerSubPix(img, c.reshape(4, 2), (5, 5), (-1, -1), criteria)
        for i, c in zip(ids.ravel(), corners, strict=True)
    }


def test_marker_straight_above_corners_and_pnp():
    db = MarkerDatabase([Marker(7, 1.0, 2.0, 2.5, size=0.2)])
    cam = CeilingCamera(CeilingCameraConfig(camera_in_base=(0, 0, 0.3, 0, 0, 0)), markers=db)
    base = np.array([1.0, 2.0, 0.0])
    img = cam.render(base, np.random.default_rng(1))
    assert img.dtype == np.uint8 and img.shape == (480, 640)
    expected = cam.expected_corners(base)[7]
    # Straight above at 2.2 m: the black square is 0.2 m * fx / 2.2 m wide, centred on the principal point.
    side_px = 0.2 * 615.0 / 2.2
    assert np.allclose(expected.mean(axis=0), [319.5, 239.5], atol=1e-9)
    assert np.allclose(expected[1] - expected[0], [side_px, 0.0], atol=1e-9)
    found = _detect(img)
    assert set(found) == {7}
    assert np.abs(found[7] - expected).max() < 0.5
    h = 0.1
    obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], float)
    ok, rvec, tvec = cv2.solvePnP(obj, found[7], cam.camera.K, cam.camera.dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    assert ok
    truth = invert(cam.camera_in_world(base)) @ db[7].marker_in_map()
    got = transform_from_rvec(rvec, tvec)
    assert np.linalg.norm(got[:3, 3] - truth[:3, 3]) < 0.005
    assert np.allclose(truth[:3, 3], [0.0, 0.0, 2.2], atol=1e-12)


def test_random_poses_subpixel_corners_1080():
    db = load_marker_db("cedri")
    cam = CeilingCamera(CeilingCameraConfig(camera="d435i_1080"), markers=db)
    rng = np.random.default_rng(5)
    errors = []
    for _ in range(8):
        base = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.4, 0.4), rng.uniform(-np.pi, np.pi)])
        found = _detect(cam.render(base, rng))
        for marker_id, uv in cam.expected_corners(base).items():
            errors.append(np.abs(found[marker_id] - uv).max())
    assert len(errors) >= 8
    assert max(errors) < 0.5


def test_distorted_camera_matches_projectpoints(tmp_path):
    k = np.array([[600.0, 0, 322.0], [0, 602.0, 236.0], [0, 0, 1]])
    model = CameraModel(640, 480, k, [-0.12, 0.05, 0.001, -0.0005, 0.0], name="wide")
    path = tmp_path / "wide.yaml"
    save_camera_info(model, path)
    db = MarkerDatabase([Marker(3, 0.5, 0.3, 2.5, yaw=0.4)])
    cam = CeilingCamera(CeilingCameraConfig(camera=str(path)), markers=db)
    base = np.array([0.0, 0.0, 0.2])
    expected = cam.expected_corners(base)[3]
    assert np.linalg.norm(expected.mean(axis=0) - [320, 240]) > 100  # well off-centre: distortion matters
    found = _detect(cam.render(base, np.random.default_rng(2)))
    assert np.abs(found[3] - expected).max() < 0.5


def test_dictionary_mismatch_is_an_error():
    db = MarkerDatabase([Marker(3, 0.0, 0.0, 2.5, dictionary="DICT_5X5_1000")])
    with pytest.raises(ConfigError, match="DICT_5X5_1000"):
        CeilingCamera(CeilingCameraConfig(), markers=db)


def test_config_validation():
    cfg = config_from_mapping(CeilingCameraConfig, {"camera_in_base": [0, 0, 0.25, 0, 0, 0.1], "noise_std": 2})
    assert cfg.camera_in_base == (0.0, 0.0, 0.25, 0.0, 0.0, 0.1) and cfg.noise_std == 2.0
    with pytest.raises(ConfigError, match="unknown parameter"):
        config_from_mapping(CeilingCameraConfig, {"noise": 2})
    with pytest.raises(ValueError, match="camera_in_base"):
        CeilingCameraConfig(camera_in_base=(0, 0, 1))
    with pytest.raises(ValueError, match="exposure_time"):
        CeilingCameraConfig(exposure_time=0.5, rate_hz=10.0)
    assert CeilingCameraConfig().replace(camera="d435i_1080").camera == "d435i_1080"
    with pytest.raises(ValueError, match="noise_std"):
        CeilingCameraConfig().replace(noise_std=-1.0)


def test_realistic_is_seeded_and_fast():
    db = load_marker_db("cedri")
    cam = CeilingCamera(CeilingCameraConfig.realistic(), markers=db)
    base = np.array([3.05, 0.1, 0.5])
    a = cam.render(base, np.random.default_rng(9), turn_rate=0.4, accel=(0.5, 0.0))
    b = cam.render(base, np.random.default_rng(9), turn_rate=0.4, accel=(0.5, 0.0))
    assert np.array_equal(a, b)
    noisy = CeilingCamera(CeilingCameraConfig(noise_std=3.0), markers=db)
    diff = noisy.render(base, np.random.default_rng(3)).astype(float) - noisy.render(base, np.random.default_rng(4))
    assert abs(np.std(diff) - 3.0 * np.sqrt(2.0)) < 0.1  # two independent N(0, 3²) draws, quantised
    assert not np.array_equal(a, cam.render(base, np.random.default_rng(10), 0.4, (0.5, 0.0)))
    plain = CeilingCamera(CeilingCameraConfig(), markers=db)
    t0 = time.perf_counter()
    for _ in range(20):
        plain.render(base, np.random.default_rng(0))
    assert (time.perf_counter() - t0) / 20 < 0.01  # far below the 100 ms frame period at 10 Hz
