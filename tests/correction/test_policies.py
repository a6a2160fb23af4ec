"""Correction policies, consistency check and triggers on a real Amcl holding a known particle set."""

import dataclasses

import numpy as np
import pytest

from tagloc.correction.consistency import ConsistencyConfig, ConsistencyMonitor
from tagloc.correction.policies import (
    PolicyConfig,
    apply_policy,
    floored_cov,
)
from tagloc.correction.triggers import TRIGGERS, CorrectorConfig, MarkerCorrector
from tagloc.errors import InputError
from tagloc.markers.database import Marker
from tagloc.markers.detection import Detection
from tagloc.markers.localize import MarkerFix, MarkerObservation
from tests.correction.particles import particle_filter

TRUTH = np.array([3.0, 1.0, 0.5])
FIX_COV = np.diag([0.03**2, 0.03**2, 0.02**2])


def _filter(center, std, n, seed):
    rng = np.random.default_rng(seed)
    return particle_filter(center + rng.standard_normal((n, 3)) * std, rng=rng)


def test_reset_puts_the_mean_at_the_fix():
    f = _filter(TRUTH + [2.0, -1.0, 1.0], 0.2, 4000, 1)
    res = apply_policy(f, TRUTH, FIX_COV, PolicyConfig(policy="reset"), np.random.default_rng(2))
    assert res.action == "reset"
    est = f.estimate()
    # Mean of 4000 draws of sigma 0.03 m: standard error 0.5 mm; allow 4 standard errors.
    assert np.abs(est.pose[:2] - TRUTH[:2]).max() < 4 * 0.03 / np.sqrt(4000)
    assert abs(est.pose[2] - TRUTH[2]) < 4 * 0.02 / np.sqrt(4000)
    assert np.sqrt(est.cov[0, 0]) == pytest.approx(0.03, rel=0.05)


def test_fuse_with_consistent_marker_moves_less_than_sigma():
    f = _filter(TRUTH, np.array([0.1, 0.1, 0.05]), 2000, 4)
    before = f.estimate()
    fix = TRUTH + [0.02, -0.01, 0.01]
    res = apply_policy(f, fix, FIX_COV, PolicyConfig(policy="fuse"), np.random.default_rng(5))
    assert res.action == "fuse" and res.mahalanobis2 < 1.0
    after = f.estimate()
    sigma = np.sqrt(np.diag(before.cov))
    assert np.all(np.abs(after.pose - before.pose) < sigma)
    # And it did something: the spread shrank towards the marker's (product of Gaussians).
    assert np.sqrt(after.cov[0, 0]) < 0.5 * sigma[0]
    assert np.linalg.norm(after.pose[:2] - fix[:2]) < np.linalg.norm(before.pose[:2] - fix[:2])


def test_fuse_alone_skips_when_the_likelihood_collapses():
    f = _filter(TRUTH + [5.0, 0.0, 0.0], 0.05, 500, 6)
    before = f.particles.copy()
    res = apply_policy(f, TRUTH, FIX_COV, PolicyConfig(policy="fuse"), np.random.default_rng(7))
    assert res.action == "skipped" and res.likelihood < 1e-4
    assert np.array_equal(f.particles, before)


def test_fuse_inject_recovers_from_5m_in_one_marker():
    f = _filter(TRUTH + [5.0, 0.0, 0.0], np.array([0.05, 0.05, 0.02]), 1000, 8)
    res = apply_policy(f, TRUTH, FIX_COV, PolicyConfig(policy="fuse+inject"), np.random.default_rng(9))
    assert res.action == "inject" and res.mahalanobis2 > 1000
    est = f.estimate()
    assert np.linalg.norm(est.pose[:2] - TRUTH[:2]) < 0.03
    assert np.all(np.linalg.norm(f.particles[:, :2] - TRUTH[:2], axis=1) < 0.5)  # no particle left behind


def test_fuse_inject_fuses_when_consistent():
    f = _filter(TRUTH, np.array([0.1, 0.1, 0.05]), 1000, 10)
    res = apply_policy(f, TRUTH, FIX_COV, PolicyConfig(policy="fuse+inject"), np.random.default_rng(11))
    assert res.action == "fuse"


def test_bad_fix_is_a_clear_error():
    f = _filter(TRUTH, 0.1, 100, 12)
    with pytest.raises(InputError, match="finite"):
        apply_policy(f, [np.nan, 0, 0], FIX_COV, PolicyConfig(), np.random.default_rng(0))


def test_consistency_flags_a_misplaced_marker():
    mon = ConsistencyMonitor(ConsistencyConfig(min_disagreements=3))
    est_cov = np.diag([0.05**2, 0.05**2, 0.02**2])
    rng = np.random.default_rng(13)
    for _ in range(5):
        pose = TRUTH + rng.normal(0, 0.02, 3) * [1, 1, 0.5]
        assert mon.check(1, pose, FIX_COV, TRUTH, est_cov) is True  # a good marker agrees
        assert mon.check(2, pose + [0.5, 0, 0], FIX_COV, TRUTH, est_cov) is False  # 0.5 m off
    assert mon.check(3, TRUTH + [2, 0, 0], FIX_COV, TRUTH, np.eye(3)) is None  # filter lost: no verdict
    assert set(mon.flagged) == {2}
    assert mon.flagged[2][0] == pytest.approx(0.5, abs=0.03)


@pytest.mark.parametrize("trigger", TRIGGERS)
@pytest.mark.parametrize("policy", ["reset", "fuse", "fuse+inject"])
def test_each_trigger_with_each_policy(trigger, policy):
    f = _filter(TRUTH + [0.3, 0.0, 0.0], np.array([0.1, 0.1, 0.05]), 1000, 14)
    corr = MarkerCorrector(
        CorrectorConfig(trigger=trigger, policy=PolicyConfig(policy=policy)), np.random.default_rng(15)
    )
    fix = MarkerFix(TRUTH, FIX_COV, (4,))
    if trigger == "start+waypoint":
        corr.on_navigation_start()
    first = corr.on_frame(f, fix)
    if trigger == "request":
        assert first.action == "none"  # nothing requested yet
        corr.request()
        assert corr.on_frame(f, None).action == "none"  # pending until a fix arrives
        first = corr.on_frame(f, fix)
    assert first.action in ("reset", "fuse", "inject")
    assert np.linalg.norm(f.estimate().pose[:2] - TRUTH[:2]) < 0.1
    second = corr.on_frame(f, fix)
    assert (second.action != "none") == (trigger == "always")
    if trigger == "start+waypoint":
        corr.on_waypoint()
        assert corr.on_frame(f, None).action == "none"
        assert corr.on_frame(f, fix).action == "none"  # waypoint request lapsed: no marker at the waypoint
        corr.on_waypoint()
        assert corr.on_frame(f, fix).action != "none"



FLOORS = np.array([0.02, 0.02, 0.01])  # PolicyConfig's min_std_xy, min_std_xy, min_std_yaw
BAD_COVS = {
    "rank-0": np.zeros((3, 3)),
    "rank-1": np.outer([1.0, 1.0, 0.0], [1.0, 1.0, 0.0]) * 0.01,  # all along x = y: singular
    "indefinite": np.array([[0.01, 0.02, 0.0], [0.02, 0.01, 0.0], [0.0, 0.0, 1e-3]]),  # eigenvalue −0.01
}


def _whitened_eigs(cov):
    return np.linalg.eigvalsh(cov / np.outer(FLOORS, FLOORS))


def test_floored_cov_floors_the_eigenvalues_in_the_floors_units():
    # a diagonal covariance: each variance raised to its squared floor, as the old diagonal rule
    np.testing.assert_allclose(floored_cov(np.diag([1e-6, 0.01, 1e-8]), 0.02, 0.01), np.diag([4e-4, 0.01, 1e-4]),
                               rtol=1e-12, atol=1e-18)
    # a PSD covariance already above the floors in every direction is unchanged
    big = np.array([[0.04, 0.01, 0.002], [0.01, 0.03, 0.0], [0.002, 0.0, 0.01]])
    np.testing.assert_allclose(floored_cov(big, 0.02, 0.01), big, rtol=1e-12, atol=1e-15)
    # a thin ellipse along x = y: the 0.001 m wide direction is raised to 0.02 m, the long one kept
    u, v = np.array([1.0, 1.0, 0.0]) / np.sqrt(2), np.array([1.0, -1.0, 0.0]) / np.sqrt(2)
    thin = np.outer(u, u) * 0.1**2 + np.outer(v, v) * 0.001**2
    thin[2, 2] = 0.05**2
    out = floored_cov(thin, 0.02, 0.01)
    assert np.sqrt(u @ out @ u) == pytest.approx(0.1, rel=1e-12)
    assert np.sqrt(v @ out @ v) == pytest.approx(0.02, rel=1e-12)
    # the diagonal rule would have left that direction 0.001 m wide: both axes' variances are already 0.005
    for cov in (*BAD_COVS.values(), thin, big):
        out = floored_cov(cov, 0.02, 0.01)
        np.testing.assert_array_equal(out, out.T)
        assert _whitened_eigs(out).min() >= 1.0 - 1e-9  # ⪰ F²: no direction sharper than the floors
        if np.linalg.eigvalsh(cov).min() >= 0:
            assert np.linalg.eigvalsh(out - cov).min() >= -1e-12  # ⪰ cov


@pytest.mark.parametrize("cov,match", [(np.triu(np.full((3, 3), 0.01)), "symmetric"),
                                       (np.diag([0.01, np.nan, 0.01]), "finite"), (np.eye(2), "3x3")])
def test_floored_cov_rejects_non_symmetric_or_non_finite(cov, match):
    with pytest.raises(InputError, match=match):
        floored_cov(cov, 0.02, 0.01)
    f = _filter(TRUTH, 0.1, 100, 16)
    with pytest.raises(InputError, match=match):
        apply_policy(f, TRUTH, cov, PolicyConfig(), np.random.default_rng(0))


@pytest.mark.parametrize("name", list(BAD_COVS))
@pytest.mark.parametrize("policy", ["reset", "fuse", "fuse+inject"])
def test_rank_deficient_or_indefinite_fix_covariance_is_floored_not_an_error(name, policy):
    f = _filter(TRUTH, np.array([0.05, 0.05, 0.02]), 1000, 17)
    res = apply_policy(f, TRUTH + [0.01, 0.0, 0.0], BAD_COVS[name], PolicyConfig(policy=policy),
                       np.random.default_rng(18))
    assert res.action in ("reset", "fuse") and np.isfinite(res.mahalanobis2) and 0 < res.likelihood <= 1
    est = f.estimate()
    assert np.isfinite(est.pose).all() and np.linalg.norm(est.pose[:2] - TRUTH[:2]) < 0.05


@pytest.mark.parametrize("name", list(BAD_COVS))
def test_screen_takes_rank_deficient_or_indefinite_marker_covariances(name):
    f = _filter(TRUTH, np.array([0.02, 0.02, 0.01]), 1000, 19)
    corr = MarkerCorrector(CorrectorConfig(), np.random.default_rng(20))
    det = Detection(4, np.zeros((4, 2)), 50.0, 100.0, 0.1)
    near = MarkerObservation(det, Marker(4, 1.0, 1.0, 2.5), True, "", base_in_map=TRUTH + [0.01, 0.0, 0.0],
                             cov=BAD_COVS[name])
    far = dataclasses.replace(near, base_in_map=TRUTH + [1.0, 0.0, 0.0])
    assert corr.screen(f, [near, far]) == [near, far]  # without a scan both are kept...
    assert corr.monitor.records[4].checks == 2 and corr.monitor.records[4].disagreements == 1  # ...the far one counted
