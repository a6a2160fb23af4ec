"""KLD-sampling (Fox 2003) as in ROS amcl ``pf.c``: the particle-count limit and the pose bins.

Bins are 0.5 m × 0.5 m × 10° (``pf_kdtree.c``). Here a bin is a key in an open-addressing
hash table that lives for the whole run (cleared in O(1) with a generation stamp), instead of
ROS's kd-tree. Yaw is wrapped to [−π, π) and the 36 yaw bins are cyclic.

``kld_z``: ROS plugs ``kld_z`` directly into Fox's formula as the standard-normal *quantile*
``z_{1−δ}`` (default 0.99, i.e. δ ≈ 0.16), although the name and its documentation ("upper
standard normal quantile for (1 − p)") suggest a probability. We do exactly what ROS does, so
the particle counts match amcl's: ``kld_z`` is the z value itself. Set ``kld_z: 2.326`` for
Fox's intended δ = 0.01.
"""

from __future__ import annotations

import math

import numba
import numpy as np

BIN_XY = 0.5  # m
BIN_YAW = math.radians(10.0)  # rad
N_YAW_BINS = 36
_INV_XY = 1.0 / BIN_XY
_INV_YAW = 1.0 / BIN_YAW
_EMPTY = -1


def kld_limits(min_particles: int, max_particles: int, kld_err: float, kld_z: float) -> np.ndarray:
    """``limits[k]``: the number of samples ROS's ``pf_resample_limit`` allows with k bins.

    Returns an int64 array of length ``max_particles + 1`` (entry 0 unused): ``max_particles``
    for k = 1 (as in ROS), otherwise ``ceil((k−1)/(2ε) · (1 − 2/(9(k−1)) + √(2/(9(k−1)))·z)³)``
    clamped to ``[min_particles, max_particles]``.
    """
    k = np.arange(max_particles + 1, dtype=np.float64)
    limits = np.full(max_particles + 1, max_particles, dtype=np.int64)
    km1 = k[2:] - 1.0
    b = 2.0 / (9.0 * km1)
    x = 1.0 - b + np.sqrt(b) * kld_z
    n = np.ceil(km1 / (2.0 * kld_err) * x**3)
    limits[2:] = np.clip(n, min_particles, max_particles).astype(np.int64)
    return limits


@numba.njit(cache=True, inline="always")
def bin_of(x, y, yaw):
    """Bin indices (kx, ky, kt) of a pose; yaw in [−π, π)."""
    kx = int(math.floor(x * _INV_XY))
    ky = int(math.floor(y * _INV_XY))
    kt = int(math.floor((yaw + math.pi) * _INV_YAW))
    if kt >= N_YAW_BINS:
        kt = N_YAW_BINS - 1
    elif kt < 0:
        kt = 0
    return kx, ky, kt


@numba.njit(cache=True, inline="always")
def bin_key(kx, ky, kt):
    return ((kx & 0x1FFFFF) << 27) | ((ky & 0x1FFFFF) << 6) | kt


_GOLDEN = 0x9E3779B97F4A7C15 - (1 << 64)  # Fibonacci hashing constant as a signed int64


@numba.njit(cache=True, inline="always")
def _slot(key, mask):
    return ((key * _GOLDEN) >> 40) & mask


@numba.njit(cache=True, inline="always")
def find_or_insert(keys, stamps, values, gen, key, new_value):
    """Index stored for ``key``, inserting ``new_value`` when absent; returns (value, inserted)."""
    mask = keys.shape[0] - 1
    i = _slot(key, mask)
    while True:
        if stamps[i] != gen:
            stamps[i] = gen
            keys[i] = key
            values[i] = new_value
            return new_value, True
        if keys[i] == key:
            return values[i], False
        i = (i + 1) & mask


@numba.njit(cache=True, inline="always")
def lookup(keys, stamps, values, gen, key):
    """Index stored for ``key``, or -1."""
    mask = keys.shape[0] - 1
    i = _slot(key, mask)
    while True:
        if stamps[i] != gen:
            return _EMPTY
        if keys[i] == key:
            return values[i]
        i = (i + 1) & mask


class BinTable:
    """A reusable hash table of pose bins for up to ``capacity`` distinct bins."""

    def __init__(self, capacity: int):
        size = 1 << max(4, int(math.ceil(math.log2(2 * capacity + 1))))
        self.keys = np.zeros(size, dtype=np.int64)
        self.stamps = np.zeros(size, dtype=np.int64)
        self.values = np.zeros(size, dtype=np.int64)
        self._gen = 0

    def next_generation(self) -> int:
        """Empty the table in O(1) and return the generation to pass to the kernels."""
        self._gen += 1
        return self._gen


@numba.njit(cache=True, nogil=True)
def count_bins(particles, n, keys, stamps, values, gen):
    """Number of distinct 0.5 m / 10° bins occupied by ``particles[:n]``."""
    k = 0
    for i in range(n):
        kx, ky, kt = bin_of(particles[i, 0], particles[i, 1], particles[i, 2])
        _, new = find_or_insert(keys, stamps, values, gen, bin_key(kx, ky, kt), k)
        if new:
            k += 1
    return k
