"""Pose estimate as in ROS amcl: the heaviest cluster's mean, the whole set's covariance.

``pf_cluster_stats`` (``pf.c``) groups the occupied 0.5 m / 10° bins of the kd-tree into
clusters of bins that touch (including diagonally: 26 neighbours); the node
(``amcl_node.cpp``, ``laserReceived``) then publishes the weighted mean of the heaviest
cluster with the covariance of the *whole* particle set (``set->cov``: "Report the overall
filter covariance, rather than the covariance for the highest-weight cluster"); Nav2 does
the same. We do the same with the bin hash table of :mod:`tagloc.filters.kld`, yaw bins
being cyclic, and also return the heaviest cluster's own covariance.

Mean yaws are circular means ``atan2(Σw sin θ, Σw cos θ)``. A covariance is the weighted
covariance of (x, y, wrap(θ − mean)) about that set's (or cluster's) own mean, with its
cross terms; ROS sets the x–θ and y–θ terms to 0 and uses ``−2 ln R`` (R = mean resultant
length) for θ–θ, which agrees to first order for concentrated sets.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from tagloc.filters.kld import BIN_YAW, N_YAW_BINS, bin_key, bin_of, find_or_insert, lookup


@numba.njit(cache=True, inline="always")
def _cos_sin_small(d):
    """cos and sin of |d| <= 5° by their Taylor series (errors below 2e-13)."""
    d2 = d * d
    c = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0))
    s = d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0)))
    return c, s


@numba.njit(cache=True, inline="always")
def _add_outer(cov, w, e0, e1, e2):
    """``cov += w · e eᵀ`` on the upper triangle, for e = (e0, e1, e2) with e2 wrapped to [−π, π)."""
    if e2 >= math.pi:
        e2 -= 2.0 * math.pi
    elif e2 < -math.pi:
        e2 += 2.0 * math.pi
    cov[0, 0] += w * e0 * e0
    cov[0, 1] += w * e0 * e1
    cov[0, 2] += w * e0 * e2
    cov[1, 1] += w * e1 * e1
    cov[1, 2] += w * e1 * e2
    cov[2, 2] += w * e2 * e2


@numba.njit(cache=True, inline="always")
def _symmetrize(cov):
    cov[1, 0] = cov[0, 1]
    cov[2, 0] = cov[0, 2]
    cov[2, 1] = cov[1, 2]


@numba.njit(cache=True, nogil=True)
def cluster_stats(particles, weights, n, keys, stamps, values, gen, pbin, bins, label, stack, bsum, out_pose,
                  out_cov, out_set_cov):
    """Mean and covariance of the heaviest cluster of ``particles[:n]``, and the covariance of all of them.

    Scratch arrays (length ≥ n): ``pbin`` (int64), ``bins`` (n, 3) int64, ``label``
    (int64), ``stack`` (int64), ``bsum`` (n, 5) float64. Writes ``out_pose`` (3,) and
    ``out_cov`` (3, 3) of the heaviest cluster and ``out_set_cov`` (3, 3) of the whole set
    (about the set's own weighted mean).

    Per bin it sums w, w·x, w·y and w·(cos, sin) of the yaw offset from the bin's centre
    (a short series: no trigonometry per particle), then rotates the bin sums by the centre.

    Returns
    -------
    (weight of the heaviest cluster, number of clusters)
    """
    k = 0
    last_key = -1
    b = -1
    for i in range(n):
        kx, ky, kt = bin_of(particles[i, 0], particles[i, 1], particles[i, 2])
        key = bin_key(kx, ky, kt)
        if key != last_key:
            b, new = find_or_insert(keys, stamps, values, gen, key, k)
            if new:
                bins[k, 0] = kx
                bins[k, 1] = ky
                bins[k, 2] = kt
                label[k] = -1
                bsum[k, :] = 0.0
                k += 1
            last_key = key
        pbin[i] = b
        w = weights[i]
        c, s = _cos_sin_small(particles[i, 2] + math.pi - (kt + 0.5) * BIN_YAW)
        bsum[b, 0] += w
        bsum[b, 1] += w * particles[i, 0]
        bsum[b, 2] += w * particles[i, 1]
        bsum[b, 3] += w * c
        bsum[b, 4] += w * s
    n_clusters = 0
    for b0 in range(k):
        if label[b0] >= 0:
            continue
        label[b0] = n_clusters
        top = 0
        stack[top] = b0
        top += 1
        while top > 0:
            top -= 1
            q = stack[top]
            for ddx in range(-1, 2):
                for ddy in range(-1, 2):
                    for ddt in range(-1, 2):
                        kt = (bins[q, 2] + ddt) % N_YAW_BINS
                        nb = lookup(keys, stamps, values, gen, bin_key(bins[q, 0] + ddx, bins[q, 1] + ddy, kt))
                        if nb >= 0 and label[nb] < 0:
                            label[nb] = n_clusters
                            stack[top] = nb
                            top += 1
        n_clusters += 1
    cw = np.zeros(n_clusters)
    for q in range(k):
        cw[label[q]] += bsum[q, 0]
    best = 0
    for c in range(n_clusters):
        if cw[c] > cw[best]:
            best = c
    sw = sx = sy = sc = ss = 0.0  # the heaviest cluster
    tw = tx = ty = tc = ts = 0.0  # the whole set
    for q in range(k):
        centre = (bins[q, 2] + 0.5) * BIN_YAW - math.pi
        cc, cs = math.cos(centre), math.sin(centre)
        qc = cc * bsum[q, 3] - cs * bsum[q, 4]
        qs = cs * bsum[q, 3] + cc * bsum[q, 4]
        tw += bsum[q, 0]
        tx += bsum[q, 1]
        ty += bsum[q, 2]
        tc += qc
        ts += qs
        if label[q] == best:
            sw += bsum[q, 0]
            sx += bsum[q, 1]
            sy += bsum[q, 2]
            sc += qc
            ss += qs
    mx, my, mt = sx / sw, sy / sw, math.atan2(ss, sc)
    ax, ay, at = tx / tw, ty / tw, math.atan2(ts, tc)
    out_pose[0], out_pose[1], out_pose[2] = mx, my, mt
    out_cov[:, :] = 0.0
    out_set_cov[:, :] = 0.0
    for i in range(n):
        x, y, th = particles[i, 0], particles[i, 1], particles[i, 2]
        _add_outer(out_set_cov, weights[i] / tw, x - ax, y - ay, th - at)
        if label[pbin[i]] == best:
            _add_outer(out_cov, weights[i] / sw, x - mx, y - my, th - mt)
    _symmetrize(out_cov)
    _symmetrize(out_set_cov)
    return cw[best], n_clusters


@numba.njit(cache=True, nogil=True)
def all_near_mean(particles, weights, n, dist):
    """True when every particle's x and y are within ``dist`` of the weighted mean."""
    mx = my = sw = 0.0
    for i in range(n):
        mx += weights[i] * particles[i, 0]
        my += weights[i] * particles[i, 1]
        sw += weights[i]
    mx /= sw
    my /= sw
    for i in range(n):
        if abs(particles[i, 0] - mx) > dist or abs(particles[i, 1] - my) > dist:
            return False
    return True
