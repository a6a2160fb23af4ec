"""tagloc.Localizer: the update gate with frames in view, the odometry instant of fixes, timing, config, state."""

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from tagloc.errors import ConfigError, FormatError, InputError
from tagloc.filters import AmclConfig
from tagloc.geometry import compose, invert, transform_from_se2, transform_from_xyzrpy
from tagloc.localizer import (
    FATES,
    LaserSpec,
    Localizer,
    LocalizerConfig,
    _carry,
    preset_path,
)
from tagloc.maps import OccupancyGrid, raycast
from tagloc.markers.camera import camera_preset
from tagloc.markers.database import Marker, MarkerDatabase

BEAMS = np.linspace(-0.75 * math.pi, 0.75 * math.pi, 181)
CAMERA_IN_BASE = (0.0, 0.0, 0.3, 0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def corridor():
    """A 14 m × 4 m corridor with a few boxes along its walls, 0.05 m cells, x from -1."""
    data = np.full((80, 280), 100, np.int8)
    data[2:78, 2:278] = 0
    for k, col in enumerate(range(30, 270, 40)):
        rows = slice(2, 10) if k % 2 else slice(70, 78)
        data[rows, col:col + 6 + 2 * k] = 100
    return OccupancyGrid(data, 0.05, (-1.0, -2.0, 0.0))


@pytest.fixture(scope="module")
def markers():
    return MarkerDatabase([Marker(i, float(i), 0.0, 2.5) for i in range(12)], source="test markers")


def scan_at(grid, pose):
    return raycast(grid, pose[0], pose[1], pose[2] + BEAMS, 8.0)


def marker_seen(db, marker_id, base_in_map):
    """marker_in_camera (4, 4) of an exact sighting from ``base_in_map``."""
    camera_in_map = transform_from_se2(base_in_map) @ transform_from_xyzrpy(*CAMERA_IN_BASE)
    return invert(camera_in_map) @ db.get(marker_id).marker_in_map()


def make(grid, markers=None, seed=3, amcl=None, **corrector):
    amcl_values = dict(laser_max_beams=60, max_particles=2000, min_particles=500)
    amcl_values.update(amcl or {})
    cfg = LocalizerConfig(amcl=AmclConfig(**amcl_values))
    if corrector:
        cfg = dataclasses.replace(cfg, corrector=dataclasses.replace(cfg.corrector, **corrector))
    return Localizer(cfg, grid, LaserSpec(BEAMS, 0.05, 8.0), markers=markers,
                     camera=camera_preset("d435i_480") if markers is not None else None,
                     camera_in_base=CAMERA_IN_BASE if markers is not None else None,
                     rng=np.random.default_rng(seed))


def drive(loc, grid, db, length=2.0, scan_step=0.01, frame_every=4, y=0.0):
    """Straight along +x from x = 1: a scan every ``scan_step`` m, a marker frame every ``frame_every`` scans."""
    outcomes = []
    n = int(round(length / scan_step))
    for k in range(n + 1):
        t = 0.05 * k
        pose = np.array([1.0 + k * scan_step, y, 0.0])
        odom = pose - [1.0, 0.0, 0.0]
        loc.on_odom(t, odom)
        loc.on_scan(t, scan_at(grid, pose))
        if db is not None and frame_every and k % frame_every == 0:
            nearest = int(round(pose[0]))
            outcomes.append(loc.on_fix(t, [(nearest, marker_seen(db, nearest, pose))]))
    return outcomes


def test_frames_with_fixes_do_not_move_the_update_gate(corridor, markers):
    """The issue's probe: 2 m, a scan every cm, a frame every 4 cm, update_min_d 0.2 -> ROS's count."""
    plain = make(corridor)
    plain.set_pose([1.0, 0.0, 0.0], np.diag([0.05**2, 0.05**2, 0.03**2]))
    drive(plain, corridor, None)
    # ROS: the first scan is weighed, then one update each time |dx| > 0.2 since the last: 0.21, 0.42, ... 1.89.
    assert plain.status().laser_updates == 10
    fused = make(corridor, markers)
    fused.set_pose([1.0, 0.0, 0.0], np.diag([0.05**2, 0.05**2, 0.03**2]))
    outcomes = drive(fused, corridor, markers)
    assert {o.fate for o in outcomes} == {"applied"}
    status = fused.status()
    assert status.fixes_applied == len(outcomes) == 51
    assert status.laser_updates == 10
    assert np.hypot(*(fused.base_in_map()[:2] - [3.0, 0.0])) < 0.02


def test_frames_not_applied_leave_the_filter_bit_identical(corridor, markers):
    a = make(corridor)
    b = make(corridor, markers, trigger="request")
    for loc in (a, b):
        loc.set_pose([1.0, 0.0, 0.0], np.diag([0.05**2, 0.05**2, 0.03**2]))
    drive(a, corridor, None)
    out = drive(b, corridor, markers)
    assert {o.fate for o in out} == {"not_triggered"}
    np.testing.assert_array_equal(a.particles, b.particles)
    np.testing.assert_array_equal(a.weights, b.weights)


def test_motion_noise_of_one_gated_step_is_the_models(corridor, markers):
    """Only odom_alpha3, a flat likelihood and no resampling: x spread after one 0.21 m step is sqrt(a3)·0.21."""
    amcl = dict(odom_model_type="diff-corrected", odom_alpha1=0.0, odom_alpha2=0.0, odom_alpha3=0.2,
                odom_alpha4=0.0, laser_z_hit=0.0, laser_z_rand=1.0, resample_interval=1000, max_particles=5000)
    loc = make(corridor, markers, amcl=amcl, trigger="request")
    loc.set_pose([1.0, 0.0, 0.0], np.zeros((3, 3)))
    drive(loc, corridor, markers, length=0.21)
    assert loc.status().laser_updates == 2
    n = len(loc.particles)
    expected = math.sqrt(0.2) * 0.21
    # the sample std of n normal draws has a relative standard error of 1/sqrt(2n) (1 % here); allow 4 of them
    assert abs(np.std(loc.particles[:, 0]) - expected) < 4 * expected / math.sqrt(2 * n)
    assert np.std(loc.particles[:, 1]) < 1e-9


def test_a_fix_is_carried_to_the_particles_instant(corridor, markers):
    """Particles at x = 1.0 (last weighed scan); the frame at 1.15 m. The reset lands where the robot was at 1.0."""
    loc = make(corridor, markers, trigger="always",
               policy=dataclasses.replace(LocalizerConfig().corrector.policy, policy="reset"))
    loc.set_pose([1.0, 0.0, 0.0], np.diag([0.05**2, 0.05**2, 0.03**2]))
    loc.on_odom(0.0, [0.0, 0.0, 0.0])
    assert loc.on_scan(0.0, scan_at(corridor, [1.0, 0.0, 0.0]))
    # the robot drives to x = 1.15 turning by 0.1 rad, below both gates
    for k in range(1, 16):
        loc.on_odom(0.05 * k, [0.01 * k, 0.0, 0.1 * k / 15])
    truth = np.array([1.15, 0.0, 0.1])
    out = loc.on_fix(0.75, [(1, marker_seen(markers, 1, truth))])
    assert out.fate == "applied" and out.reason == "reset"
    np.testing.assert_allclose(out.base_in_map, truth, atol=1e-9)
    est = loc.estimate().pose
    assert np.hypot(*(est[:2] - [1.0, 0.0])) < 0.005 and abs(est[2]) < 0.005
    assert np.hypot(*(loc.base_in_map()[:2] - truth[:2])) < 0.005
    # the first scan after a reset is weighed even though the robot has not moved since
    assert loc.on_scan(0.75, scan_at(corridor, truth))


def test_carry_covariance_matches_monte_carlo():
    rng = np.random.default_rng(5)
    pose = np.array([2.0, -1.0, 0.7])
    cov = np.diag([0.02**2, 0.03**2, 0.05**2])
    delta = np.array([1.2, 0.4, -0.3])
    moved, moved_cov = _carry(pose, cov, delta)
    samples = compose(rng.multivariate_normal(pose, cov, 200_000), delta)
    np.testing.assert_allclose(moved, compose(pose, delta), atol=1e-12)
    np.testing.assert_allclose(np.cov(samples.T), moved_cov, rtol=0.02, atol=2e-6)


def test_timing_drops_are_counted_never_used(corridor, markers):
    loc = make(corridor, markers)
    loc.set_pose([1.0, 0.0, 0.0], np.diag([0.05**2, 0.05**2, 0.03**2]))
    scan = scan_at(corridor, [1.0, 0.0, 0.0])
    seen = [(1, marker_seen(markers, 1, np.array([1.0, 0.0, 0.0])))]
    assert loc.on_fix(0.0, seen).reason == "no_odom"
    assert not loc.on_scan(0.0, scan)  # no odometry yet
    for k in range(100):
        loc.on_odom(0.05 * k, [0.0, 0.0, 0.0])
    loc.on_odom(4.0, [0.0, 0.0, 0.0])  # backwards (by less than odom_history: not a clock reset)
    assert loc.on_scan(4.95, scan)
    assert not loc.on_scan(4.9, scan)  # backwards
    assert not loc.on_scan(5.2, scan)  # 0.25 s past the latest odometry
    assert loc.on_fix(1.0, seen).reason == "stale"  # older than the 2 s history
    assert loc.on_fix(5.0, seen).fate == "applied"  # 0.05 s ahead: extrapolated
    assert loc.on_fix(4.99, seen).reason == "frame_backwards"
    assert loc.on_fix(5.01, [(99, np.eye(4))]).fate == "gated"
    status = loc.status()
    assert status.drops == {"scan_no_odom": 2, "odom_backwards": 1, "scan_backwards": 1}
    assert status.fixes == {"dropped": 3, "applied": 1, "gated": 1}
    assert set(status.fixes) <= set(FATES)
    assert status.laser_scans == 1 and status.laser_updates == 1
    with pytest.raises(InputError, match="ranges"):
        loc.on_scan(6.0, scan[:-1])
    with pytest.raises(InputError):
        loc.on_scan(6.0, np.zeros(0))
    with pytest.raises(InputError):
        loc.on_odom(6.0, [math.nan, 0.0, 0.0])
    with pytest.raises(InputError):
        loc.on_scan(math.inf, scan)
    with pytest.raises(ConfigError, match="no markers"):
        make(corridor).on_fix(5.0, seen)


def test_odom_in_map_closes_the_tf_chain(corridor):
    loc = make(corridor)
    loc.set_pose([1.0, 0.0, 0.0], np.diag([0.05**2, 0.05**2, 0.03**2]))
    drive(loc, corridor, None, length=1.0)
    est = loc.estimate().pose
    k = round(loc.stamp / 0.05)  # the last weighed scan: about 0.2 m before the end
    assert 79 <= k <= 84
    odom_at_update = np.array([1.0 + 0.01 * k - 1.0, 0.0, 0.0])
    np.testing.assert_allclose(compose(loc.odom_in_map(), odom_at_update), est, atol=1e-9)
    assert np.hypot(*(loc.base_in_map()[:2] - [2.0, 0.0])) < 0.05


def test_nomotion_update_and_global_localization(corridor):
    loc = make(corridor)
    loc.set_pose([1.0, 0.0, 0.0], np.diag([0.05**2, 0.05**2, 0.03**2]))
    scan = scan_at(corridor, [1.0, 0.0, 0.0])
    for t in (0.0, 0.1, 0.2):
        loc.on_odom(t, [0.0, 0.0, 0.0])
    assert loc.on_scan(0.0, scan)
    assert not loc.on_scan(0.1, scan)
    loc.request_nomotion_update()
    assert loc.on_scan(0.2, scan)
    loc.global_localization()
    assert len(loc.particles) == 2000 and np.ptp(loc.particles[:, 0]) > 10.0


def test_set_map_keeps_the_particles(corridor):
    loc = make(corridor)
    loc.set_pose([1.0, 0.0, 0.0], np.diag([0.05**2, 0.05**2, 0.03**2]))
    before = loc.particles.copy()
    loc.set_map(OccupancyGrid(corridor.data.copy(), corridor.resolution, corridor.origin))
    np.testing.assert_array_equal(loc.particles, before)


def test_config_yaml_round_trip_and_errors(tmp_path):
    cfg = LocalizerConfig.from_yaml(preset_path("cedri_tracking"))
    assert cfg.amcl.max_particles == 3000 and cfg.amcl.odom_model_type == "diff-corrected"
    assert LocalizerConfig.from_yaml(preset_path("cedri_global")).amcl.max_particles == 10000
    assert LocalizerConfig.from_yaml(preset_path("hallway_bench")).amcl.odom_alpha4 == 0.08
    assert LocalizerConfig.from_mapping(cfg.to_mapping()) == cfg
    # a ROS amcl params file is a valid localizer config
    ros = tmp_path / "amcl.yaml"
    ros.write_text("min_particles: 200\nlaser_model_type: likelihood_field\nodom_alpha1: 0.1\n")
    assert LocalizerConfig.from_yaml(ros).amcl.odom_alpha1 == 0.1
    nested = {"corrector": {"trigger": "request", "policy": {"policy": "reset"},
                            "consistency": {"min_disagreements": 2}},
              "markers": {"combine": "closest"}, "odom_tolerance": 0.05}
    c = LocalizerConfig.from_mapping(nested)
    assert (c.corrector.trigger, c.corrector.policy.policy, c.corrector.consistency.min_disagreements) == (
        "request", "reset", 2)
    assert c.markers.combine == "closest" and c.odom_tolerance == 0.05
    for bad, match in (({"min_particle": 3}, "unknown parameter"), ({"corrector": {"policy": {"polcy": 1}}}, "polcy"),
                       ({"markers": {"solver": "x"}}, "solver"), ({"odom_tolerance": -1.0}, "odom_tolerance"),
                       ({"odom_history": "a"}, "odom_history"), ({"corrector": [1]}, "mapping")):
        with pytest.raises(ConfigError, match=match):
            LocalizerConfig.from_mapping(bad)
    with pytest.raises(ConfigError, match="unknown localizer preset"):
        preset_path("nope")


def test_state_save_and_load(tmp_path, corridor):
    loc = make(corridor)
    loc.set_pose([3.0, 0.5, 0.2], np.diag([0.1**2, 0.1**2, 0.05**2]))
    est = loc.estimate()
    path = tmp_path / "state.json"
    loc.save_state(path)
    other = make(corridor, seed=9)
    other.load_state(path)
    assert np.hypot(*(other.estimate().pose[:2] - est.pose[:2])) < 0.01
    loc.save_state(path, particles=True)
    other.load_state(path)
    np.testing.assert_array_equal(other.particles, loc.particles)
    assert json.loads(path.read_text())["format"] == "tagloc-localizer-state"
    path.write_text('{"format": "tagloc-localizer-state", "pose": [1, 2]}')
    before = other.particles.copy()
    with pytest.raises(FormatError, match="bad localizer state"):
        other.load_state(path)
    np.testing.assert_array_equal(other.particles, before)
    path.write_text("{not json")
    with pytest.raises(FormatError, match="not a localizer state"):
        other.load_state(path)


WRITER = """
import sys, numpy as np
from tagloc.filters import AmclConfig
from tagloc.localizer import LaserSpec, Localizer, LocalizerConfig
from tagloc.maps import OccupancyGrid
data = np.zeros((40, 40), np.int8); data[0] = 100
cfg = LocalizerConfig(amcl=AmclConfig(max_particles=50000, min_particles=50000))
laser = LaserSpec(np.linspace(-1, 1, 10), 0.1, 5.0)
loc = Localizer(cfg, OccupancyGrid(data, 0.1), laser, rng=np.random.default_rng(1))
print("ready", flush=True)
k = 0
while True:
    loc.set_pose([1 + k % 2, 1.0, 0.0], np.eye(3) * 0.01)
    loc.save_state(sys.argv[1], particles=True)
    k += 1
"""


def test_a_writer_killed_mid_write_leaves_a_whole_file(tmp_path, corridor):
    path = tmp_path / "state.json"
    loc = make(corridor)
    loc.save_state(path, particles=True)
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(1.5)  # several 50 000-particle writes of a few MB each
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    state = json.loads(path.read_text())
    assert len(state["particles"]) in (2000, 50000)
    big = make(corridor, amcl=dict(max_particles=50000, min_particles=500))
    big.load_state(path)
    assert len(big.particles) == len(state["particles"])


def test_set_pose_with_a_stamp_before_any_odometry(corridor):
    """Minimal failing example of the event-stream fuzz: a stamped /initialpose before odometry raised."""
    loc = make(corridor)
    loc.set_pose([1.0, 0.0, 0.0], np.diag([0.05**2, 0.05**2, 0.03**2]), stamp=0.0)
    assert loc.stamp == 0.0 and np.hypot(*(loc.estimate().pose[:2] - [1.0, 0.0])) < 0.01
    loc.on_odom(0.0, [0.0, 0.0, 0.0])
    with pytest.raises(InputError, match="no odometry at stamp"):
        loc.set_pose([1.0, 0.0, 0.0], np.eye(3) * 0.01, stamp=50.0)


def test_malformed_calls_raise_input_errors_and_are_counted(corridor, markers):
    """Minimal failing examples of the fuzz: text or None where numbers belong raised ValueError/TypeError."""
    loc = make(corridor, markers)
    loc.on_odom(0.0, [0.0, 0.0, 0.0])
    calls = [(loc.on_scan, (0.0, "ranges")), (loc.on_scan, (0.0, None)), (loc.on_scan, (None, np.ones(181))),
             (loc.on_odom, ("t", [0, 0, 0])), (loc.on_odom, (0.1, "pose")), (loc.on_fix, (0.0, [(1,)])),
             (loc.on_fix, (0.0, [("a", np.eye(4))])), (loc.set_pose, ("pose", np.eye(3)))]
    for method, args in calls:
        with pytest.raises(InputError):
            method(*args)
    assert loc.status().drops == {"scan_invalid": 3, "odom_invalid": 2, "frame_invalid": 2, "pose_invalid": 1}
    assert loc.status().laser_scans == 0 and loc.status().frames == 0


def test_poses_and_spreads_beyond_max_coord_are_input_errors(corridor, tmp_path):
    """Minimal failing example of the fuzz: set_pose at 1e200 m gave an inf covariance (float spacing 1e184)."""
    from tagloc.localizer import MAX_COORD

    loc = make(corridor)
    loc.set_pose([1.0, 0.0, 0.0], np.diag([0.05**2, 0.05**2, 0.03**2]))
    before = loc.particles.copy()
    for pose, cov in (([1e200, 1e200, 0.0], np.eye(3) * 0.04), ([1.0, 0.0, 0.0], np.eye(3) * 1e300)):
        with pytest.raises(InputError, match="1e\\+09"):
            loc.set_pose(pose, cov)
    with pytest.raises(InputError, match="from the origin"):
        loc.on_odom(0.0, [2 * MAX_COORD, 0.0, 0.0])
    np.testing.assert_array_equal(loc.particles, before)
    path = tmp_path / "state.json"
    loc.save_state(path, particles=True)
    state = json.loads(path.read_text())
    state["particles"][0][0] = 1e200
    path.write_text(json.dumps(state))
    with pytest.raises(FormatError, match="from the origin"):
        loc.load_state(path)
    np.testing.assert_array_equal(loc.particles, before)
    loc.set_pose([MAX_COORD, -MAX_COORD, 0.0], np.eye(3) * MAX_COORD)  # the bound itself is accepted
    assert np.isfinite(loc.estimate().cov).all()
    assert loc.status().drops == {"pose_invalid": 2, "odom_invalid": 1, "state_invalid": 1}


def test_a_fix_off_the_map_is_rejected(corridor, markers):
    """Minimal failing example of the event stream: after global localization a marker seen 1e100 times
    too far along its line of sight (a valid rigid transform) reset the particles to x = -3.8e99."""
    loc = make(corridor, markers)
    loc.on_odom(0.0, [0.0, 0.0, 0.0])
    loc.global_localization()
    pose = np.array([3.0, 0.0, 0.0])
    far = marker_seen(markers, 3, pose)
    far[:3, 3] *= 1e100
    out = loc.on_fix(0.0, [(3, far)])
    assert (out.fate, out.reason) == ("gated", "off_map")
    assert np.abs(loc.particles[:, :2]).max() < 20.0
    assert loc.marker_localizer.rejection_summary()["off_map"] == 1
    near_edge = marker_seen(markers, 3, pose)
    near_edge[:3, 3] *= 1.5  # the same marker, farther up along the ray: the fix stays on the map
    assert loc.on_fix(0.05, [(3, near_edge)]).fate == "applied"


def test_a_clock_reset_starts_the_timeline_anew(corridor):
    """Minimal failing example of the event stream: after the clock jumped back 30 s every later
    odometry reading, scan and frame was dropped as out of order until the clock caught up."""
    loc = make(corridor)
    loc.set_pose([1.0, 0.0, 0.0], np.diag([0.05**2, 0.05**2, 0.03**2]))
    for k in range(40):
        loc.on_odom(30.0 + 0.05 * k, [0.0, 0.0, 0.0])
    assert loc.on_scan(31.95, scan_at(corridor, [1.0, 0.0, 0.0]))
    loc.on_odom(31.0, [0.0, 0.0, 0.0])  # 0.95 s back: out of order
    updated = []
    for k in range(30):  # the clock restarts at 0 while the robot drives on
        x = 0.01 * k
        loc.on_odom(0.05 * k, [x, 0.0, 0.0])
        updated.append(loc.on_scan(0.05 * k, scan_at(corridor, [1.0 + x, 0.0, 0.0])))
    assert loc.status().drops == {"odom_backwards": 1, "clock_reset": 1}
    assert updated.index(True) == 21 and sum(updated) == 1  # |dx| > update_min_d = 0.2 m at x = 0.21
    assert np.hypot(*(loc.base_in_map()[:2] - [1.29, 0.0])) < 0.03


def test_detect_then_on_detections_is_on_image(corridor, markers):
    """on_image in two halves (a node detects outside its lock) gives the same outcome, and detect changes nothing."""
    from tagloc.sim.camera import CeilingCamera, CeilingCameraConfig

    truth = np.array([3.05, 0.02, 0.1])
    image = CeilingCamera(CeilingCameraConfig(camera_in_base=CAMERA_IN_BASE), markers).render(
        truth, np.random.default_rng(4))
    whole, halves = (make(corridor, markers, trigger="always") for _ in range(2))
    for loc in (whole, halves):
        loc.set_pose(truth, np.diag([0.05**2, 0.05**2, 0.03**2]))
        loc.on_odom(0.0, [0.0, 0.0, 0.0])
    before = halves.particles.copy(), halves.status()
    detections = halves.detect(image)
    assert sorted(d.id for d in detections) == [3, 4]
    np.testing.assert_array_equal(halves.particles, before[0])
    assert halves.status() == before[1]
    a, b = whole.on_image(0.0, image), halves.on_detections(0.0, detections)
    assert a.fate == b.fate == "applied" and a.marker_ids == b.marker_ids and len(a.marker_ids) >= 1
    np.testing.assert_array_equal(a.base_in_map, b.base_in_map)
    np.testing.assert_array_equal(a.cov, b.cov)
    np.testing.assert_array_equal(whole.particles, halves.particles)
    assert np.hypot(*(a.base_in_map[:2] - truth[:2])) < 0.02
    assert halves.on_detections(0.05, []) is None and halves.status().frames == 2
    for bad in ([(3, np.eye(4))], None):
        with pytest.raises(InputError):
            halves.on_detections(0.1, bad)
    with pytest.raises(InputError):
        halves.detect(np.zeros((4, 4), np.float32))
    assert halves.status().drops == {"frame_invalid": 2}  # detect counts nothing; on_detections counts its own


def test_fix_outcome_carries_the_covariance_the_corrector_used(corridor, markers):
    """FixOutcome.cov is the solver's covariance of the fix; a reset at the particles' instant draws from it."""
    from tagloc.markers.localize import MarkerLocalizer

    policy = dataclasses.replace(LocalizerConfig().corrector.policy, policy="reset", min_std_xy=1e-4,
                                 min_std_yaw=1e-4)
    loc = make(corridor, markers, trigger="always", policy=policy)
    loc.set_pose([4.0, 0.0, 0.0], np.diag([0.05**2, 0.05**2, 0.03**2]))
    loc.on_odom(0.0, [0.0, 0.0, 0.0])
    assert loc.on_scan(0.0, scan_at(corridor, [4.0, 0.0, 0.0]))
    seen = marker_seen(markers, 4, [4.0, 0.01, 0.02])
    out = loc.on_fix(0.0, [(4, seen)])
    assert out.fate == "applied" and out.reason == "reset"
    reference = MarkerLocalizer(loc.config.markers, camera_preset("d435i_480"), CAMERA_IN_BASE, markers)
    np.testing.assert_allclose(out.cov, reference.observe_pose(4, seen).cov, rtol=1e-12)
    # The particles were drawn from N(fix, cov): each sample variance within 5 sigma (sqrt(2/N)) of cov's.
    n = loc.particles.shape[0]
    sample = np.cov(loc.particles.T)
    tolerance = 5.0 * math.sqrt(2.0 / n)
    np.testing.assert_allclose(np.diag(sample), np.diag(out.cov), rtol=tolerance)


def _dropout_fixes(loc, corridor, markers):
    """A scan at x = 1, then 2 m on odometry alone that drifts: the robot ends 0.3 m to +y of where it says."""
    loc.set_pose([1.0, 0.0, 0.0], np.diag([0.05**2, 0.05**2, 0.03**2]))
    loc.on_odom(0.0, [0.0, 0.0, 0.0])
    assert loc.on_scan(0.0, scan_at(corridor, [1.0, 0.0, 0.0]))
    outcomes = []
    for k in range(1, 41):
        t = 0.1 * k
        loc.on_odom(t, [0.05 * k, 0.0, 0.0])
        if k >= 37:  # frames only at the end, 1.85-2.0 m from the particles' instant
            truth = np.array([1.0 + 0.05 * k, 0.0075 * k, 0.0])
            outcomes.append(loc.on_fix(t, [(3, marker_seen(markers, 3, truth))]))
    return outcomes


def test_stale_particles_skip_the_screen(corridor, markers, monkeypatch):
    """F2's case: fixes seen after a LiDAR dropout are off the stale particles by the odometry's drift."""
    import tagloc.localizer as localizer_module

    loc = make(corridor, markers)
    outcomes = _dropout_fixes(loc, corridor, markers)
    assert [o.fate for o in outcomes] == ["applied"] * 4
    assert loc.status().unscreened == 4 and not loc.corrector.monitor.is_flagged(3)
    # four fused fixes take the estimate most of the way from the odometry's y = 0 to the true 0.3 m
    assert 0.18 < loc.base_in_map()[1] < 0.32
    # without the rule the screen holds the same fixes back and flags the good marker
    monkeypatch.setattr(localizer_module, "STALE_UPDATES", math.inf)
    loc = make(corridor, markers)
    outcomes = _dropout_fixes(loc, corridor, markers)
    assert "applied" not in {o.fate for o in outcomes} and loc.status().unscreened == 0
    assert loc.corrector.monitor.is_flagged(3)


def _make_surveyed(grid, db, mode):
    cfg = LocalizerConfig(amcl=AmclConfig(laser_max_beams=60, max_particles=2000, min_particles=500))
    cfg = dataclasses.replace(cfg, markers=dataclasses.replace(cfg.markers, survey_covariance=mode))
    loc = Localizer(cfg, grid, LaserSpec(BEAMS, 0.05, 8.0), markers=db, camera=camera_preset("d435i_480"),
                    camera_in_base=CAMERA_IN_BASE, rng=np.random.default_rng(3))
    loc.set_pose([1.0, 0.0, 0.0], np.diag([0.05**2, 0.05**2, 0.03**2]))
    return loc


def test_a_surveyed_database_weighs_the_fixes_as_survey_covariance_says(corridor, markers):
    """``screen``: the filter and the fixes bit-identical to the database without covariances;
    ``fuse``: the same fates, each fix's covariance larger by the marker's share."""
    cov = np.diag([0.01**2, 0.01**2, 0.002**2, 0.001**2, 0.001**2, 0.002**2])
    surveyed = MarkerDatabase(list(markers), "surveyed", pose_covariances={m.id: cov for m in markers})
    runs = {}
    for name, db, mode in (("plain", markers, "screen"), ("screen", surveyed, "screen"), ("fuse", surveyed, "fuse")):
        loc = _make_surveyed(corridor, db, mode)
        runs[name] = (loc, drive(loc, corridor, markers))
    (plain, out_plain), (screen, out_screen), (_, out_fuse) = runs["plain"], runs["screen"], runs["fuse"]
    np.testing.assert_array_equal(plain.particles, screen.particles)
    assert [o.fate for o in out_plain] == [o.fate for o in out_screen] == [o.fate for o in out_fuse]
    for a, b, c in zip(out_plain, out_screen, out_fuse, strict=True):
        np.testing.assert_array_equal(a.cov, b.cov)
        assert np.all(np.diag(c.cov) - np.diag(a.cov) >= [0.01**2, 0.01**2, 0.002**2 * 0.99])


def test_a_marker_off_within_its_survey_is_not_held(corridor, markers):
    """Marker 2 entered 0.15 m off across the corridor (where the LiDAR backs the filter) where its
    survey says 0.08 m: held back by the consistency check without its covariance (``off``), used
    with it (``screen``)."""
    moved = [dataclasses.replace(m, y=m.y + 0.15) if m.id == 2 else m for m in markers]
    loose = {2: np.diag([0.02**2, 0.08**2, 0.002**2, 0.002**2, 0.002**2, 0.002**2])}
    db = MarkerDatabase(moved, "marker 2 off", pose_covariances=loose)
    fates = {}
    for mode in ("off", "screen"):
        loc = _make_surveyed(corridor, db, mode)
        fates[mode] = [o.fate for o in drive(loc, corridor, markers) if 2 in o.marker_ids or o.fate == "held"]
    assert fates["off"].count("held") >= 5, fates["off"]
    assert "held" not in fates["screen"] and fates["screen"].count("applied") >= 20, fates["screen"]
