"""SE(2) and SE(3) helpers over numpy arrays: planar poses, angle wrapping, 4×4 transforms, roll-pitch-yaw.

Planar poses are ``[x, y, yaw]`` in metres and radians; the SE(2) functions broadcast over leading
axes. Poses in space are 4×4 homogeneous transforms. A name says its frames: ``base_in_map`` is
the pose of base_link in map, which is also the transform taking base_link points to map, so
``base_in_map = compose(odom_in_map, base_in_odom)`` in the plane and ``c_in_b = a_in_b @ c_in_a``
in space. Angles follow REP-103: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (fixed axes x, y, z, the
order of ROS ``tf`` ``quaternionFromRPY``).
"""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(a):
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def compose(a_in_b, c_in_a):
    """Return ``c_in_b = a_in_b ∘ c_in_a``; both ``(..., 3)``."""
    a_in_b = np.asarray(a_in_b, float)
    c_in_a = np.asarray(c_in_a, float)
    if a_in_b.shape == c_in_a.shape == (3,):  # one pose: plain floats are ~10x faster, with the same result
        ax, ay, at = a_in_b.tolist()
        cx, cy, ct = c_in_a.tolist()
        c, s = math.cos(at), math.sin(at)
        return np.array([ax + c * cx - s * cy, ay + s * cx + c * cy, (at + ct + math.pi) % (2.0 * math.pi) - math.pi])
    c, s = np.cos(a_in_b[..., 2]), np.sin(a_in_b[..., 2])
    x = a_in_b[..., 0] + c * c_in_a[..., 0] - s * c_in_a[..., 1]
    y = a_in_b[..., 1] + s * c_in_a[..., 0] + c * c_in_a[..., 1]
    return np.stack([x, y, wrap_angle(a_in_b[..., 2] + c_in_a[..., 2])], axis=-1)


def inverse(a_in_b):
    """Return ``b_in_a`` for ``a_in_b`` of shape ``(..., 3)``."""
    a_in_b = np.asarray(a_in_b, float)
    if a_in_b.shape == (3,):
        ax, ay, at = a_in_b.tolist()
        c, s = math.cos(at), math.sin(at)
        return np.array([-c * ax - s * ay, s * ax - c * ay, (-at + math.pi) % (2.0 * math.pi) - math.pi])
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


def rot_x(a: float) -> np.ndarray:
    """Rotation matrix (3, 3) about x by ``a`` [rad]."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """Rotation matrix (3, 3) about y by ``a`` [rad]."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """Rotation matrix (3, 3) about z by ``a`` [rad]."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def matrix_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``Rz(yaw) @ Ry(pitch) @ Rx(roll)``, shape (3, 3)."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def rpy_from_matrix(r) -> np.ndarray:
    """Inverse of :func:`matrix_from_rpy`: ``[roll, pitch, yaw]`` [rad], pitch in [-pi/2, pi/2]."""
    r = np.asarray(r, float)
    pitch = np.arctan2(-r[2, 0], np.hypot(r[0, 0], r[1, 0]))
    if np.hypot(r[0, 0], r[1, 0]) < 1e-9:
        return np.array([np.arctan2(-r[1, 2], r[1, 1]), pitch, 0.0])
    return np.array([np.arctan2(r[2, 1], r[2, 2]), pitch, np.arctan2(r[1, 0], r[0, 0])])


def transform(rotation, translation) -> np.ndarray:
    """Homogeneous 4×4 transform from a rotation (3, 3) and a translation (3,) [m]."""
    t = np.eye(4)
    t[:3, :3] = rotation
    t[:3, 3] = translation
    return t


def transform_from_xyzrpy(x: float, y: float, z: float, roll: float, pitch: float, yaw: float) -> np.ndarray:
    """4×4 transform of a pose given as position [m] and roll-pitch-yaw [rad]."""
    return transform(matrix_from_rpy(roll, pitch, yaw), (x, y, z))


def xyzrpy_from_transform(t) -> np.ndarray:
    """``[x, y, z, roll, pitch, yaw]`` of a 4×4 transform."""
    t = np.asarray(t, float)
    return np.concatenate([t[:3, 3], rpy_from_matrix(t[:3, :3])])


def invert(t) -> np.ndarray:
    """Inverse of a rigid 4×4 transform (``b_in_a`` from ``a_in_b``)."""
    t = np.asarray(t, float)
    out = np.eye(4)
    out[:3, :3] = t[:3, :3].T
    out[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return out


def transform_from_rvec(rvec, tvec) -> np.ndarray:
    """4×4 transform from an OpenCV rotation vector (Rodrigues, 3,) and translation (3,)."""
    return transform(rotation_from_rvec(rvec), np.ravel(tvec))


def rotation_from_rvec(rvec) -> np.ndarray:
    """Rotation matrix (3, 3) of a rotation vector (axis × angle [rad]), Rodrigues' formula."""
    w = np.ravel(np.asarray(rvec, float))
    angle = np.linalg.norm(w)
    if angle < 1e-15:
        return np.eye(3)
    k = w / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * kx + (1.0 - np.cos(angle)) * (kx @ kx)


def rvec_from_rotation(r) -> np.ndarray:
    """Rotation vector (3,) of a rotation matrix (3, 3); angle in [0, pi]."""
    r = np.asarray(r, float)
    cos_a = np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos_a)
    if angle < 1e-12:
        return np.zeros(3)
    if np.pi - angle < 1e-6:
        # Near pi the skew part vanishes: take the axis from the symmetric part.
        b = (r + np.eye(3)) / 2.0
        axis = b[:, int(np.argmax(np.diag(b)))]
        return axis / np.linalg.norm(axis) * angle
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / (2.0 * np.sin(angle))
    return axis * angle


def rotation_angle(r) -> float:
    """Angle [rad] of a rotation matrix, in [0, pi]."""
    return float(np.arccos(np.clip((np.trace(np.asarray(r, float)) - 1.0) / 2.0, -1.0, 1.0)))


def se2_from_transform(t) -> np.ndarray:
    """Project a 4×4 transform to SE(2): ``[x, y, yaw]``, yaw = heading of the frame's x axis.

    The heading is taken from the rotated x axis projected on the xy plane, which is exact for a
    rotation about z and the usual floor projection for a small roll/pitch.
    """
    t = np.asarray(t, float)
    return np.array([t[0, 3], t[1, 3], np.arctan2(t[1, 0], t[0, 0])])


def transform_from_se2(pose, z: float = 0.0) -> np.ndarray:
    """4×4 transform of a planar pose ``[x, y, yaw]`` at height ``z`` [m]."""
    x, y, yaw = np.asarray(pose, float)
    return transform(rot_z(yaw), (x, y, z))


def rotation_from_quaternion(x: float, y: float, z: float, w: float) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion in ROS order ``(x, y, z, w)``; normalized first.

    Raises ValueError for a zero or non-finite quaternion.
    """
    q = np.array([x, y, z, w], float)
    n = np.linalg.norm(q)
    if not np.isfinite(n) or n < 1e-12:
        raise ValueError(f"quaternion {q.tolist()} is zero or not finite")
    x, y, z, w = q / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def quaternion_from_rotation(r) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)`` with ``w >= 0`` of a rotation matrix (3, 3) (Shepperd's method)."""
    r = np.asarray(r, float)
    tr = np.trace(r)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        q = [0.0, 0.0, 0.0, (r[k, j] - r[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (r[j, i] + r[i, j]) / s
        q[k] = (r[k, i] + r[i, k]) / s
    q = np.array(q)
    return q if q[3] >= 0 else -q
