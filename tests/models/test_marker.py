"""The marker sensor model: a wrapped Gaussian on SE(2), against hand-derived values."""

import numpy as np
import pytest

from tagloc.models.marker import gaussian_log_peak, mahalanobis2, marker_log_likelihood, pose_residuals


def test_likelihood_is_a_wrapped_gaussian():
    cov = np.diag([0.1**2, 0.2**2, 0.05**2])
    pose = np.array([1.0, 2.0, np.pi - 0.01])
    near_wrap = np.array([[1.0, 2.0, -np.pi + 0.04]])  # 0.05 rad away across the ±pi seam
    expected = -0.5 * 1.0 - 0.5 * np.log((2 * np.pi) ** 3 * 0.1**2 * 0.2**2 * 0.05**2)
    assert marker_log_likelihood(near_wrap, pose, cov)[0] == pytest.approx(expected, abs=1e-9)
    assert mahalanobis2(near_wrap[0], np.zeros((3, 3)), pose, cov) == pytest.approx(1.0, abs=1e-9)


def test_correlated_likelihood_and_summed_covariances():
    cov = np.array([[0.04, 0.03, 0.0], [0.03, 0.09, 0.0], [0.0, 0.0, 0.01]])
    pose = np.array([0.0, 0.0, 0.0])
    x = np.array([[0.1, -0.2, 0.05]])
    d = x[0]
    expected = -0.5 * d @ np.linalg.solve(cov, d) - 0.5 * np.log(np.linalg.det(2 * np.pi * cov))
    assert marker_log_likelihood(x, pose, cov)[0] == pytest.approx(expected, abs=1e-12)
    assert gaussian_log_peak(cov) == pytest.approx(-0.5 * np.log((2 * np.pi) ** 3 * (0.04 * 0.09 - 0.03**2) * 0.01))
    # the distance uses the sum of the two covariances: each half of cov gives the full one's distance / 2
    assert mahalanobis2(x[0], cov / 2, pose, cov / 2) == pytest.approx(d @ np.linalg.solve(cov, d), rel=1e-12)


def test_residuals_wrap_the_yaw():
    r = pose_residuals(np.array([[1.0, 1.0, -3.1], [0.0, 0.0, 3.1]]), np.array([0.5, 2.0, 3.1]))
    np.testing.assert_allclose(r, [[0.5, -1.0, 2 * np.pi - 6.2], [-0.5, -2.0, 0.0]], atol=1e-12)
