import numpy as np

from tagloc.geometry import compose, inverse, pose_from_matrix, relative, se2_matrix, wrap_angle


def test_compose_hand_case():
    a = np.array([1.0, 2.0, np.pi / 2])
    b = np.array([1.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(compose(a, b), [1.0, 3.0, -np.pi], atol=1e-12)


def test_inverse_and_relative_agree_with_matrices():
    rng = np.random.default_rng(8380)
    for _ in range(50):
        a = rng.uniform(-5, 5, 3)
        b = rng.uniform(-5, 5, 3)
        m = np.linalg.inv(se2_matrix(a)) @ se2_matrix(b)
        expected = pose_from_matrix(m)
        got = relative(a, b)
        np.testing.assert_allclose(got[:2], expected[:2], atol=1e-12)
        assert abs(wrap_angle(got[2] - expected[2])) < 1e-12
        np.testing.assert_allclose(compose(a, inverse(a)), [0, 0, 0], atol=1e-12)


def test_wrap_angle_range():
    a = wrap_angle(np.linspace(-20, 20, 1001))
    assert a.min() >= -np.pi and a.max() < np.pi
