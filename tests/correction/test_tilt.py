"""The online camera-tilt estimate: the estimator on synthetic fixes, and the Localizer on projected markers."""

import dataclasses
import json
import math

import numpy as np
import pytest

from tagloc.correction.tilt import TiltConfig, TiltEstimator, adjoint_inverse
from tagloc.errors import ConfigError, FormatError
from tagloc.geometry import compose, invert, relative, transform_from_se2, transform_from_xyzrpy
from tagloc.localizer import LaserSpec, Localizer, LocalizerConfig
from tagloc.maps import OccupancyGrid
from tagloc.markers.camera import camera_preset
from tagloc.markers.database import Marker, MarkerDatabase
from tagloc.markers.detection import Detection

CAM = camera_preset("d435i_480")


def test_adjoint_carries_a_perturbation_through_a_motion():
    x0, u, xi = np.array([1.0, 2.0, 0.3]), np.array([2.0, -1.0, 1.1]), np.array([1e-5, -2e-5, 3e-5])
    moved = relative(compose(x0, u), compose(compose(x0, xi), u))
    np.testing.assert_allclose(moved, adjoint_inverse(u) @ xi, atol=5e-9)  # second order: |ξ|² |t| ≈ 2e-9


def _synthetic(tau, rng, fix_std=0.0, odom_std=0.0, n=480):
    """Fixes biased by B(τ) in the robot's frame along a winding drive, odometry with a random walk."""
    est = TiltEstimator(TiltConfig(enabled=True, window=4.0), [0.0, 0.0])
    pose, odom = np.zeros(3), np.array([5.0, 1.0, 2.0])
    for k in range(n):
        step = np.array([0.05, 0.0, 0.05 * math.sin(k / 15)])
        pose = compose(pose, step)
        odom = compose(odom, step + rng.normal(0.0, odom_std, 3) * [1, 1, 0.2])
        body = np.array([[0.3, 2.2], [-2.2, 0.1], [0.02, -0.01]]) * (1 + 0.2 * math.sin(k / 7))
        c, s = math.cos(pose[2]), math.sin(pose[2])
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        fix = compose(pose, body @ tau) + rng.normal(0.0, fix_std, 3) * [1, 1, 0.1]
        est.add(odom, fix, np.diag([1e-8 + fix_std**2] * 2 + [1e-8 + (0.1 * fix_std) ** 2]), rot @ body, [0.0, 0.0])
    est.close_segment()
    return est


def test_estimator_recovers_a_known_bias_exactly_without_noise():
    tau = np.radians([0.5, -1.0])
    est = _synthetic(tau, np.random.default_rng(0))
    got, cov = est.estimate()
    assert est.segments == 6 and est.fixes == 480
    np.testing.assert_allclose(got, tau, atol=1e-5)  # the model is first order in the 4 cm bias: 1e-6 rad


@pytest.mark.parametrize("fix_std, odom_std", [(0.003, 0.0), (0.003, 0.0005)])
def test_estimator_error_is_within_its_standard_deviation_with_noise(fix_std, odom_std):
    """Fix noise (3 mm) alone, and with a random walk of the odometry (0.5 mm per 5 cm step), which
    the model takes as independent per fix: the scatter between segments keeps the std honest."""
    tau = np.radians([0.5, -1.0])
    z = []
    for seed in range(5):
        got, cov = _synthetic(tau, np.random.default_rng(seed), fix_std=fix_std, odom_std=odom_std).estimate()
        assert np.degrees(np.abs(got - tau)).max() < 0.05
        z.append((got - tau) / np.sqrt(np.diag(cov)))
    assert 0.5 < np.sqrt(np.mean(np.square(z))) < 1.8
    est = _synthetic(tau, np.random.default_rng(0), fix_std=fix_std, odom_std=odom_std)
    assert est.flagged()  # 1.1° from the configured 0


def test_a_straight_drive_gives_no_estimate():
    est = TiltEstimator(TiltConfig(enabled=True), [0.0, 0.0])
    for k in range(100):
        p = np.array([0.05 * k, 0.0, 0.0])
        est.add(p, p + [0.04, 0.0, 0.0], np.eye(3) * 1e-6, np.array([[0.0, 2.2], [-2.2, 0.0], [0.0, 0.0]]), [0, 0])
    est.close_segment()
    assert est.estimate() is None and not est.flagged() and est.segments == 0


def test_config_section_round_trips_and_rejects_unknown_keys():
    cfg = LocalizerConfig.from_mapping({"tilt_estimation": {"enabled": True, "window": 4.0, "apply": True}})
    assert cfg.tilt_estimation == TiltConfig(enabled=True, window=4.0, apply=True)
    assert LocalizerConfig.from_mapping(cfg.to_mapping()) == cfg
    with pytest.raises(ConfigError, match="tilt_estimation.*windw"):
        LocalizerConfig.from_mapping({"tilt_estimation": {"windw": 4.0}})


# -- the Localizer on markers projected through a tilted camera ---------------------------------
MOUNT = (0.0, 0.0, 0.3)


@pytest.fixture(scope="module")
def room():
    data = np.full((100, 100), 100, np.int8)
    data[2:98, 2:98] = 0
    return OccupancyGrid(data, 0.05, (-1.0, -1.0, 0.0))


@pytest.fixture(scope="module")
def ceiling():
    return MarkerDatabase([Marker(10 * i + j, 1.5 * i, 1.5 * j, 2.5) for i in range(3) for j in range(3)],
                          source="test ceiling")


def _square_drive(rate=50.0, speed=0.5, turn=0.6, side=3.0, laps=1):
    """Stamps and poses (K, 3) of a square drive, with in-place 90° turns at the corners (0, 0) ... (3, 3)."""
    poses = []
    pose = np.zeros(3)
    for _ in range(4 * laps):
        for _ in range(int(round(side / speed * rate))):
            pose = compose(pose, [speed / rate, 0.0, 0.0])
            poses.append(pose)
        for _ in range(int(round(math.pi / 2 / turn * rate))):
            pose = compose(pose, [0.0, 0.0, math.pi / 2 / round(math.pi / 2 / turn * rate)])
            poses.append(pose)
    return np.arange(len(poses)) / rate, np.array(poses)


def _detections(db, pose, camera_in_base, rng, px_std):
    world_in_cam = invert(transform_from_se2(pose) @ camera_in_base)
    out = []
    for m in db:
        p = m.corners_in_map() @ world_in_cam[:3, :3].T + world_in_cam[:3, 3]
        if np.any(p[:, 2] < 0.5):
            continue
        uv = CAM.project(p) + rng.normal(0.0, px_std, (4, 2))
        if uv.min() < 10 or uv[:, 0].max() > CAM.width - 10 or uv[:, 1].max() > CAM.height - 10:
            continue
        side = float(np.mean(np.linalg.norm(uv - np.roll(uv, 1, axis=0), axis=1)))
        out.append(Detection(m.id, uv, side, 190.0, 0.01))
    return out


def _run(room, ceiling, true_tilt, configured_tilt, apply=False, seed=0):
    tilt = TiltConfig(enabled=True, window=3.0, apply=apply, apply_std=math.radians(0.1))
    cfg = LocalizerConfig(tilt_estimation=tilt)
    loc = Localizer(cfg, room, LaserSpec(np.linspace(-2, 2, 90), 0.05, 8.0), markers=ceiling, camera=CAM,
                    camera_in_base=(*MOUNT, *configured_tilt, 0.0), rng=np.random.default_rng(seed))
    truth_cam = transform_from_xyzrpy(*MOUNT, *true_tilt, 0.0)
    rng = np.random.default_rng(seed)
    stamps, poses = _square_drive()
    odom = np.zeros(3)
    for k, (t, pose) in enumerate(zip(stamps, poses, strict=True)):
        if k:  # wheel odometry: 2 mm per metre, 0.2 % of each turn
            step = relative(poses[k - 1], pose)
            odom = compose(odom, step * [1.002, 1.0, 0.998] + rng.normal(0.0, 1e-4, 3) * [1, 1, 0.5])
        loc.on_odom(t, odom)
        if k % 10 == 0:  # 5 Hz
            loc.on_detections(t, _detections(ceiling, pose, truth_cam, rng, 0.2))
    return loc


def test_localizer_recovers_a_one_degree_pitch_from_its_own_fixes_and_odometry(room, ceiling):
    loc = _run(room, ceiling, true_tilt=(0.0, math.radians(1.0)), configured_tilt=(0.0, 0.0))
    tilt = loc.status().tilt
    assert tilt["segments"] >= 2
    assert abs(math.degrees(tilt["roll"])) < 0.1 and abs(math.degrees(tilt["pitch"]) - 1.0) < 0.1
    assert 0 < tilt["std_pitch"] < math.radians(0.05)
    assert tilt["flagged"] and tilt["applied"] is None


def test_no_flag_with_the_true_mount_and_the_estimate_is_applied(room, ceiling):
    true = (math.radians(0.7), math.radians(-1.2))
    tilt = _run(room, ceiling, true_tilt=true, configured_tilt=true).status().tilt
    assert not tilt["flagged"]
    assert np.degrees(np.abs(np.subtract([tilt["roll"], tilt["pitch"]], true))).max() < 0.1
    loc = _run(room, ceiling, true_tilt=true, configured_tilt=(0.0, 0.0), apply=True)
    tilt = loc.status().tilt
    assert tilt["flagged"] and tilt["applied"] is not None
    used = loc.marker_localizer.camera_in_base
    np.testing.assert_allclose(used, transform_from_xyzrpy(*MOUNT, *tilt["applied"], 0.0))
    assert np.degrees(np.abs(np.subtract(tilt["applied"], true))).max() < 0.1


def test_tilt_estimation_off_leaves_status_without_it(room, ceiling):
    cfg = dataclasses.replace(LocalizerConfig(), tilt_estimation=TiltConfig(enabled=False))
    loc = Localizer(cfg, room, LaserSpec(np.linspace(-2, 2, 90), 0.05, 8.0), markers=ceiling, camera=CAM,
                    camera_in_base=(*MOUNT, 0.0, 0.0, 0.0), rng=np.random.default_rng(0))
    assert loc.status().tilt is None


def test_save_state_keeps_the_tilt_estimate_and_what_was_applied(room, ceiling, tmp_path):
    """A restart from a state file goes on with the estimate, and solves fixes with the applied tilt."""
    true = (math.radians(0.7), math.radians(-1.2))
    loc = _run(room, ceiling, true_tilt=true, configured_tilt=(0.0, 0.0), apply=True)
    before = loc.status().tilt
    assert before["applied"] is not None
    loc.save_state(tmp_path / "state.json")
    tilt = TiltConfig(enabled=True, window=3.0, apply=True, apply_std=math.radians(0.1))
    fresh = Localizer(LocalizerConfig(tilt_estimation=tilt), room, LaserSpec(np.linspace(-2, 2, 90), 0.05, 8.0),
                      markers=ceiling, camera=CAM, camera_in_base=(*MOUNT, 0.0, 0.0, 0.0),
                      rng=np.random.default_rng(1))
    assert fresh.status().tilt["segments"] == 0
    fresh.load_state(tmp_path / "state.json")
    after = fresh.status().tilt
    assert after["segments"] == before["segments"] and after["fixes"] == before["fixes"]
    np.testing.assert_allclose([after["roll"], after["pitch"]], [before["roll"], before["pitch"]], atol=1e-12)
    np.testing.assert_allclose(after["applied"], before["applied"], atol=1e-12)
    np.testing.assert_allclose(fresh.marker_localizer.camera_in_base, loc.marker_localizer.camera_in_base)
    # A malformed tilt section is a FormatError and changes nothing.
    state = json.loads((tmp_path / "state.json").read_text())
    state["tilt"]["info"] = [[1.0, 2.0]]
    (tmp_path / "bad.json").write_text(json.dumps(state))
    other = Localizer(LocalizerConfig(tilt_estimation=tilt), room, LaserSpec(np.linspace(-2, 2, 90), 0.05, 8.0),
                      markers=ceiling, camera=CAM, camera_in_base=(*MOUNT, 0.0, 0.0, 0.0),
                      rng=np.random.default_rng(2))
    with pytest.raises(FormatError, match="bad localizer state"):
        other.load_state(tmp_path / "bad.json")
    assert other.status().tilt["segments"] == 0 and other.status().tilt["applied"] is None


def test_a_parked_robot_closes_its_segment_at_the_cap(monkeypatch):
    """Parked under a marker, fix after fix at one odometry: the open segment stays at MAX_SEGMENT_FIXES."""
    import tagloc.correction.tilt as tilt

    monkeypatch.setattr(tilt, "MAX_SEGMENT_FIXES", 50)
    est = TiltEstimator(TiltConfig(enabled=True), [0.0, 0.0])
    p = np.array([1.0, 2.0, 0.5])
    sens = np.array([[0.0, 2.2], [-2.2, 0.0], [0.0, 0.0]])
    for _ in range(175):
        est.add(p, p, np.eye(3) * 1e-6, sens, [0, 0])
        assert len(est._segment) <= 50
    assert len(est._segment) == 175 - 3 * 50  # three segments closed (none counted: no turn), 25 open
    assert est.segments == 0
