"""Correction policies, consistency check and triggers on a real Amcl holding a known particle set."""

import numpy as np
import pytest

from tagloc.correction.consistency import ConsistencyConfig, ConsistencyMonitor
from tagloc.correction.policies import (
    PolicyConfig,
    apply_policy,
    mahalanobis2,
    marker_log_likelihood,
)
from tagloc.correction.triggers import TRIGGERS, CorrectorConfig, MarkerCorrector
from tagloc.errors import InputError
from tagloc.markers.localize import MarkerFix
from tests.correction.particles import particle_filter

TRUTH = np.array([3.0, 1.0, 0.5])
FIX_COV = np.diag([0.03**2, 0.03**2, 0.02**2])


def _filter(center, std, n, seed):
    rng = np.random.default_rng(seed)
    return particle_filter(center + rng.standard_normal((n, 3)) * std, rng=rng)


def test_likelihood_is_a_wrapped_gaussian():
    cov = np.diag([0.1**2, 0.2**2, 0.05**2])
    pose = np.array([1.0, 2.0, np.pi - 0.01])
    near_wrap = np.array([[1.0, 2.0, -np.pi + 0.04]])  # 0.05 rad away across the ±pi seam
    expected = -0.5 * 1.0 - 0.5 * np.log((2 * np.pi) ** 3 * 0.1**2 * 0.2**2 * 0.05**2)
    assert marker_log_likelihood(near_wrap, pose, cov)[0] == pytest.approx(expected, abs=1e-9)
    assert mahalanobis2(near_wrap[0], np.zeros((3, 3)), pose, cov) == pytest.approx(1.0, abs=1e-9)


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

