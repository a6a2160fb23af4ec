"""Algorithm 1, both solvers, gating and covariance; accuracy on rendered ceiling images."""

import dataclasses
import math

import numpy as np
import pytest

from tagloc.errors import InputError
from tagloc.geometry import invert, relative, se2_from_transform, transform_from_se2, transform_from_xyzrpy, wrap_angle
from tagloc.markers.camera import camera_preset
from tagloc.markers.database import Marker, MarkerDatabase, load_marker_db
from tagloc.markers.detection import Detection, DetectorConfig, MarkerDetector
from tagloc.markers.localize import MarkerLocalizer, MarkerLocalizerConfig, viewing_geometry
from tagloc.markers.pose import base_from_marker, marker_in_base_covariance, solve_ippe, solve_planar
from tagloc.sim.camera import CeilingCamera, CeilingCameraConfig

CAM = camera_preset("d435i_480")
CAMERA_IN_BASE = transform_from_xyzrpy(0.1, -0.05, 0.3, 0.0, 0.0, 0.0)


def _project(marker, base, camera_in_base=CAMERA_IN_BASE, camera=CAM):
    world_in_cam = invert(transform_from_se2(base) @ camera_in_base)
    p = marker.corners_in_map() @ world_in_cam[:3, :3].T + world_in_cam[:3, 3]
    return camera.project(p)


def _det(marker_id, corners):
    side = float(np.mean(np.linalg.norm(corners - np.roll(corners, 1, axis=0), axis=1)))
    return Detection(marker_id, np.asarray(corners, float), side, 190.0, 0.01)


def test_algorithm_1_against_a_constructed_camera():
    marker = Marker(3, 6.0, 0.0, 2.5, yaw=0.3)
    base = np.array([5.6, 0.25, 1.1])
    corners = _project(marker, base)
    pose = solve_ippe(CAM, corners, marker.size)
    truth_marker_in_camera = invert(transform_from_se2(base) @ CAMERA_IN_BASE) @ marker.marker_in_map()
    assert np.allclose(pose.marker_in_camera, truth_marker_in_camera, atol=1e-6)
    base_in_map = base_from_marker(marker.marker_in_map(), pose.marker_in_camera, CAMERA_IN_BASE)
    assert se2_from_transform(base_in_map) == pytest.approx(base, abs=1e-6)
    assert abs(base_in_map[2, 3]) < 1e-6  # base_link on the floor
    sol = solve_planar(CAM, CAMERA_IN_BASE, marker.corners_in_map(), corners)
    assert sol.base_in_map == pytest.approx(base, abs=1e-9) and sol.error < 1e-6


def test_planar_solver_fuses_several_markers():
    db = [Marker(i, x, y, 2.5) for i, (x, y) in enumerate([(6, 1.5), (6, 0), (6.3, -0.4)])]
    base = np.array([6.1, 0.2, -0.4])
    rng = np.random.default_rng(31)
    corners = np.concatenate([m.corners_in_map() for m in db])
    pixels = np.concatenate([_project(m, base) for m in db]) + rng.normal(0, 0.3, (12, 2))
    joint = solve_planar(CAM, CAMERA_IN_BASE, corners, pixels, initial=base + [0.05, -0.05, 0.02])
    single = solve_planar(CAM, CAMERA_IN_BASE, corners[:4], pixels[:4])
    assert np.linalg.norm(joint.base_in_map[:2] - base[:2]) < 0.01
    assert np.linalg.norm(joint.base_in_map[:2] - base[:2]) <= np.linalg.norm(single.base_in_map[:2] - base[:2])


def test_marker_in_base_covariance_holds_the_scatter_of_noisy_fits():
    """The first-order covariance of the marker in base_link from one planar fit against 2000 fits
    to corners with 0.3 px of noise: every variance within 10 % (its sampling error is 3 %), and
    the correlations within 0.05; a tilt uncertainty adds (h σ)² to the position."""
    marker = Marker(2, 6.0, 1.5, 2.5, yaw=0.4)
    base = np.array([5.3, 1.1, 2.1])
    truth = relative(base, np.array([marker.x, marker.y, marker.yaw]))
    clean = _project(marker, base)
    rng = np.random.default_rng(2024)
    fits = []
    for _ in range(2000):
        sol = solve_planar(CAM, CAMERA_IN_BASE, marker.corners_in_map(), clean + rng.normal(0, 0.3, (4, 2)))
        e = relative(sol.base_in_map, np.array([marker.x, marker.y, marker.yaw])) - truth
        fits.append([e[0], e[1], wrap_angle(e[2])])
    sample = np.cov(np.array(fits).T)
    sol = solve_planar(CAM, CAMERA_IN_BASE, marker.corners_in_map(), clean)
    cov = marker_in_base_covariance(sol.jtj, sol.base_in_map, truth, 0.3**2)
    assert np.diag(sample) == pytest.approx(np.diag(cov), rel=0.1)
    corr = lambda c: c / np.sqrt(np.outer(np.diag(c), np.diag(c)))  # noqa: E731
    assert np.abs(corr(sample) - corr(cov)).max() < 0.05
    tilted = marker_in_base_covariance(sol.jtj, sol.base_in_map, truth, 0.3**2, math.radians(0.05), 2.2)
    assert np.diag(tilted - cov) == pytest.approx([(2.2 * math.radians(0.05)) ** 2] * 2 + [0.0], abs=1e-12)


def test_planar_solver_starts_on_a_slightly_tilted_marker():
    """A surveyed ceiling marker is rarely exactly level: 0.2° roll and pitch (corners 0.5 mm apart
    in height) still give the exact pose; a wall marker (90°) has no closed-form start."""
    base = np.array([3.2, -0.3, 0.7])
    tilted = Marker(4, 3.0, 0.0, 2.5, roll=math.radians(0.2), pitch=math.radians(-0.2))
    sol = solve_planar(CAM, CAMERA_IN_BASE, tilted.corners_in_map(), _project(tilted, base))
    assert sol.base_in_map == pytest.approx(base, abs=1e-9)
    wall = Marker(5, 3.0, 0.0, 2.5, pitch=math.radians(90.0))
    assert solve_planar(CAM, CAMERA_IN_BASE, wall.corners_in_map(), np.zeros((4, 2))) is None


def test_ippe_rejects_nan_corners():
    with pytest.raises(InputError, match="finite"):
        solve_ippe(CAM, np.full((4, 2), np.nan), 0.2)


def _localizer(solver="planar", **kw):
    db = MarkerDatabase([Marker(1, 0.0, 0.0, 2.5), Marker(2, 1.0, 0.0, 2.5)])
    return MarkerLocalizer(MarkerLocalizerConfig(solver=solver, **kw), CAM, CAMERA_IN_BASE, db), db


@pytest.mark.parametrize("solver", ["planar", "ippe"])
def test_gating_rejects_each_bad_case(solver):
    loc, db = _localizer(solver, max_viewing_angle=math.radians(20))
    good = _det(1, _project(db[1], [0.0, 0.0, 0.4]))
    obs, fix = loc.observe([good])
    assert obs[0].accepted and fix is not None and fix.marker_ids == (1,)
    assert fix.base_in_map == pytest.approx([0.0, 0.0, 0.4], abs=1e-6)
    cases = {
        "unknown_id": _det(9, good.corners),
        "image_edge": _det(1, good.corners - good.corners.min(axis=0) + 1.0),  # 1 px from the border
        "reprojection": _det(1, good.corners + [[8, 8], [0, 0], [0, 0], [0, 0]]),  # not a square's image
        "viewing_angle": _det(2, _project(db[2], [0.0, 0.0, 0.0])),  # 22° off the optical axis
    }
    for reason, det in cases.items():
        o = loc.observe_one(det)
        assert (o.accepted, o.reason) == (False, reason), reason
    loc.observe(list(cases.values()))
    summary = loc.rejection_summary()
    assert summary["accepted"] == 1
    assert all(summary[r] == 1 for r in cases)


def test_gating_rejects_an_ambiguous_ippe_pose():
    # A wall marker (normal horizontal) seen nearly head-on from far: the two IPPE solutions fit equally.
    marker = Marker(5, 4.0, 0.0, 0.3, roll=-math.pi / 2, pitch=0.0, yaw=math.pi / 2, size=0.1)
    camera_in_base = transform_from_xyzrpy(0, 0, 0.3, -math.pi / 2, 0, -math.pi / 2)  # looking forward
    db = MarkerDatabase([marker])
    loc = MarkerLocalizer(MarkerLocalizerConfig(solver="ippe", max_ambiguity_ratio=0.5), CAM, camera_in_base, db)
    base = np.array([0.0, 0.0, 0.05])
    corners = _project(marker, base, camera_in_base)
    rng = np.random.default_rng(33)
    reasons = [loc.observe_one(_det(5, corners + rng.normal(0, 0.3, (4, 2)))).reason for _ in range(20)]
    assert reasons.count("ambiguity") >= 5


def test_covariance_grows_with_distance_angle_and_error():
    for solver in ("planar", "ippe"):
        loc, _ = _localizer(solver)
        base = loc.covariance(2.2, 2.2, 0.1, 0.05, 56.0)
        assert np.all(np.diag(loc.covariance(4.0, 4.0, 0.1, 0.05, 30.0)) > np.diag(base))
        assert np.all(np.diag(loc.covariance(2.2, 2.2, 0.6, 0.05, 56.0)) > np.diag(base))
        assert np.all(np.diag(loc.covariance(2.2, 2.2, 0.1, 1.0, 56.0)) > np.diag(base))


def test_viewing_geometry():
    t = transform_from_xyzrpy(0, 0, 2.0, math.pi, 0, 0)  # marker 2 m ahead, facing the camera
    assert viewing_geometry(t) == pytest.approx((2.0, 0.0))
    t = transform_from_xyzrpy(0, 0, 2.0, math.pi + 0.3, 0, 0)
    assert viewing_geometry(t)[1] == pytest.approx(0.3)


def _accuracy(config, solver_camera_in_base, solver, n, seed):
    db = load_marker_db("cedri")
    cam = CeilingCamera(config, markers=db)
    det = MarkerDetector(DetectorConfig(), cam.camera)
    loc = MarkerLocalizer(
        MarkerLocalizerConfig(solver=solver, combine="closest"), cam.camera, solver_camera_in_base, db, det
    )
    rng = np.random.default_rng(seed)
    pos, yaw = [], []
    while len(pos) < n:
        r = 2.2 * math.tan(math.radians(rng.uniform(0, 20)))  # marker within 20° (< 30°) of the optical axis
        a = rng.uniform(-np.pi, np.pi)
        base = np.array([3 + r * np.cos(a), r * np.sin(a), rng.uniform(-np.pi, np.pi)])
        if 1 not in cam.expected_corners(base):
            continue
        _, fix = loc.locate(cam.render(base, rng))
        assert fix is not None
        pos.append(np.linalg.norm(fix.base_in_map[:2] - base[:2]))
        yaw.append(abs(wrap_angle(fix.base_in_map[2] - base[2])))
    return np.array(pos), np.degrees(yaw)


def test_rendered_accuracy_no_noise():
    pos, yaw = _accuracy(CeilingCameraConfig(), CeilingCameraConfig().camera_in_base, "planar", 15, 41)
    assert pos.max() < 0.005 and yaw.max() < 0.2  # measured: 0.6 mm, 0.11°
    pos, yaw = _accuracy(CeilingCameraConfig(), CeilingCameraConfig().camera_in_base, "ippe", 15, 41)
    assert np.median(pos) < 0.01 and yaw.max() < 0.2  # IPPE's noisy tilt costs position (max ~4 cm)


def test_rendered_accuracy_realistic_with_1deg_tilt():
    tilt = (0.0, 0.0, 0.3, math.radians(1.0), 0.0, 0.0)
    config = CeilingCameraConfig.realistic(camera_in_base=tilt)
    pos, yaw = _accuracy(config, tilt, "planar", 15, 42)  # calibrated tilt
    assert pos.max() < 0.03 and yaw.max() < 1.0
    pos, yaw = _accuracy(config, (0.0, 0.0, 0.3, 0.0, 0.0, 0.0), "planar", 10, 43)  # tilt unknown to the solver
    assert np.median(pos) == pytest.approx(2.2 * math.tan(math.radians(1.0)), abs=0.01)  # the tilt's lever arm
    pos, yaw = _accuracy(config, tilt, "ippe", 15, 42)
    assert np.median(pos) < 0.03 and yaw.max() < 1.0


def test_observe_pose_rejects_a_transform_that_is_not_rigid():
    """Minimal failing example of the event stream: a marker_in_camera with its rotation scaled by 1e6
    was accepted, and put the robot 3.8e5 m away; all zeros or a bad last row are as malformed."""
    marker = Marker(3, 1.0, 2.0, 2.5)
    loc = MarkerLocalizer(MarkerLocalizerConfig(), CAM, CAMERA_IN_BASE, MarkerDatabase([marker]))
    base = np.array([1.2, 1.9, 0.3])
    seen = invert(transform_from_se2(base) @ CAMERA_IN_BASE) @ marker.marker_in_map()
    ok = loc.observe_pose(3, seen)
    assert ok.accepted and np.allclose(ok.base_in_map, base, atol=1e-9)
    scaled, mirrored, projective = seen.copy(), seen.copy(), seen.copy()
    scaled[:3, :3] *= 1e6
    mirrored[:3, 0] *= -1.0
    projective[3, 0] = 0.1
    for bad in (scaled, mirrored, projective, np.zeros((4, 4))):
        with pytest.raises(InputError, match="rigid"):
            loc.observe_pose(3, bad)


# ------------------------------------------------------------ a surveyed marker's own covariance
_SURVEYED = Marker(3, 6.0, 0.5, 2.5, yaw=0.3)
_BASE = np.array([5.4, 0.9, 1.1])
_KEYS = ("x", "y", "z", "roll", "pitch", "yaw")


def _marker_cov(sigmas):
    s = np.asarray(sigmas, float)
    cov = np.diag(s**2)
    cov[0, 5] = cov[5, 0] = 0.5 * s[0] * s[5]  # a position-yaw correlation, as a survey's
    return cov


def _perturbed(sample):
    return dataclasses.replace(_SURVEYED, **{k: getattr(_SURVEYED, k) + v for k, v in zip(_KEYS, sample, strict=True)})


def _share(solver, cov):
    """The fix covariance a surveyed marker adds: with ``survey_covariance`` fuse, the difference
    to the fix without it; with screen (the default) ``marker_cov``, the fix's own ``cov`` unchanged."""
    corners = _project(_SURVEYED, _BASE)
    out = {}
    for mode, pose_cov in (("fuse", {3: cov}), ("screen", {3: cov}), ("off", {3: cov}), ("fuse", None)):
        db = MarkerDatabase([_SURVEYED], pose_covariances=pose_cov)
        loc = MarkerLocalizer(MarkerLocalizerConfig(solver=solver, survey_covariance=mode), CAM, CAMERA_IN_BASE, db)
        o = loc.observe_one(_det(3, corners))
        assert o.accepted
        out[mode, pose_cov is None] = o
    fused, screened, off, plain = out["fuse", False], out["screen", False], out["off", False], out["fuse", True]
    for o in (fused, screened, off):
        assert np.array_equal(o.base_in_map, plain.base_in_map)
    share = fused.cov - plain.cov
    assert fused.marker_cov is None and off.marker_cov is None and plain.marker_cov is None
    assert np.array_equal(screened.cov, plain.cov) and np.array_equal(off.cov, plain.cov)
    assert np.allclose(screened.marker_cov, share, rtol=1e-9, atol=1e-15)
    assert np.allclose(screened.screen_cov, fused.cov, rtol=1e-12, atol=0)
    return share


def test_surveyed_marker_covariance_planar_against_monte_carlo():
    """The planar fix's share of the marker's (x, y, z, yaw) covariance against 2000 fits to the same
    pixels with the marker drawn from it: each standard deviation within 5 % (variances' sampling
    error about 3 %), the correlations within 0.1. Without the yaw's lever arm (0.72 m from the
    marker centre) the position share would be off by more than 20 %."""
    cov = _marker_cov([0.004, 0.003, 0.002, 0.0, 0.0, 0.004])
    share = _share("planar", cov)
    rng = np.random.default_rng(5)
    corners = _project(_SURVEYED, _BASE)
    fixes = []
    for s in rng.multivariate_normal(np.zeros(6), cov, 2000):
        m = _perturbed(s)
        fixes.append(solve_planar(CAM, CAMERA_IN_BASE, m.corners_in_map(), corners, initial=_BASE).base_in_map)
    d = np.array(fixes) - _BASE
    d[:, 2] = wrap_angle(d[:, 2])
    emp = np.cov(d.T)
    assert np.sqrt(np.diag(emp)) == pytest.approx(np.sqrt(np.diag(share)), rel=0.05)
    corr = lambda c: c / np.sqrt(np.outer(np.diag(c), np.diag(c)))  # noqa: E731
    assert np.abs(corr(emp) - corr(share)).max() < 0.1
    naive = cov[np.ix_([0, 1, 5], [0, 1, 5])]
    assert np.abs(np.sqrt(np.diag(naive) / np.diag(emp)) - 1).max() > 0.2


def test_surveyed_marker_covariance_ippe_against_monte_carlo():
    """With ``ippe`` the marker's tilt swings the camera about it: the share of all six (2 mm, 0.2°)
    against the composition ``marker_in_map · base_in_marker`` for 2000 draws, within 5 %."""
    cov = _marker_cov([0.002, 0.002, 0.002, 0.0035, 0.0035, 0.0015])
    share = _share("ippe", cov)
    marker_in_base = invert(transform_from_se2(_BASE)) @ _SURVEYED.marker_in_map()
    base_in_marker = invert(marker_in_base)
    rng = np.random.default_rng(6)
    d = np.array([se2_from_transform(_perturbed(s).marker_in_map() @ base_in_marker)
                  for s in rng.multivariate_normal(np.zeros(6), cov, 2000)]) - _BASE
    d[:, 2] = wrap_angle(d[:, 2])
    emp = np.cov(d.T)
    assert np.sqrt(np.diag(emp)) == pytest.approx(np.sqrt(np.diag(share)), rel=0.05)
    assert np.sqrt(share[0, 0]) > 2.2 * 0.0035  # the tilt's lever arm, the camera 2.2 m below


def test_database_without_pose_covariance_gives_the_fixes_it_gave_before():
    """Without a survey covariance the fix covariance is exactly the module's model (bit for bit),
    whatever ``survey_covariance`` says; a zero covariance changes nothing either."""
    corners = _project(_SURVEYED, _BASE)
    results = []
    for mode, pose_cov in (("screen", None), ("fuse", None), ("fuse", {3: np.zeros((6, 6))})):
        db = MarkerDatabase([_SURVEYED, Marker(5, 6.6, 1.0, 2.5)], pose_covariances=pose_cov)
        loc = MarkerLocalizer(MarkerLocalizerConfig(survey_covariance=mode), CAM, CAMERA_IN_BASE, db)
        obs, fix = loc.observe([_det(3, corners), _det(5, _project(db[5], _BASE))])
        o = obs[0]
        model = loc.covariance(o.distance, abs(o.marker_in_camera[2, 3]), o.viewing_angle, o.reprojection_error,
                               o.detection.side_px)
        results.append((o.cov, fix.base_in_map, fix.cov))
        if pose_cov is None:
            assert np.array_equal(o.cov, model) and o.marker_cov is None and o.screen_cov is o.cov
    for other in results[1:]:
        for a, b in zip(results[0], other, strict=True):
            assert np.array_equal(a, b)
