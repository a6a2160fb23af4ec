"""Marker survey against the simulator camera's analytic corners (known marker poses and tilt)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tagloc.errors import InputError
from tagloc.geometry import compose, wrap_angle
from tagloc.markers.database import MarkerDatabase, load_fiducial_map, load_marker_db, save_fiducial_map
from tagloc.markers.survey import Sighting, SurveyConfig, chain_markers, estimate_tilt, survey
from tagloc.sim.camera import CeilingCamera, CeilingCameraConfig

CONFIGURED = (0.0, 0.0, 0.30, 0.0, 0.0, 0.0)


def _markers() -> MarkerDatabase:
    """CeDRI's markers 0-3 and 5, two of them moved off the table and turned, one tilted."""
    db = load_marker_db("cedri")
    out = []
    for m in db:
        if m.id in (0, 1, 3, 5):
            out.append(m)
        elif m.id == 2:
            out.append(dataclasses.replace(m, y=0.9, yaw=0.4, roll=0.02))
    return MarkerDatabase(out, "test")


def _drive(db, camera_in_base, rng, sigma_px=0.2, transform=(0.0, 0.0, 0.0)):
    """A drive there and back under the markers; sightings from the analytic corners plus noise.

    ``transform`` moves the whole scene (poses and markers) rigidly in the plane.
    """
    xs = np.arange(-0.8, 9.3, 0.05)
    out_leg = np.c_[xs, 0.2 * np.sin(xs), 0.1 * np.cos(xs)]
    back_leg = np.c_[xs[::-1], 0.3 - 0.1 * np.cos(xs), np.full_like(xs, math.pi)]
    poses = np.r_[out_leg, back_leg]
    cam = CeilingCamera(CeilingCameraConfig(camera_in_base=camera_in_base), db)
    sightings = []
    for k, p in enumerate(poses):
        for mid, uv in sorted(cam.expected_corners(p).items()):
            sightings.append(Sighting(k, mid, uv + rng.normal(0.0, sigma_px, uv.shape)))
    return cam.camera, compose(transform, poses), sightings


def _survey(db, tilt_deg, seed=1, **kwargs):
    roll, pitch = np.radians(tilt_deg)
    true_cam = (0.0, 0.0, 0.30, roll, pitch, 0.0)
    camera, poses, sightings = _drive(db, true_cam, np.random.default_rng(seed), **kwargs.pop("drive", {}))
    sizes = {m.id: m.size for m in db}
    return survey(camera, CONFIGURED, poses, sightings, sizes, db.dictionaries[0], **kwargs)


@pytest.mark.parametrize("tilt_deg", [(0.0, 1.0), (1.2, -1.6)])
def test_survey_recovers_tilt_and_markers(tilt_deg):
    db = _markers()
    result = _survey(db, tilt_deg, origin="poses")
    # A 1° and a 2° tilt not in the configuration; the bar is 0.1°.
    err = np.degrees(result.camera_in_base[3:5]) - tilt_deg
    assert np.abs(err).max() < 0.02
    assert np.all(np.degrees(np.sqrt(np.diag(result.tilt_cov))) < 0.02)
    assert result.rms_px == pytest.approx(0.2 * math.sqrt(2.0), rel=0.15)
    for s in result.markers:
        t = db[s.marker.id]
        assert math.hypot(s.marker.x - t.x, s.marker.y - t.y) < 0.002
        assert abs(s.marker.z - t.z) < 0.003
        assert abs(math.degrees(wrap_angle(s.marker.yaw - t.yaw))) < 0.05
        assert abs(s.marker.roll - t.roll) < math.radians(0.3)
        # The covariance is honest: the error is within 4 sigma.
        assert abs(s.marker.x - t.x) < 4.0 * math.sqrt(s.cov[0, 0]) + 1e-4


def test_an_uncalibrated_tilt_shows_in_the_residuals():
    """A 1° pitch not calibrated moves every marker by about 2.2 m × tan 1° ≈ 4 cm along the robot's
    x, the opposite way on the way back: the two legs disagree by pixels until the tilt is fitted."""
    db = _markers()
    fixed = _survey(db, (0.0, 1.0), origin="poses", config=SurveyConfig(calibrate_tilt=False))
    assert fixed.rms_px > 2.0
    assert np.all(fixed.camera_in_base == CONFIGURED)


def test_origin_first_is_invariant_to_the_poses_frame():
    """Moving the whole drive rigidly changes nothing once the first marker seen is the origin."""
    db = _markers()
    a = _survey(db, (0.0, 1.0), origin="first")
    b = _survey(db, (0.0, 1.0), origin="first", drive={"transform": np.array([4.0, -2.0, 1.1])})
    first = a.markers[0].marker
    assert (first.id, first.x, first.y, first.yaw) == (
        0,
        pytest.approx(0.0, abs=1e-12),
        pytest.approx(0.0, abs=1e-12),
        pytest.approx(0.0, abs=1e-12),
    )
    for sa, sb in zip(a.markers, b.markers, strict=True):
        assert sa.marker.id == sb.marker.id
        assert math.hypot(sa.marker.x - sb.marker.x, sa.marker.y - sb.marker.y) < 0.002
        assert abs(wrap_angle(sa.marker.yaw - sb.marker.yaw)) < math.radians(0.05)
        # The covariance turns with the frame: its trace does not change.
        assert np.trace(sa.cov[:2, :2]) == pytest.approx(np.trace(sb.cov[:2, :2]), rel=0.3)


def test_anchors_fix_the_frame():
    db = _markers()
    moved = np.array([4.0, -2.0, 1.1])
    anchors = {1: db[1], 5: db[5]}
    result = _survey(db, (0.0, 1.0), anchors=anchors, drive={"transform": moved})
    for s in result.markers:
        t = db[s.marker.id]
        assert s.anchor == (t.id in anchors)
        assert math.hypot(s.marker.x - t.x, s.marker.y - t.y) < 0.003
        assert abs(math.degrees(wrap_angle(s.marker.yaw - t.yaw))) < 0.05
    with pytest.raises(InputError, match="none of the anchors"):
        _survey(db, (0.0, 1.0), anchors={19: load_marker_db("cedri")[19]})


def test_bad_input():
    db = _markers()
    camera, poses, sightings = _drive(db, CONFIGURED, np.random.default_rng(0))
    with pytest.raises(InputError, match="no size known"):
        survey(camera, CONFIGURED, poses, sightings, {0: 0.2}, "DICT_APRILTAG_36h11")
    with pytest.raises(InputError, match="no robot pose"):
        survey(camera, CONFIGURED, poses[:5], sightings, {m.id: 0.2 for m in db}, "DICT_APRILTAG_36h11")
    bad = poses.copy()
    bad[3, 0] = np.nan
    with pytest.raises(InputError, match="finite"):
        survey(camera, CONFIGURED, bad, sightings, {m.id: 0.2 for m in db}, "DICT_APRILTAG_36h11")
    with pytest.raises(InputError, match="often enough"):
        survey(
            camera,
            CONFIGURED,
            poses,
            sightings,
            {m.id: 0.2 for m in db},
            "DICT_APRILTAG_36h11",
            SurveyConfig(min_sightings=10_000),
        )


def test_fiducial_map_round_trip(tmp_path):
    db = _markers()
    path = tmp_path / "map.txt"
    save_fiducial_map(db, path, {0: 1e-4}, {0: 12})
    first = path.read_text().splitlines()[0].split()
    # fiducial_slam's convention: a face-down marker at yaw 0 has rx = 180 (its init_map line).
    assert first[0] == "0" and abs(abs(float(first[4])) - 180.0) < 1e-6 and float(first[6]) == pytest.approx(0.0)
    back, variances, counts = load_fiducial_map(path, size=0.2, dictionary=db.dictionaries[0])
    assert variances[0] == pytest.approx(1e-4) and counts[0] == 12 and counts[1] == 1
    for a, b in zip(db, back, strict=True):
        np.testing.assert_allclose(a.marker_in_map(), b.marker_in_map(), atol=1e-6)
    path.write_text("7 1 2 3 180 0 0\n")
    from tagloc.errors import FormatError

    with pytest.raises(FormatError, match=r"map.txt:1: expected"):
        load_fiducial_map(path)


def test_estimate_tilt_with_known_markers_and_noisy_poses():
    """The online case: the database is known and the poses come from a localizer (a few mm, 0.1°
    off at random); the 1° pitch is still found within the issue's 0.1°."""
    db = _markers()
    camera, poses, sightings = _drive(db, (0.0, 0.0, 0.30, 0.0, math.radians(1.0), 0.0), np.random.default_rng(3))
    rng = np.random.default_rng(4)
    noisy = poses + rng.normal(0.0, 1.0, poses.shape) * [0.005, 0.005, math.radians(0.1)]
    cam, cov, rms = estimate_tilt(camera, CONFIGURED, noisy, sightings, db)
    assert abs(math.degrees(cam[3])) < 0.1 and abs(math.degrees(cam[4]) - 1.0) < 0.1
    assert np.all(cam[[0, 1, 2, 5]] == np.array(CONFIGURED)[[0, 1, 2, 5]])
    assert rms > 1.0  # the pose noise shows in the residuals
    exact, _, exact_rms = estimate_tilt(camera, CONFIGURED, poses, sightings, db)
    assert abs(math.degrees(exact[4]) - 1.0) < 0.005 and exact_rms < 0.4
    # With the markers known, one heading is enough: the shift of a known marker is the tilt.
    one_way, _, _ = estimate_tilt(camera, CONFIGURED, poses, [s for s in sightings if s.frame < len(poses) // 2], db)
    assert abs(math.degrees(one_way[4]) - 1.0) < 0.005
    with pytest.raises(InputError, match="no sighting of a known marker"):
        estimate_tilt(camera, CONFIGURED, poses, sightings, MarkerDatabase([], "empty"))


def test_chain_markers_without_poses():
    """No robot poses: markers seen together are chained outward from one anchor (fiducial_slam's
    way); a marker never seen with a placed one is left out."""
    db = load_marker_db("cedri")
    cam = CeilingCamera(CeilingCameraConfig(camera_in_base=(0, 0, 0.3, 0, math.radians(1), 0)), db)
    rng = np.random.default_rng(0)
    poses = [
        (6 + dx, side * (0.6 + dy), 1.57 + dyaw)
        for side in (1, -1)
        for dx in np.linspace(-0.3, 0.3, 7)
        for dy in (0.0, 0.2, 0.4)
        for dyaw in (-0.2, 0.0, 0.2)
    ] + [(0.0, 0.0, 0.0)]
    sightings = [
        Sighting(k, mid, uv + rng.normal(0.0, 0.2, uv.shape))
        for k, p in enumerate(poses)
        for mid, uv in cam.expected_corners(np.array(p)).items()
    ]
    result = chain_markers(cam.camera, sightings, {m.id: 0.2 for m in db}, db.dictionaries[0], {3: db[3]})
    assert [s.marker.id for s in result.markers] == [2, 3, 4]
    assert result.left_out == {0: 1}
    for s in result.markers:
        t = db[s.marker.id]
        assert math.hypot(s.marker.x - t.x, s.marker.y - t.y) < 0.003
        assert abs(s.marker.z - t.z) < 0.005
        assert abs(math.degrees(wrap_angle(s.marker.yaw - t.yaw))) < 0.1
    assert result[3].anchor and not result[2].anchor and result[2].sightings > 10
    with pytest.raises(InputError, match="anchor"):
        chain_markers(cam.camera, sightings, {m.id: 0.2 for m in db}, db.dictionaries[0], {})


def _drifting_errors(n, rng, sigma=(0.008, 0.008, 0.0017)):
    """Pose errors (n, 3) that drift slowly over a drive, as a SLAM trajectory's do: a few random
    low-frequency sines per component, scaled to standard deviations ``sigma`` [m, m, rad]."""
    t = np.linspace(0.0, 1.0, n)
    out = np.zeros((n, 3))
    for c in range(3):
        f = rng.uniform(0.5, 4.0, 4)
        e = sum(np.sin(2 * math.pi * fk * t + rng.uniform(0, 2 * math.pi)) * rng.normal() for fk in f)
        out[:, c] = sigma[c] * e / max(np.std(e), 1e-9)
    return out


def test_covariance_holds_the_pose_errors():
    """With drifting pose errors (8 mm, 0.1°), the marker errors in the first marker's frame are
    consistent with the survey's covariance: the squared Mahalanobis error over (x, y, yaw) of the
    markers, over four drives, averages near 3 (χ² with 3 degrees of freedom) and stays below the
    99 % bound; the covariance grows with the distance from the origin marker (its yaw error)."""
    db = _markers()
    true_cam = (0.0, 0.0, 0.30, 0.0, math.radians(1.0), 0.0)
    sizes = {m.id: m.size for m in db}
    nees, far, near = [], [], []
    for seed in range(4):
        rng = np.random.default_rng(100 + seed)
        camera, poses, sightings = _drive(db, true_cam, rng)
        noisy = poses + _drifting_errors(len(poses), rng)
        result = survey(camera, CONFIGURED, noisy, sightings, sizes, db.dictionaries[0], origin="first")
        first = db[result.markers[0].marker.id]
        for s in result.markers[1:]:
            t = db[s.marker.id]
            # The truth in the first marker's frame (marker 0 is at the origin with yaw 0).
            e = np.array([s.marker.x - (t.x - first.x), s.marker.y - (t.y - first.y), wrap_angle(s.marker.yaw - t.yaw)])
            nees.append(float(e @ np.linalg.solve(s.cov[np.ix_([0, 1, 5], [0, 1, 5])], e)))
        std = {s.marker.id: math.sqrt(s.cov[0, 0] + s.cov[1, 1]) for s in result.markers}
        near.append(std[1])
        far.append(std[5])
    nees = np.array(nees)
    assert 1.0 < nees.mean() < 6.0, nees
    assert np.mean(nees < 11.34) >= 0.9, nees  # χ²₃ 99 %
    assert np.mean(far) > np.mean(near)


def test_pose_covariances_from_elsewhere_hold_an_error_common_to_every_pass():
    """A trajectory off by the same (6, -4) mm on both passes (what a SLAM graph that ties the passes
    together at the markers leaves): the sightings' spread does not show it, so the survey's own
    covariance is far too small (d² over x, y above 20 for every marker); given the graph's marginal
    covariance (5 mm per axis) as the poses' share, every d² is below χ²₂ 95 % (5.99) and that share
    is in the output as given."""
    db = _markers()
    camera, poses, sightings = _drive(db, CONFIGURED, np.random.default_rng(7))
    shifted = poses + [0.006, -0.004, 0.0]
    sizes = {m.id: m.size for m in db}
    share = np.diag([0.005**2, 0.005**2, math.radians(0.05) ** 2])
    own = survey(camera, CONFIGURED, shifted, sightings, sizes, db.dictionaries[0], origin="poses")
    given = survey(camera, CONFIGURED, shifted, sightings, sizes, db.dictionaries[0], origin="poses",
                   pose_covariances={m.id: share for m in db})
    for a, b in zip(own.markers, given.markers, strict=True):
        t = db[a.marker.id]
        e = np.array([a.marker.x - t.x, a.marker.y - t.y])
        assert e @ np.linalg.solve(a.cov[:2, :2], e) > 20.0
        assert e @ np.linalg.solve(b.cov[:2, :2], e) < 5.99
        # The pixels' share is under 1 mm² here: the output is the given share plus that.
        assert np.abs(b.cov[np.ix_([0, 1, 5], [0, 1, 5])] - share).max() < 1e-6
