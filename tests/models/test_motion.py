"""Motion models: exact without noise, and the noise std of each alpha as its formula."""

import math

import numpy as np
import pytest

from tagloc.geometry import compose, relative, wrap_angle
from tagloc.models.motion import ODOM_MODELS, odom_delta, sample_motion


def _move(particles, prev, now, model, alphas, seed=0):
    p = np.array(particles, dtype=np.float64)
    sample_motion(p, p.shape[0], odom_delta(prev, now), float(prev[2]), ODOM_MODELS.index(model),
                  np.asarray(alphas, float), np.random.default_rng(seed))
    return p


@pytest.mark.parametrize("model", ODOM_MODELS)
@pytest.mark.parametrize("now", [(0.3, 0.1, 0.2), (-0.25, 0.05, -0.4), (0.05, -0.2, 3.0)])
def test_zero_noise_reproduces_the_odometry_motion(model, now):
    rng = np.random.default_rng(3)
    prev = np.array([1.0, -2.0, 0.7])
    now = compose(prev, np.array(now))
    particles = np.column_stack([rng.uniform(-5, 5, 50), rng.uniform(-5, 5, 50), rng.uniform(-3, 3, 50)])
    moved = _move(particles, prev, now, model, np.zeros(5))
    expected = compose(particles, relative(prev, now))
    np.testing.assert_allclose(moved[:, :2], expected[:, :2], atol=1e-12)
    np.testing.assert_allclose(wrap_angle(moved[:, 2] - expected[:, 2]), 0.0, atol=1e-12)


N = 40000
TOL = 5.0 / math.sqrt(2 * N)  # 5 standard errors of a sample std, relative


def _alphas(**kw):
    a = np.zeros(5)
    for k, v in kw.items():
        a[int(k[-1]) - 1] = v
    return a


@pytest.mark.parametrize("model,expected", [("diff-corrected", math.sqrt(0.3) * 0.5), ("diff", 0.3 * 0.5**2),
                                            ("omni-corrected", math.sqrt(0.3) * 0.5), ("omni", 0.3 * 0.5**2)])
def test_alpha3_sets_the_translation_std(model, expected):
    moved = _move(np.zeros((N, 3)), np.zeros(3), np.array([0.5, 0.0, 0.0]), model, _alphas(a3=0.3), seed=11)
    assert np.std(moved[:, 0]) == pytest.approx(expected, rel=TOL)
    assert np.mean(moved[:, 0]) == pytest.approx(0.5, abs=5 * expected / math.sqrt(N))


@pytest.mark.parametrize("model,expected", [("diff-corrected", math.sqrt(0.2) * 0.8), ("diff", 0.2 * 0.8**2)])
def test_alpha1_sets_the_rotation_std_in_place(model, expected):
    moved = _move(np.zeros((N, 3)), np.zeros(3), np.array([0.0, 0.0, 0.8]), model, _alphas(a1=0.2), seed=12)
    assert np.std(wrap_angle(moved[:, 2] - 0.8)) == pytest.approx(expected, rel=TOL)
    np.testing.assert_allclose(moved[:, :2], 0.0, atol=1e-12)


def test_alpha5_sets_the_strafe_std_of_omni():
    expected = math.sqrt(0.1) * 0.4
    moved = _move(np.zeros((N, 3)), np.zeros(3), np.array([0.4, 0.0, 0.0]), "omni-corrected", _alphas(a5=0.1), seed=13)
    assert np.std(moved[:, 1]) == pytest.approx(expected, rel=TOL)
    np.testing.assert_allclose(moved[:, 0], 0.4, atol=1e-12)


def test_rows_beyond_n_are_untouched_and_yaw_is_wrapped():
    p = np.tile([0.0, 0.0, 3.1], (4, 1))
    sample_motion(p, 2, np.array([0.0, 0.0, 0.2]), 0.0, 0, np.zeros(5), np.random.default_rng(0))
    assert p[0, 2] == pytest.approx(3.3 - 2 * math.pi)
    assert p[3, 2] == 3.1
