"""Low-variance (systematic) resampling, with KLD-sampling and random-pose injection.

Probabilistic Robotics, Table 4.4. ROS amcl draws i.i.d. (multinomial) samples because, as
``pf.c`` notes, the low-variance sampler is hard to combine with KLD's unknown sample count.
We combine them: a systematic sample of ``max_particles`` indices is drawn first, and KLD
then takes samples from it in a uniformly random order (an incremental Fisher–Yates shuffle)
until ROS's stopping rule ``count > limit(bins)`` holds. Any prefix of a random permutation
of a systematic sample is a simple random sample of it, so each particle's expected count is
still ``n·w``, with far less variance than multinomial draws. With ``min_particles ==
max_particles`` no shuffle or binning is needed.

Random injection follows ``pf_update_resample``: each new sample is, with probability
``w_diff = max(0, 1 − w_fast/w_slow)``, a pose drawn uniformly from the free cells instead.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from tagloc.filters.kld import bin_key, bin_of, find_or_insert


def systematic_resample(weights, n_out: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``n_out`` systematic (low-variance) draws from normalised ``weights`` (N,).

    One uniform offset ``u ~ U[0, 1/n_out)``; draw m picks the particle whose cumulative
    weight interval contains ``u + m/n_out``. Returns sorted int64 indices.
    """
    cum = np.cumsum(weights)
    positions = (rng.random() + np.arange(n_out)) / n_out * cum[-1]
    return np.minimum(np.searchsorted(cum, positions, side="right"), len(weights) - 1)


@numba.njit(cache=True, inline="always")
def random_free_pose(free_cells, frame, res, rng, out, i):
    """Write into ``out[i]`` a pose uniform over the free cells and yaw uniform in [−π, π)."""
    ox, oy, c0, s0 = frame[0], frame[1], frame[2], frame[3]
    f = int(rng.random() * free_cells.shape[0])
    gx = (free_cells[f, 1] + rng.random()) * res
    gy = (free_cells[f, 0] + rng.random()) * res
    out[i, 0] = ox + c0 * gx - s0 * gy
    out[i, 1] = oy + s0 * gx + c0 * gy
    out[i, 2] = rng.random() * 2.0 * math.pi - math.pi


@numba.njit(cache=True, nogil=True)
def fill_random(out, n, free_cells, frame, res, rng):
    for i in range(n):
        random_free_pose(free_cells, frame, res, rng, out, i)


@numba.njit(cache=True, nogil=True)
def kld_resample(src, weights, n_src, dst, min_n, max_n, limits, w_diff, free_cells, frame, res, rng,
                 pool, keys, stamps, values, gen):
    """Resample ``src[:n_src]`` (normalised ``weights``) into ``dst``; returns the new count.

    ``pool`` (max_n,) int64 is scratch space; ``keys/stamps/values/gen`` a cleared
    :class:`tagloc.filters.kld.BinTable`.
    """
    u = rng.random()
    acc = weights[0]
    i = 0
    step = 1.0 / max_n
    for m in range(max_n):
        target = (u + m) * step
        while acc <= target and i < n_src - 1:
            i += 1
            acc += weights[i]
        pool[m] = i
    fixed = min_n == max_n
    count = 0
    k = 0
    while count < max_n:
        if fixed:
            idx = pool[count]
        else:
            j = count + int(rng.random() * (max_n - count))
            idx = pool[j]
            pool[j] = pool[count]
            pool[count] = idx
        if w_diff > 0.0 and rng.random() < w_diff:
            random_free_pose(free_cells, frame, res, rng, dst, count)
        else:
            dst[count, 0] = src[idx, 0]
            dst[count, 1] = src[idx, 1]
            dst[count, 2] = src[idx, 2]
        count += 1
        if not fixed:
            kx, ky, kt = bin_of(dst[count - 1, 0], dst[count - 1, 1], dst[count - 1, 2])
            _, new = find_or_insert(keys, stamps, values, gen, bin_key(kx, ky, kt), k)
            if new:
                k += 1
            if count > limits[k]:
                break
    return count
