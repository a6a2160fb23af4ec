"""The AMCL filter on a synthetic room: convergence, KLD, gates, clusters, recovery, errors."""

import dataclasses
import math

import numpy as np
import pytest

from tagloc.config import config_from_mapping
from tagloc.errors import ConfigError, InputError
from tagloc.filters import Amcl, AmclConfig
from tagloc.geometry import wrap_angle
from tagloc.maps import OccupancyGrid, raycast

BEAMS = np.linspace(-0.75 * math.pi, 0.75 * math.pi, 181)
TRUTH = np.array([2.3, 1.7, 0.4])


@pytest.fixture(scope="module")
def room():
    """An 8 m × 6 m room with an asymmetric set of boxes, 0.05 m cells."""
    data = np.full((120, 160), 100, np.int8)
    data[2:118, 2:158] = 0
    data[20:40, 100:110] = 100
    data[80:90, 30:70] = 100
    data[60:64, 120:150] = 100
    return OccupancyGrid(data, 0.05, (-1.0, -0.5, 0.0))


def scan_at(grid, pose, laser=(0.1, 0.0, 0.0)):
    c, s = math.cos(pose[2]), math.sin(pose[2])
    lx, ly = pose[0] + c * laser[0] - s * laser[1], pose[1] + s * laser[0] + c * laser[1]
    return raycast(grid, lx, ly, pose[2] + laser[2] + BEAMS, 8.0)


def make(grid, seed=1, **kw):
    values = dict(laser_max_beams=60, update_min_d=0.0, update_min_a=0.0, resample_interval=1)
    values.update(kw)
    return Amcl(AmclConfig(**values), grid, BEAMS, (0.1, 0.0, 0.0), rng=np.random.default_rng(seed),
                range_min=0.05, range_max=8.0)


def test_converges_and_kld_shrinks_the_particle_set(room):
    f = make(room, min_particles=100, max_particles=5000, recovery_alpha_slow=0.0, recovery_alpha_fast=0.0)
    f.reset(TRUTH + [0.2, -0.2, 0.1], np.diag([0.3**2, 0.3**2, 0.2**2]))
    scan = scan_at(room, TRUTH)
    counts = []
    for _ in range(12):
        f.force_update()
        assert f.update([0.0, 0.0, 0.0], scan)
        counts.append(f.particles.shape[0])
    assert counts[0] > 2000  # broad after the first scan
    assert counts[-1] < 0.2 * counts[0]
    # KLD: the final count is ROS's limit for the bins the resampled set occupies (+1: it stops at count > limit)
    assert counts[-1] == f._limits[f.bin_count()] + 1
    est = f.estimate()
    # no motion, so no motion noise: the particles stay on the initial draws near the truth
    assert np.hypot(*(est.pose[:2] - TRUTH[:2])) < 0.1
    assert abs(wrap_angle(est.pose[2] - TRUTH[2])) < 0.05


@pytest.mark.parametrize("model", ["likelihood_field", "likelihood_field_prob", "beam"])
def test_tracks_a_drive_with_every_laser_model(room, model):
    f = make(room, laser_model_type=model, min_particles=300, max_particles=300, odom_model_type="diff-corrected",
             odom_alpha1=0.05, odom_alpha2=0.05, odom_alpha3=0.05, odom_alpha4=0.05, do_beamskip=True)
    truth = np.array([0.5, 1.0, 0.0])
    f.reset(truth, np.diag([0.05**2, 0.05**2, 0.05**2]))
    odom = np.array([5.0, 5.0, 1.0])  # an odom frame unrelated to the map
    errs = []
    for k in range(20):
        step = np.array([0.15, 0.0, 0.05])
        if k:
            c, s = math.cos(truth[2]), math.sin(truth[2])
            truth = truth + [c * step[0], s * step[0], step[2]]
            c, s = math.cos(odom[2]), math.sin(odom[2])
            odom = odom + [c * step[0], s * step[0], step[2]]
        assert f.update(odom, scan_at(room, truth))
        errs.append(np.hypot(*(f.estimate().pose[:2] - truth[:2])))
    assert np.mean(errs) < 0.05 and max(errs) < 0.12


def test_same_seed_same_bytes_other_seed_differs(room):
    runs = []
    for seed in (7, 7, 8):
        f = make(room, seed=seed, min_particles=100, max_particles=1000)
        f.reset(TRUTH, np.diag([0.1, 0.1, 0.05]))
        for k in range(4):
            f.update([0.1 * k, 0.0, 0.02 * k], scan_at(room, TRUTH + [0.1 * k, 0, 0.02 * k]))
        runs.append((f.particles.tobytes(), f.weights.tobytes(), f.estimate().pose.tobytes()))
    assert runs[0] == runs[1]
    assert runs[0][0] != runs[2][0]


def test_update_gates_and_forced_update(room):
    f = make(room, update_min_d=0.2, update_min_a=0.5, max_particles=200, min_particles=200)
    scan = scan_at(room, TRUTH)
    assert f.update([0.0, 0.0, 0.0], scan)  # the first scan always updates
    assert not f.update([0.15, 0.15, 0.4], scan)  # |dx|, |dy| <= 0.2 and |dyaw| <= 0.5
    assert f.update([0.0, 0.21, 0.0], scan)
    assert not f.update([0.0, 0.21, 0.0], scan)
    f.force_update()
    assert f.update([0.0, 0.21, 0.0], scan)
    assert f.update([0.0, 0.21, 0.6], scan)


def test_resample_interval_and_selective_resampling(room):
    f = make(room, resample_interval=2, max_particles=500, min_particles=500)
    f.reset(TRUTH, np.diag([0.2, 0.2, 0.1]))
    scan = scan_at(room, TRUTH)
    f.update([0, 0, 0], scan)
    assert np.ptp(f.weights) > 0  # first update: weighed, not resampled
    f.force_update()
    f.update([0, 0, 0], scan)
    assert np.ptp(f.weights) == 0
    g = make(room, selective_resampling=True, max_particles=500, min_particles=500)
    g.reset(TRUTH, np.diag([1e-6, 1e-6, 1e-6]))
    before = g.particles.copy()
    g.update([0, 0, 0], scan)  # near-identical particles: N_eff ≈ N, no resampling
    assert g.n_effective > 250
    np.testing.assert_array_equal(g.particles, before)


def test_estimate_is_the_heaviest_cluster(room):
    f = make(room, max_particles=1000, min_particles=100)
    rng = np.random.default_rng(4)
    a = np.column_stack([rng.normal(1.0, 0.05, 600), rng.normal(1.0, 0.05, 600), rng.normal(0.3, 0.02, 600)])
    b = np.column_stack([rng.normal(4.0, 0.05, 400), rng.normal(3.0, 0.05, 400), rng.normal(-2.0, 0.02, 400)])
    w = np.concatenate([np.full(600, 0.7 / 600), np.full(400, 0.3 / 400)])
    f.set_particles(np.vstack([a, b]), w)
    est = f.estimate()
    assert est.n_clusters == 2 and est.weight == pytest.approx(0.7)
    np.testing.assert_allclose(est.pose, a.mean(axis=0), atol=1e-9)
    np.testing.assert_allclose(est.cluster_cov, np.cov(a.T, bias=True), atol=1e-9)
    # cov is the whole set's, as ROS publishes (amcl_node.cpp: set->cov): about the set's weighted mean
    # (circular in yaw), with the yaw residuals wrapped
    p = np.vstack([a, b])
    mean_yaw = math.atan2(np.dot(w, np.sin(p[:, 2])), np.dot(w, np.cos(p[:, 2])))
    e = np.column_stack([p[:, :2] - w @ p[:, :2], wrap_angle(p[:, 2] - mean_yaw)])
    np.testing.assert_allclose(est.cov, (w[:, None] * e).T @ e, atol=1e-9)
    # two clusters 3.6 m apart: the set's position spread is metres, the cluster's centimetres
    assert np.sqrt(np.linalg.eigvalsh(est.cov[:2, :2]).max()) > 1.5
    assert np.sqrt(np.linalg.eigvalsh(est.cluster_cov[:2, :2]).max()) < 0.07


def test_global_localization_is_uniform_over_free_cells(room):
    f = make(room, max_particles=20000, min_particles=100)
    f.global_localization()
    p = f.particles
    assert p.shape == (20000, 3)
    rows, cols = room.world_to_cell(p[:, :2])
    assert room.free[rows, cols].all()
    # the free area left of the room's centre line vs the right: fractions match the cell counts
    split = room.cell_to_world(0, 80)[0]
    free_left = room.free[:, :80].sum() / room.free.sum()
    assert np.mean(p[:, 0] < split) == pytest.approx(free_left, abs=5 * math.sqrt(0.25 / 20000))
    assert np.std(p[:, 2]) == pytest.approx(math.pi / math.sqrt(3), rel=0.02)


def test_global_localization_draws_as_from_the_argwhere_index(room):
    """The flat int32 free-cell index draws the very poses a (F, 2) ``np.argwhere`` index would, from
    the same random numbers: per particle one uniform picks the cell, two place the pose in it, one
    draws the yaw (a NumPy reference of ROS's uniform global localization)."""
    f = make(room, seed=7, max_particles=3000, min_particles=100)
    assert f._free_cells.dtype == np.int32 and f._free_cells.size == room.free.sum()
    f.global_localization()
    cells = np.argwhere(room.free)
    rng = np.random.default_rng(7)
    rng.standard_normal((3000, 3))  # the constructor's reset
    u = rng.random((3000, 4))
    pick = cells[(u[:, 0] * len(cells)).astype(np.int64)]
    gx, gy = (pick[:, 1] + u[:, 1]) * room.resolution, (pick[:, 0] + u[:, 2]) * room.resolution
    expect = np.column_stack([gx + room.origin[0], gy + room.origin[1], u[:, 3] * 2 * math.pi - math.pi])
    np.testing.assert_allclose(f.particles, expect, rtol=0, atol=1e-12)


def test_recovery_injects_random_particles_at_rate_w_diff(room):
    f = make(room, max_particles=4000, min_particles=4000)
    f.reset(TRUTH, np.diag([1e-4, 1e-4, 1e-4]))
    f.w_slow, f.w_fast = 1.0, 0.6  # w_diff = 0.4
    f.resample()
    far = np.hypot(f.particles[:, 0] - TRUTH[0], f.particles[:, 1] - TRUTH[1]) > 0.2
    assert far.mean() == pytest.approx(0.4 * 0.99, abs=5 * math.sqrt(0.24 / 4000) + 0.01)
    assert f.w_slow == 0.0 and f.w_fast == 0.0


def test_bad_inputs_give_one_line_errors(room):
    f = make(room, max_particles=100, min_particles=10)
    cases = [
        (InputError, lambda: f.update([0.0, math.nan, 0.0], np.ones(BEAMS.size)), "odom_pose"),
        (InputError, lambda: f.reset([0.0, 0.0, math.nan], np.eye(3)), "NaN"),
        (InputError, lambda: f.reset([0.0, 0.0, 0.0], -np.eye(3)), "positive semi-definite"),
        (InputError, lambda: f.weigh(np.ones(BEAMS.size - 1)), "180 ranges"),
        (InputError, lambda: f.set_particles(np.zeros((5, 2)), np.ones(5)), "shape"),
        (InputError, lambda: f.set_particles(np.zeros((500, 3)), np.ones(500)), "N <= 100"),
        (ConfigError, lambda: AmclConfig(min_particles=600, max_particles=500), "min_particles=600 > max_particles"),
        (ConfigError, lambda: AmclConfig(laser_model_type="beams"), "laser_model_type='beams'"),
        (ConfigError, lambda: AmclConfig(odom_model_type="ackermann"), "odom_model_type='ackermann'"),
        (ConfigError, lambda: config_from_mapping(AmclConfig, {"min_particles": 9, "max_particles": 5}, "amcl.yaml"),
         "amcl.yaml: min_particles=9 > max_particles=5"),
        (ConfigError, lambda: config_from_mapping(AmclConfig, {"laser_z_hitt": 0.5}, "amcl.yaml"), "laser_z_hitt"),
        (ConfigError, lambda: Amcl(AmclConfig(), room, BEAMS, rng=np.random.default_rng(0)), "range_max"),
    ]
    for exc, call, text in cases:
        with pytest.raises(exc, match=None) as info:
            call()
        assert text in str(info.value) and "\n" not in str(info.value)


def test_nan_and_inf_ranges_are_handled(room):
    f = make(room, max_particles=200, min_particles=200)
    f.reset(TRUTH, np.diag([0.01, 0.01, 0.01]))
    scan = scan_at(room, TRUTH)
    scan[::3] = np.nan
    scan[1::7] = np.inf
    f.update([0, 0, 0], scan)
    assert np.isfinite(f.weights).all() and f.weights.sum() == pytest.approx(1.0)


def test_omni_corrected_turn_probe_through_the_public_api(room):
    """Issue 9's probe: a pure 0.8 rad turn, only odom_alpha1 = 0.2 → yaw std √0.2·0.8 = 0.358 rad, no translation."""
    n = 20000
    f = make(room, odom_model_type="omni-corrected", odom_alpha1=0.2, odom_alpha2=0.0, odom_alpha3=0.0,
             odom_alpha4=0.0, odom_alpha5=0.0, min_particles=n, max_particles=n)
    f.reset(TRUTH, np.zeros((3, 3)))
    f.predict([1.0, 2.0, 0.3], [1.0, 2.0, 1.1])
    yaw = wrap_angle(f.particles[:, 2] - TRUTH[2] - 0.8)
    assert np.std(yaw) == pytest.approx(math.sqrt(0.2) * 0.8, rel=5.0 / math.sqrt(2 * n))  # 5 standard errors
    np.testing.assert_allclose(f.particles[:, :2] - TRUTH[:2], 0.0, atol=1e-12)


@pytest.mark.parametrize("restart", ["reset", "global_localization"])
def test_restart_zeroes_the_resample_count_and_converged_like_pf_init(room, restart):
    f = make(room, resample_interval=2, max_particles=500, min_particles=500)
    tight = np.diag([0.01**2, 0.01**2, 0.01**2])
    f.reset(TRUTH, tight)
    assert not f.converged  # pf_init_converged: not converged until a resample says so, however tight
    scan = scan_at(room, TRUTH)
    f.update([0, 0, 0], scan)  # update 1 of 2: weighed only
    f.force_update()
    f.update([0, 0, 0], scan)  # update 2 of 2: resampled
    assert np.ptp(f.weights) == 0 and f.converged
    f.force_update()
    f.update([0, 0, 0], scan)  # update 1 of the next 2
    if restart == "reset":
        f.reset(TRUTH, tight)
    else:
        f.global_localization()
    assert not f.converged
    f.update([0, 0, 0], scan)  # ROS: resample_count_ = 0 on the first scan after pf_init, so this is 1 of 2
    assert np.ptp(f.weights) > 0
    f.force_update()
    f.update([0, 0, 0], scan)
    assert np.ptp(f.weights) == 0


# ROS 1 amcl's parameter defaults, read one by one from amcl_node.cpp (AmclNode::AmclNode's
# private_nh_.param calls and updatePoseFromServer's init_pose_/init_cov_). The wiki lists the
# recovery alphas as 0.0 (disabled); the code's defaults are 0.001 and 0.1, and we follow the code.
ROS_AMCL_DEFAULTS = {
    "min_particles": 100,
    "max_particles": 5000,
    "kld_err": 0.01,
    "kld_z": 0.99,
    "update_min_d": 0.2,
    "update_min_a": math.pi / 6.0,
    "resample_interval": 2,
    "recovery_alpha_slow": 0.001,
    "recovery_alpha_fast": 0.1,
    "selective_resampling": False,
    "initial_pose_x": 0.0,
    "initial_pose_y": 0.0,
    "initial_pose_a": 0.0,
    "initial_cov_xx": 0.5 * 0.5,
    "initial_cov_yy": 0.5 * 0.5,
    "initial_cov_aa": (math.pi / 12.0) * (math.pi / 12.0),
    "laser_model_type": "likelihood_field",
    "laser_min_range": -1.0,
    "laser_max_range": -1.0,
    "laser_max_beams": 30,
    "laser_z_hit": 0.95,
    "laser_z_short": 0.1,
    "laser_z_max": 0.05,
    "laser_z_rand": 0.05,
    "laser_sigma_hit": 0.2,
    "laser_lambda_short": 0.1,
    "laser_likelihood_max_dist": 2.0,
    "do_beamskip": False,
    "beam_skip_distance": 0.5,
    "beam_skip_threshold": 0.3,
    "beam_skip_error_threshold": 0.9,
    "odom_model_type": "diff",
    "odom_alpha1": 0.2,
    "odom_alpha2": 0.2,
    "odom_alpha3": 0.2,
    "odom_alpha4": 0.2,
    "odom_alpha5": 0.2,
}
TAGLOC_ADDITIONS = {"laser_likelihood_surface": False}  # off = ROS's likelihood field


@pytest.mark.parametrize("name", sorted(ROS_AMCL_DEFAULTS))
def test_amcl_config_default_is_ros_amcl_default(name):
    value = getattr(AmclConfig(), name)
    expected = ROS_AMCL_DEFAULTS[name]
    assert type(value) is type(expected) and value == expected


def test_amcl_config_has_only_ros_parameters_and_the_documented_additions():
    cfg = AmclConfig()
    names = {f.name for f in dataclasses.fields(cfg)}
    assert names == set(ROS_AMCL_DEFAULTS) | set(TAGLOC_ADDITIONS)
    assert all(getattr(cfg, k) == v for k, v in TAGLOC_ADDITIONS.items())


def test_set_particles_keeps_wrapped_yaws_bit_identical(room):
    """Minimal failing example of the event stream: save_state/load_state moved yaws by an ulp.

    The wrap ``(y + pi) % 2pi - pi`` is not the identity on [-pi, pi) in floating point
    (0.0490385950235525 comes back as 0.04903859502355257), so a set handed back changed.
    """
    f = make(room, max_particles=1000, min_particles=100)
    rng = np.random.default_rng(5)
    yaws = np.concatenate([[0.0490385950235525, -math.pi], rng.uniform(-math.pi, math.pi, 996), [math.pi, 4.0]])
    parts = np.column_stack([np.full(1000, 2.0), np.full(1000, 1.5), yaws])
    f.set_particles(parts, np.ones(1000))
    np.testing.assert_array_equal(f.particles[:998, 2], yaws[:998])
    np.testing.assert_allclose(f.particles[998:, 2], [-math.pi, 4.0 - 2 * math.pi], atol=1e-15)
