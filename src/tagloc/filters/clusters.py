"""Pose estimate as in ROS amcl: the heaviest cluster of connected pose bins.

``pf_cluster_stats`` (``pf.c``) groups the occupied 0.5 m / 10° bins of the kd-tree into
clusters of bins that touch (including diagonally: 26 neighbours); the node then publishes
the weighted mean of the heaviest cluster. We do the same with the bin hash table of
:mod:`tagloc.filters.kld`, yaw bins being cyclic.

The mean yaw is the circular mean ``atan2(Σw sin θ, Σw cos θ)``. The covariance is the
weighted covariance of (x, y, wrap(θ − mean)) within the cluster, with its cross terms; ROS
sets the x–θ and y–θ terms to 0 and uses ``−2 ln R`` (R = mean resultant length) for θ–θ,
which agrees to first order for concentrated clusters.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from tagloc.filters.kld import N_YAW_BINS, bin_key, bin_of, find_or_insert, lookup


@numba.njit(cache=True, nogil=True)
def cluster_stats(particles, weights, n, keys, stamps, values, gen, pbin, bins, label, stack, out_pose, out_cov):
    """Mean and covariance of the heaviest cluster of ``particles[:n]``.

    Scratch arrays (length ≥ n): ``pbin`` (int64), ``bins`` (n, 3) int64, ``label``
    (int64), ``stack`` (int64). Writes ``out_pose`` (3,) and ``out_cov`` (3, 3).

    Returns
    -------
    (weight of the heaviest cluster, number of clusters)
    """
    k = 0
    for i in range(n):
        kx, ky, kt = bin_of(particles[i, 0], particles[i, 1], particles[i, 2])
        b, new = find_or_insert(keys, stamps, values, gen, bin_key(kx, ky, kt), k)
        if new:
            bins[k, 0] = kx
            bins[k, 1] = ky
            bins[k, 2] = kt
            label[k] = -1
            k += 1
        pbin[i] = b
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
    for i in range(n):
        cw[label[pbin[i]]] += weights[i]
    best = 0
    for c in range(n_clusters):
        if cw[c] > cw[best]:
            best = c
    sw = sx = sy = sc = ss = 0.0
    for i in range(n):
        if label[pbin[i]] == best:
            w = weights[i]
            sw += w
            sx += w * particles[i, 0]
            sy += w * particles[i, 1]
            sc += w * math.cos(particles[i, 2])
            ss += w * math.sin(particles[i, 2])
    mx, my, mt = sx / sw, sy / sw, math.atan2(ss, sc)
    out_pose[0], out_pose[1], out_pose[2] = mx, my, mt
    out_cov[:, :] = 0.0
    for i in range(n):
        if label[pbin[i]] == best:
            w = weights[i] / sw
            e0 = particles[i, 0] - mx
            e1 = particles[i, 1] - my
            e2 = particles[i, 2] - mt
            e2 -= 2.0 * math.pi * math.floor((e2 + math.pi) / (2.0 * math.pi))
            out_cov[0, 0] += w * e0 * e0
            out_cov[0, 1] += w * e0 * e1
            out_cov[0, 2] += w * e0 * e2
            out_cov[1, 1] += w * e1 * e1
            out_cov[1, 2] += w * e1 * e2
            out_cov[2, 2] += w * e2 * e2
    out_cov[1, 0] = out_cov[0, 1]
    out_cov[2, 0] = out_cov[0, 2]
    out_cov[2, 1] = out_cov[1, 2]
    return cw[best], n_clusters
