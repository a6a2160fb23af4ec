"""Particle sampling: low-variance (systematic) resampling, with KLD-sampling and random-pose
injection, and Gaussian pose draws. The one resampler and the one pose sampler of tagloc, used
by :mod:`tagloc.filters.amcl` and :mod:`tagloc.correction.policies` alike.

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

from tagloc.errors import InputError
from tagloc.filters.kld import bin_key, bin_of, find_or_insert


@numba.njit(cache=True, nogil=True)
def systematic_indices(weights, n_src, n_out, u, out):
    """Systematic (low-variance) draws: ``out[m]`` (m < n_out) is the index i < n_src whose
    cumulative-weight interval holds ``(u + m) / n_out · Σw``; ``u`` in [0, 1). Sorted."""
    total = 0.0
    for i in range(n_src):
        total += weights[i]
    step = total / n_out
    acc = weights[0]
    i = 0
    for m in range(n_out):
        target = (u + m) * step
        while acc <= target and i < n_src - 1:
            i += 1
            acc += weights[i]
        out[m] = i


def systematic_resample(weights, n_out: int, rng: np.random.Generator) -> np.ndarray:
    """Indices (n_out,) int64, sorted, of ``n_out`` systematic draws from ``weights`` (N,) ≥ 0.

    One uniform offset ``u ~ U[0, 1)``; draw m picks the particle whose cumulative weight
    interval holds ``(u + m) / n_out`` of the total (Probabilistic Robotics, Table 4.4).
    """
    w = np.ascontiguousarray(weights, dtype=np.float64)
    out = np.empty(n_out, dtype=np.int64)
    systematic_indices(w, w.size, n_out, rng.random(), out)
    return out


def checked_cov(cov, name: str = "cov") -> np.ndarray:
    """``cov`` as a float64 (3, 3) array; InputError unless it is finite and symmetric."""
    c = np.array(cov, dtype=np.float64)
    if c.shape != (3, 3) or not np.isfinite(c).all():
        raise InputError(f"{name} must be a finite 3x3 matrix, got shape {c.shape}")
    if not np.allclose(c, c.T, atol=1e-12):
        raise InputError(f"{name} must be symmetric")
    return c


def sample_gaussian_poses(pose, cov, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` poses (n, 3) drawn from N(pose, cov), yaw wrapped to [−π, π).

    Parameters
    ----------
    pose : array_like, shape (3,)
        Mean, base_link in map: x [m], y [m], yaw [rad] (finite).
    cov : array_like, shape (3, 3)
        Symmetric positive semi-definite covariance of (x, y, yaw) [m², m·rad, rad²];
        eigenvalues down to ``−1e-12 · max(1, |largest|)`` count as 0 (rank-deficient is fine).
    rng : numpy.random.Generator

    Draws ``pose + V · (√λ ⊙ z)`` with ``cov = V diag(λ) Vᵀ`` and z standard normal.
    """
    mean = np.asarray(pose, dtype=np.float64)
    if mean.shape != (3,) or not np.isfinite(mean).all():
        raise InputError(f"pose must be 3 finite numbers (x, y, yaw), got {np.asarray(pose).tolist()}")
    vals, vecs = np.linalg.eigh(checked_cov(cov))
    if vals.min() < -1e-12 * max(1.0, abs(vals.max())):
        raise InputError(f"cov must be positive semi-definite, has eigenvalue {vals.min():.3g}")
    z = rng.standard_normal((n, 3)) * np.sqrt(np.clip(vals, 0.0, None))
    out = mean + z @ vecs.T
    out[:, 2] = (out[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
    return out


def free_cell_index(free: np.ndarray) -> np.ndarray:
    """Flat indices (F,) of the True cells of ``free`` (H, W), in row-major order (``row · W + col``).

    int32 when the grid has fewer than 2³¹ cells (a quarter of ``np.argwhere``'s (F, 2) int64:
    270 MB instead of 1.1 GB for a 73 M-cell building floor), else int64; filled in place, with
    no temporary the size of the result.
    """
    mask = np.ascontiguousarray(free, dtype=np.bool_).reshape(-1)
    dtype = np.int32 if mask.size <= np.iinfo(np.int32).max else np.int64
    out = np.empty(int(np.count_nonzero(mask)), dtype)
    _fill_true_indices(mask, out)
    return out


@numba.njit(cache=True, nogil=True)
def _fill_true_indices(mask, out):
    k = 0
    for i in range(mask.size):
        if mask[i]:
            out[k] = i
            k += 1


@numba.njit(cache=True, inline="always")
def random_free_pose(free_cells, width, frame, res, rng, out, i):
    """Write into ``out[i]`` a pose uniform over the free cells and yaw uniform in [−π, π).

    ``free_cells`` are flat cell indices (:func:`free_cell_index`) of a grid ``width`` cells wide.
    """
    ox, oy, c0, s0 = frame[0], frame[1], frame[2], frame[3]
    cell = np.int64(free_cells[int(rng.random() * free_cells.shape[0])])
    row = cell // width
    gx = (cell - row * width + rng.random()) * res
    gy = (row + rng.random()) * res
    out[i, 0] = ox + c0 * gx - s0 * gy
    out[i, 1] = oy + s0 * gx + c0 * gy
    out[i, 2] = rng.random() * 2.0 * math.pi - math.pi


@numba.njit(cache=True, nogil=True)
def fill_random(out, n, free_cells, width, frame, res, rng):
    for i in range(n):
        random_free_pose(free_cells, width, frame, res, rng, out, i)


@numba.njit(cache=True, nogil=True)
def kld_resample(src, weights, n_src, dst, min_n, max_n, limits, w_diff, free_cells, width, frame, res, rng,
                 pool, keys, stamps, values, gen):
    """Resample ``src[:n_src]`` (normalised ``weights``) into ``dst``; returns the new count.

    ``free_cells`` / ``width``: the injection's free cells (:func:`random_free_pose`). ``pool``
    (max_n,) int64 is scratch space; ``keys/stamps/values/gen`` a cleared
    :class:`tagloc.filters.kld.BinTable`.
    """
    systematic_indices(weights, n_src, max_n, rng.random(), pool)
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
            random_free_pose(free_cells, width, frame, res, rng, dst, count)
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
