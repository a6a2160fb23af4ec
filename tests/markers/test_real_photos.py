"""Peer test on real photos (Duckietown lib-dt-apriltags test images) against pupil-apriltags.

pupil-apriltags (the AprilTag 3 C library) is a test-only reference. Its corners are in the
opposite winding, start at another corner, and use the pixel-corner origin (the centre of the
top-left pixel is (0.5, 0.5)); we map them to OpenCV's order and convention before comparing.
"""

import math

import cv2
import numpy as np
import pytest
import yaml

from tagloc.markers.camera import CameraModel
from tagloc.markers.detection import DetectorConfig, MarkerDetector
from tagloc.markers.pose import solve_ippe
from tests.conftest import shared_path

apriltags = pytest.importorskip("pupil_apriltags", reason="pupil-apriltags (test reference) is not installed")


def _dataset():
    root = shared_path("datasets", "dt-apriltags-test-images")
    return root, yaml.safe_load((root / "test_info.yaml").read_text())


def _reference_corners(det) -> np.ndarray:
    return np.roll(np.asarray(det.corners, float)[::-1], 2, axis=0) - 0.5


@pytest.fixture(scope="module")
def comparison():
    root, info = _dataset()
    ref = apriltags.Detector(families="tag36h11", quad_decimate=1.0)
    ours = MarkerDetector(DetectorConfig())
    rows = []
    for group in ("sample_test", "rotation_test", "multiple_tags_test"):
        files = info[group].get("files") or [info[group]["file"]]
        for name in files:
            img = cv2.imread(str(root / name), cv2.IMREAD_GRAYSCALE)
            theirs = {d.tag_id: _reference_corners(d) for d in ref.detect(img)}
            mine = {d.id: d.corners for d in ours.detect(img)}
            rows.append((group, name, theirs, mine))
    return rows


def test_same_ids_as_reference(comparison):
    for _, name, theirs, mine in comparison:
        assert set(mine) <= set(theirs), f"{name}: ids {set(mine) - set(theirs)} not found by the reference"
        missed = set(theirs) - set(mine)
        assert len(missed) <= 1, f"{name}: missed {sorted(missed)}"
    total_ref = sum(len(t) for _, _, t, _ in comparison)
    total_ours = sum(len(m) for _, _, _, m in comparison)
    assert total_ours >= total_ref - 3  # measured: 3 misses in 26 images (rotation +70°, two small tags)


def test_corners_agree_with_reference(comparison):
    dist = np.concatenate(
        [
            np.linalg.norm(mine[i] - theirs[i], axis=1)
            for _, _, theirs, mine in comparison
            for i in set(mine) & set(theirs)
        ]
    )
    assert len(dist) >= 4 * 60  # 68 tags in 26 images
    assert np.median(dist) < 0.35  # measured 0.21 px
    assert np.percentile(dist, 95) < 2.0


def _angle_about(rotation, axis) -> float:
    """Signed angle [deg] of the marker normal about ``axis``, from the camera's backward view direction."""
    n = rotation[:, 2]
    v = np.array([0.0, 0.0, -1.0])
    pn, pv = n - (n @ axis) * axis, v - (v @ axis) * axis
    return math.degrees(math.atan2(axis @ np.cross(pv, pn), pv @ pn))


def test_rotation_series_tracks_the_file_angle():
    root, info = _dataset()
    group = info["rotation_test"]
    k = np.array(group["K"], float).reshape(3, 3)
    cam = CameraModel(group["width"], group["height"], k)
    ours = MarkerDetector(DetectorConfig(), cam)
    ref = apriltags.Detector(families="tag36h11", quad_decimate=1.0)
    poses, ref_poses = {}, {}
    for name in group["files"]:
        angle = int(name.rsplit("_", 1)[1][:-4])
        img = cv2.imread(str(root / name), cv2.IMREAD_GRAYSCALE)
        found = ours.detect(img)
        theirs = ref.detect(img)
        if theirs:
            ref_poses[angle] = solve_ippe(cam, _reference_corners(theirs[0]), group["tag_size"]).marker_in_camera
        if found:
            assert found[0].id == 76
            poses[angle] = solve_ippe(cam, found[0].corners, group["tag_size"]).marker_in_camera
    assert set(poses) == set(range(-70, 70, 10))  # +70° (the steepest) is missed
    # The labelled axis (the tag's vertical) is the marker y axis; it is the same in every image.
    axes = np.array([p[:3, 1] for p in poses.values()])
    axis = axes.mean(axis=0) / np.linalg.norm(axes.mean(axis=0))
    assert np.degrees(np.arccos(np.clip(axes @ axis, -1, 1))).max() < 8.0  # measured 6.7 (at 0°)
    offset = _angle_about(poses[0][:3, :3], axis)
    errors = {a: -(_angle_about(p[:3, :3], axis) - offset) - a for a, p in poses.items()}
    ref_errors = {a: -(_angle_about(p[:3, :3], axis) - offset) - a for a, p in ref_poses.items()}
    for a, e in errors.items():
        assert abs(e) < (3.5 if abs(a) >= 30 else 7.0), f"rotation {a}: error {e:.1f} deg"
        assert abs(e - ref_errors[a]) < 1.0, f"rotation {a}: ours {e:.1f} vs reference corners {ref_errors[a]:.1f}"
