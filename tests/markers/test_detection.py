"""Detector: dictionaries, corner refinement accuracy, ROI mode, bad input."""

import cv2
import numpy as np
import pytest

from tagloc.errors import InputError
from tagloc.markers.database import Marker, MarkerDatabase, load_marker_db
from tagloc.markers.detection import DetectorConfig, MarkerDetector
from tagloc.sim.camera import CeilingCamera, CeilingCameraConfig


def _render(config, db, base, seed=0):
    cam = CeilingCamera(config, markers=db)
    return cam, cam.render(np.asarray(base, float), np.random.default_rng(seed))


@pytest.mark.parametrize("refinement, bound", [("edges", 0.15), ("subpix", 0.6)])
def test_corner_accuracy_blurred(refinement, bound):
    db = load_marker_db("cedri")
    cam = CeilingCamera(CeilingCameraConfig(blur_sigma=0.8), markers=db)
    det = MarkerDetector(DetectorConfig(corner_refinement=refinement), cam.camera)
    rng = np.random.default_rng(51)
    err = []
    for _ in range(6):
        base = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.4, 0.4), rng.uniform(-np.pi, np.pi)])
        found = {d.id: d.corners for d in det.detect(cam.render(base, rng))}
        err += [np.abs(found[i] - uv).max() for i, uv in cam.expected_corners(base).items()]
    assert max(err) < bound  # measured: edges 0.02 px, subpix 0.35 px (pulled inwards by the blur)


def test_other_dictionary_and_colour_image():
    db = MarkerDatabase([Marker(123, 0.0, 0.0, 2.5, dictionary="DICT_5X5_1000")])
    _, img = _render(CeilingCameraConfig(dictionary="DICT_5X5_1000"), db, [0.02, 0.01, 0.3])
    colour = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    assert [d.id for d in MarkerDetector(DetectorConfig(dictionary="DICT_5X5_1000")).detect(colour)] == [123]
    assert MarkerDetector(DetectorConfig()).detect(img) == []  # not an AprilTag


def test_quality_figures():
    db = load_marker_db("cedri")
    cam, img = _render(CeilingCameraConfig(), db, [0.0, 0.0, 0.0])
    (d,) = MarkerDetector(DetectorConfig(), cam.camera).detect(img)
    assert d.side_px == pytest.approx(0.2 * 615 / 2.2, abs=0.1)
    assert d.contrast == pytest.approx(225 - 30, abs=10)
    assert d.edge_rms < 0.05


def test_rois_find_the_same_corners():
    db = load_marker_db("cedri")
    cam, img = _render(CeilingCameraConfig(camera="d435i_1080"), db, [6.1, 0.7, 1.5])
    det = MarkerDetector(DetectorConfig(), cam.camera)
    full = {d.id: d.corners for d in det.detect(img)}
    assert len(full) >= 2
    rois = []
    for uv in cam.expected_corners(np.array([6.13, 0.68, 1.52])).values():  # a slightly wrong prediction
        (x0, y0), (x1, y1) = uv.min(axis=0), uv.max(axis=0)
        pad = 0.5 * (x1 - x0) + 10
        rois.append((x0 - pad, y0 - pad, x1 + pad, y1 + pad))
    roi = {d.id: d.corners for d in det.detect_in_rois(img, rois)}
    assert set(roi) == set(full)
    for i in full:
        assert np.abs(roi[i] - full[i]).max() < 0.05


def test_bad_input():
    det = MarkerDetector(DetectorConfig(), CeilingCamera(CeilingCameraConfig(), load_marker_db("cedri")).camera)
    with pytest.raises(InputError, match="8-bit"):
        det.detect(np.zeros((480, 640), np.float32))
    with pytest.raises(InputError, match="1920x1080 but camera d435i_480"):
        det.detect(np.zeros((1080, 1920), np.uint8))
    with pytest.raises(InputError, match="1920x1080 but camera d435i_480"):
        det.detect(np.zeros((1080, 1920, 3), np.uint8))
    with pytest.raises(InputError, match="non-empty"):
        det.detect(None)
    with pytest.raises(ValueError, match="corner_refinement"):
        DetectorConfig(corner_refinement="magic")
