"""Odometry motion models of ROS amcl (``amcl_odom.cpp``), sampled in place with numba.

Probabilistic Robotics, Table 5.6 (sample_motion_model_odometry), in the four variants of
ROS amcl's ``odom_model_type``:

* ``diff``: the ROS 1 default. Each noise term is drawn with a *standard deviation* equal to
  the weighted sum of squares (``alpha1·rot1² + alpha2·trans²``, …), which is what ROS does
  (a known unit slip, kept for compatibility).
* ``diff-corrected``: the same with the square root taken, i.e. the book's variances.
* ``omni``: translation along the odometry bearing plus a strafe term. Standard deviations
  (again sums of squares, as ROS) ``alpha3·t² + alpha1·r²`` (translation), ``alpha4·r² +
  alpha2·t²`` (rotation) and ``alpha1·r² + alpha5·t²`` (strafe), t the translation and r the
  rotation of the step.
* ``omni-corrected``: ``√(alpha3·t² + alpha4·r²)``, ``√(alpha1·r² + alpha2·t²)`` and
  ``√(alpha4·r² + alpha5·t²)``: ROS 1 (``ODOM_MODEL_OMNI_CORRECTED``) and Nav2
  (``omni_motion_model.cpp``) also swap the alphas into the roles they have in the diff
  models (alpha1 rotation from rotation, alpha4 translation from rotation), not only the root.

The odometry delta is taken as ROS takes it: the difference of two ``base_in_odom`` poses in
the odom frame (``dx, dy, angle_diff(yaw1, yaw0)``), not the motion in the robot frame.
"""

from __future__ import annotations

import math

import numba
import numpy as np

ODOM_MODELS = ("diff", "omni", "diff-corrected", "omni-corrected")


@numba.njit(cache=True, inline="always")
def _wrap(a):
    """``a`` wrapped to [-pi, pi); the common in-range case costs one comparison."""
    if -math.pi <= a < math.pi:
        return a
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


@numba.njit(cache=True, inline="always")
def _angle_diff(a, b):
    """``a - b`` wrapped to [-pi, pi) (ROS ``angle_diff``, up to the sign convention at ±pi)."""
    return _wrap(a - b)


@numba.njit(cache=True, nogil=True, fastmath={"nsz", "arcp", "contract", "afn", "reassoc"})
def sample_motion(particles, n, delta, old_yaw, model, alphas, rng):
    """Move ``particles[:n]`` in place by one sampled odometry step.

    Parameters
    ----------
    particles : ndarray, shape (M, 3), float64
        base_link in map; x, y [m], yaw [rad]. Rows ``n:`` are untouched. Yaw is wrapped to
        [-pi, pi) afterwards.
    n : int
        Number of live particles.
    delta : ndarray, shape (3,)
        Odometry delta in the odom frame: (dx [m], dy [m], dyaw [rad]).
    old_yaw : float
        Yaw [rad] of the previous ``base_in_odom`` pose.
    model : int
        Index into :data:`ODOM_MODELS`.
    alphas : ndarray, shape (5,)
        ``odom_alpha1`` … ``odom_alpha5``.
    rng : numpy.random.Generator
    """
    a1, a2, a3, a4, a5 = alphas[0], alphas[1], alphas[2], alphas[3], alphas[4]
    dx, dy, dth = delta[0], delta[1], delta[2]
    trans = math.sqrt(dx * dx + dy * dy)
    corrected = model >= 2
    if model == 0 or model == 2:
        if trans < 0.01:
            rot1 = 0.0
        else:
            rot1 = _angle_diff(math.atan2(dy, dx), old_yaw)
        rot2 = _angle_diff(dth, rot1)
        r1n = min(abs(_angle_diff(rot1, 0.0)), abs(_angle_diff(rot1, math.pi)))
        r2n = min(abs(_angle_diff(rot2, 0.0)), abs(_angle_diff(rot2, math.pi)))
        s_rot1 = a1 * r1n * r1n + a2 * trans * trans
        s_trans = a3 * trans * trans + a4 * r1n * r1n + a4 * r2n * r2n
        s_rot2 = a1 * r2n * r2n + a2 * trans * trans
        if corrected:
            s_rot1, s_trans, s_rot2 = math.sqrt(s_rot1), math.sqrt(s_trans), math.sqrt(s_rot2)
        for i in range(n):
            rot1_hat = _angle_diff(rot1, s_rot1 * rng.standard_normal())
            trans_hat = trans - s_trans * rng.standard_normal()
            rot2_hat = _angle_diff(rot2, s_rot2 * rng.standard_normal())
            th = particles[i, 2]
            particles[i, 0] += trans_hat * math.cos(th + rot1_hat)
            particles[i, 1] += trans_hat * math.sin(th + rot1_hat)
            particles[i, 2] = _wrap(th + rot1_hat + rot2_hat)
    else:
        if corrected:
            s_trans = math.sqrt(a3 * trans * trans + a4 * dth * dth)
            s_rot = math.sqrt(a1 * dth * dth + a2 * trans * trans)
            s_strafe = math.sqrt(a4 * dth * dth + a5 * trans * trans)
        else:
            s_trans = a3 * trans * trans + a1 * dth * dth
            s_rot = a4 * dth * dth + a2 * trans * trans
            s_strafe = a1 * dth * dth + a5 * trans * trans
        bearing0 = _angle_diff(math.atan2(dy, dx), old_yaw)
        for i in range(n):
            th = particles[i, 2]
            bearing = bearing0 + th
            cb = math.cos(bearing)
            sb = math.sin(bearing)
            trans_hat = trans + s_trans * rng.standard_normal()
            rot_hat = dth + s_rot * rng.standard_normal()
            strafe_hat = s_strafe * rng.standard_normal()
            particles[i, 0] += trans_hat * cb + strafe_hat * sb
            particles[i, 1] += trans_hat * sb - strafe_hat * cb
            particles[i, 2] = _wrap(th + rot_hat)


def odom_delta(odom_prev, odom_now) -> np.ndarray:
    """ROS amcl's odometry delta between two ``base_in_odom`` poses (3,): (dx, dy, angle_diff)."""
    d = np.asarray(odom_now, float) - np.asarray(odom_prev, float)
    d[2] = (d[2] + math.pi) % (2.0 * math.pi) - math.pi
    return d
