"""The marker sensor model: a marker fix is a Gaussian on SE(2) (x, y and wrapped yaw).

A fix ``z = N(pose, cov)`` (base_link in map, from :mod:`tagloc.markers.localize`) scores a
particle ``x`` by ``p(z | x) = N(wrap(x − pose); 0, cov)``, the yaw difference wrapped to
[−π, π). The correction policies (:mod:`tagloc.correction.policies`) weigh particles with it
and the consistency check (:mod:`tagloc.correction.consistency`) compares fixes with the
filter through :func:`mahalanobis2`. ``cov`` must be positive definite (the policies floor it
first, :func:`tagloc.correction.policies.floored_cov`).
"""

from __future__ import annotations

import math

import numpy as np

from tagloc.geometry import wrap_angle


def pose_residuals(particles, pose) -> np.ndarray:
    """``particles − pose`` (N, 3) [m, m, rad] for ``particles`` (N, 3) and ``pose`` (3,), yaw wrapped to [−π, π)."""
    d = np.asarray(particles, float) - np.asarray(pose, float)
    d[:, 2] = wrap_angle(d[:, 2])
    return d


def gaussian_log_peak(cov) -> float:
    """``log N(0; 0, cov) = −½ log det(2π cov)`` of a positive definite ``cov`` (3, 3)."""
    return -0.5 * math.log(np.linalg.det(2.0 * math.pi * np.asarray(cov, float)))


def marker_log_likelihood(particles, pose, cov) -> np.ndarray:
    """``log p(z | x_i)`` (N,) of a marker fix ``N(pose, cov)`` for each of ``particles`` (N, 3).

    Parameters
    ----------
    particles : array_like, shape (N, 3)
        base_link in map: x, y [m], yaw [rad].
    pose : array_like, shape (3,)
        The fix, base_link in map.
    cov : array_like, shape (3, 3)
        Its positive definite covariance [m², m·rad, rad²].
    """
    d = pose_residuals(particles, pose)
    maha = np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov), d)
    return -0.5 * maha + gaussian_log_peak(cov)


def mahalanobis2(estimate_pose, estimate_cov, pose, cov) -> float:
    """Squared Mahalanobis distance between two SE(2) Gaussians (covariances summed), yaw wrapped.

    ``estimate_pose``, ``pose`` (3,) base_link in map; ``estimate_cov``, ``cov`` (3, 3) whose
    sum is positive definite.
    """
    d = pose_residuals(np.asarray(estimate_pose, float)[None, :], pose)[0]
    s = np.asarray(estimate_cov, float) + np.asarray(cov, float)
    return float(d @ np.linalg.solve(s, d))
