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


# Alphas set apart, so that a term taken from the wrong alpha shows; a step of 1 m and 0.5 rad
# from yaw 0 along +x, so rot1 = 0 and rot2 = 0.5 (diff) and the bearing is 0 (omni).
APART = dict(a1=0.08, a2=0.01, a3=0.02, a4=0.005, a5=0.05)
T, R = 1.0, 0.5


def _diff_stds(corrected):
    a1, a2, a3, a4 = (APART[k] for k in ("a1", "a2", "a3", "a4"))
    s = (a2 * T**2, a3 * T**2 + a4 * R**2, a1 * R**2 + a2 * T**2)  # rot1 (rot1 = 0), trans, rot2
    return tuple(math.sqrt(v) for v in s) if corrected else s


def _omni_stds(corrected):
    a1, a2, a3, a4, a5 = (APART[k] for k in ("a1", "a2", "a3", "a4", "a5"))
    if corrected:  # amcl_odom.cpp ODOM_MODEL_OMNI_CORRECTED, nav2 omni_motion_model.cpp
        return math.sqrt(a3 * T**2 + a4 * R**2), math.sqrt(a1 * R**2 + a2 * T**2), math.sqrt(a4 * R**2 + a5 * T**2)
    return a3 * T**2 + a1 * R**2, a4 * R**2 + a2 * T**2, a1 * R**2 + a5 * T**2  # ODOM_MODEL_OMNI


@pytest.mark.parametrize("model", ["diff", "diff-corrected"])
def test_diff_models_with_alphas_set_apart(model):
    s_rot1, s_trans, s_rot2 = _diff_stds(model == "diff-corrected")
    moved = _move(np.zeros((N, 3)), np.zeros(3), np.array([T, 0.0, R]), model, _alphas(**APART), seed=21)
    trans = np.hypot(moved[:, 0], moved[:, 1])  # |trans_hat|; trans_hat < 0 is > 6 std away here
    rot1 = np.arctan2(moved[:, 1], moved[:, 0])
    assert np.std(trans) == pytest.approx(s_trans, rel=TOL)
    assert np.std(rot1) == pytest.approx(s_rot1, rel=TOL)
    assert np.std(wrap_angle(moved[:, 2] - rot1)) == pytest.approx(s_rot2, rel=TOL)


@pytest.mark.parametrize("model", ["omni", "omni-corrected"])
def test_omni_models_with_alphas_set_apart(model):
    s_trans, s_rot, s_strafe = _omni_stds(model == "omni-corrected")
    moved = _move(np.zeros((N, 3)), np.zeros(3), np.array([T, 0.0, R]), model, _alphas(**APART), seed=22)
    # bearing 0: x = T + trans noise, y = −strafe noise, yaw = R + rotation noise
    assert np.std(moved[:, 0]) == pytest.approx(s_trans, rel=TOL)
    assert np.std(moved[:, 1]) == pytest.approx(s_strafe, rel=TOL)
    assert np.std(wrap_angle(moved[:, 2] - R)) == pytest.approx(s_rot, rel=TOL)


def test_omni_corrected_pure_turn_probe_of_issue_9():
    """A pure 0.8 rad turn with only alpha1 = 0.2: yaw std √(0.2·0.8²) = 0.358 rad, no translation (ROS)."""
    moved = _move(np.zeros((N, 3)), np.zeros(3), np.array([0.0, 0.0, 0.8]), "omni-corrected", _alphas(a1=0.2),
                  seed=23)
    assert np.std(wrap_angle(moved[:, 2] - 0.8)) == pytest.approx(math.sqrt(0.2) * 0.8, rel=TOL)
    np.testing.assert_allclose(moved[:, :2], 0.0, atol=1e-12)
