"""Distance to the nearest obstacle, the basis of the likelihood-field laser model.

The exact Euclidean distance transform, bounded by the cap the likelihood field uses
(``laser_likelihood_max_dist``): a pass along the columns gives each cell's distance to the
nearest obstacle of its column (capped), then the lower envelope of parabolas along each row
(Felzenszwalb & Huttenlocher, "Distance Transforms of Sampled Functions", Theory of Computing
8, 2012, Algorithm 1) gives the squared distance in cells², an integer. Everything else is a
table lookup on that integer. Written in numba for a building-sized map (10813 × 6743 cells:
``tagloc bench bigmap``), where scipy's transform, with its float64 result and index arrays,
took several times as long and as much memory.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from tagloc.maps.grid import OccupancyGrid


def cap_cells(max_dist: float, resolution: float) -> int:
    """Cells beyond which distances need not be exact: every distance ≤ ``max_dist`` is below it."""
    if not max_dist > 0:
        raise ValueError(f"max_dist={max_dist} must be > 0")
    return int(math.ceil(max_dist / resolution)) + 1


@numba.njit(cache=True, nogil=True)
def _column_distances(obstacle, cap, g):
    """g[r, c] = cells from (r, c) to the nearest obstacle in column c, capped at ``cap`` (row-major passes)."""
    h, w = obstacle.shape
    for c in range(w):
        g[0, c] = 0 if obstacle[0, c] else cap
    for r in range(1, h):
        for c in range(w):
            g[r, c] = 0 if obstacle[r, c] else min(g[r - 1, c] + 1, cap)
    for r in range(h - 2, -1, -1):
        for c in range(w):
            g[r, c] = min(g[r, c], g[r + 1, c] + 1)


@numba.njit(cache=True, nogil=True)
def _row_envelopes(g, cap):
    """Replace each row of column distances g by the squared Euclidean distances [cells²], exact below cap²."""
    h, w = g.shape
    f = np.empty(w, np.float64)
    v = np.empty(w, np.int64)
    z = np.empty(w + 1, np.float64)
    full = cap * cap
    for r in range(h):
        row = g[r]
        if row.min() >= cap:
            row[:] = full
            continue
        for q in range(w):
            f[q] = row[q] * row[q]
        k = 0
        v[0] = 0
        z[0] = -np.inf
        z[1] = np.inf
        for q in range(1, w):
            s = ((f[q] + q * q) - (f[v[k]] + v[k] * v[k])) / (2.0 * (q - v[k]))
            while s <= z[k]:
                k -= 1
                s = ((f[q] + q * q) - (f[v[k]] + v[k] * v[k])) / (2.0 * (q - v[k]))
            k += 1
            v[k] = q
            z[k] = s
            z[k + 1] = np.inf
        k = 0
        for q in range(w):
            while z[k + 1] < q:
                k += 1
            d = q - v[k]
            row[q] = min(int(d * d + f[v[k]]), full)


def squared_cell_distances(obstacle: np.ndarray, cap: int) -> np.ndarray:
    """Squared distance [cells²] from each cell centre to the nearest ``obstacle`` cell centre.

    Parameters
    ----------
    obstacle : ndarray, shape (H, W), bool
    cap : int
        Values ≥ ``cap²`` are ``cap²`` (see :func:`cap_cells`); below it they are exact.

    Returns
    -------
    ndarray, shape (H, W), int32
    """
    if cap * cap > np.iinfo(np.int32).max:
        raise ValueError(f"cap={cap} cells is too large")
    g = np.empty(obstacle.shape, np.int32)
    if g.size:
        _column_distances(np.ascontiguousarray(obstacle, dtype=np.bool_), np.int32(cap), g)
        _row_envelopes(g, np.int32(cap))
    return g


def distance_lookup(cap: int, resolution: float, max_dist: float) -> np.ndarray:
    """Table (cap² + 1,) float64: entry k is ``min(√k · resolution, max_dist)`` [m]."""
    return np.minimum(np.sqrt(np.arange(cap * cap + 1, dtype=np.float64)) * resolution, max_dist)


@numba.njit(cache=True, nogil=True)
def _lookup_into(d2, lut, out):
    """out.flat[i] = lut[d2.flat[i]]; ``out`` may be ``d2``'s own buffer (each element is read before it
    is written, and no other one is)."""
    src = d2.reshape(-1)
    dst = out.reshape(-1)
    for i in range(src.size):
        dst[i] = lut[src[i]]


def table_in_place(d2: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """``lut[d2]`` as float32 (H, W), written over ``d2`` (int32, C-contiguous): the field's build then
    holds one (H, W) array of 4-byte cells instead of two (290 MB less on a 73 M-cell map). ``d2`` is
    consumed."""
    out = d2.view(np.float32)
    _lookup_into(d2, np.ascontiguousarray(lut, dtype=np.float32), out)
    return out


def distance_field(grid: OccupancyGrid, max_dist: float) -> np.ndarray:
    """Distance [m] from each cell centre to the nearest obstacle cell centre, capped at ``max_dist``.

    This is ROS amcl's ``map_update_cspace`` (``laser_likelihood_max_dist``), computed exactly
    (:func:`squared_cell_distances`) instead of with amcl's bounded wavefront. Obstacle cells are
    0. A map with no obstacle is ``max_dist`` everywhere.

    Returns
    -------
    ndarray, shape (H, W), float32
    """
    cap = cap_cells(max_dist, grid.resolution)
    d2 = squared_cell_distances(grid.occupied, cap)
    return table_in_place(d2, distance_lookup(cap, grid.resolution, max_dist))
