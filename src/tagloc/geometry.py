"""SE(2) and angle helpers over numpy arrays.

Poses are ``[x, y, yaw]`` in metres and radians. A name says its frames: ``base_in_map`` is
the pose of base_link in map, which is also the transform taking base_link points to map, so
``base_in_map = compose(odom_in_map, base_in_odom)``. Functions broadcast over leading axes.
"""

from __future__ import annotations

import numpy as np


def wrap_angle(a):
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def compose(a_in_b, c_in_a):
    """Return ``c_in_b = a_in_b ∘ c_in_a``; both ``(..., 3)``."""
    a_in_b = np.asarray(a_in_b, float)
    c_in_a = np.asarray(c_in_a, float)
    c, s = np.cos(a_in_b[..., 2]), np.sin(a_in_b[..., 2])
    x = a_in_b[..., 0] + c * c_in_a[..., 0] - s * c_in_a[..., 1]
    y = a_in_b[..., 1] + s * c_in_a[..., 0] + c * c_in_a[..., 1]
    return np.stack([x, y, wrap_angle(a_in_b[..., 2] + c_in_a[..., 2])], axis=-1)


def inverse(a_in_b):
    """Return ``b_in_a`` for ``a_in_b`` of shape ``(..., 3)``."""
    a_in_b = np.asarray(a_in_b, float)
    c, s = np.cos(a_in_b[..., 2]), np.sin(a_in_b[..., 2])
    x = -c * a_in_b[..., 0] - s * a_in_b[..., 1]
    y = s * a_in_b[..., 0] - c * a_in_b[..., 1]
    return np.stack([x, y, wrap_angle(-a_in_b[..., 2])], axis=-1)


def relative(a_in_w, b_in_w):
    """Return ``b_in_a = a_in_w⁻¹ ∘ b_in_w`` (the motion from a to b, in a's frame)."""
    return compose(inverse(a_in_w), b_in_w)


def transform_points(a_in_b, points_a):
    """Map points ``(..., 2)`` given in frame a to frame b with pose ``a_in_b`` (3,)."""
    a_in_b = np.asarray(a_in_b, float)
    points_a = np.asarray(points_a, float)
    c, s = np.cos(a_in_b[2]), np.sin(a_in_b[2])
    x = a_in_b[0] + c * points_a[..., 0] - s * points_a[..., 1]
    y = a_in_b[1] + s * points_a[..., 0] + c * points_a[..., 1]
    return np.stack([x, y], axis=-1)


def se2_matrix(pose):
    """Homogeneous 3×3 matrix of ``pose`` (3,)."""
    x, y, t = np.asarray(pose, float)
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def pose_from_matrix(m):
    """Inverse of :func:`se2_matrix`."""
    m = np.asarray(m, float)
    return np.array([m[0, 2], m[1, 2], np.arctan2(m[1, 0], m[0, 0])])
