"""Probability grids built from laser scans (submaps and the final map).

Cells hold log-odds, updated the Cartographer way: each cell changes at most once per scan, a
hit adds ``logit(hit_probability)``, a cell crossed by a ray adds ``logit(miss_probability)``,
and the probability is clamped to [min_probability, max_probability]. Cells never observed
read ``min_probability`` in :attr:`ProbabilityGrid.prob` (so unexplored space scores like free
space in scan matching). The grid frame has cell (0, 0)'s lower-left corner at ``origin`` and
axes parallel to the frame the grid lives in (a submap's local frame, or the map frame).
"""

from __future__ import annotations

import math

import numba
import numpy as np


def logit(p: float) -> float:
    return math.log(p / (1.0 - p))


@numba.njit(cache=True, nogil=True)
def _update(lo, prob, stamp, r, c, stamp_id, delta, lo_min, lo_max):
    if stamp[r, c] == stamp_id:
        return
    stamp[r, c] = stamp_id
    v = lo[r, c] + delta
    if v < lo_min:
        v = lo_min
    elif v > lo_max:
        v = lo_max
    lo[r, c] = v
    prob[r, c] = 1.0 / (1.0 + math.exp(-v))


@numba.njit(cache=True, nogil=True)
def insert_rays(lo, prob, stamp, stamp_id, sx, sy, hits, misses, res, l_hit, l_miss, lo_min, lo_max):
    """Insert one scan into a grid (in place).

    ``sx, sy`` is the sensor position and ``hits`` (K, 2) / ``misses`` (M, 2) the ray ends, all in
    metres in the grid frame. Hit cells are updated first; then every cell from the sensor up to
    (excluding) each ray end is a miss. Rays are traced with a DDA over cell boundaries.
    """
    h, w = lo.shape
    lo_floor = np.float32(lo_min)  # the lower clamp as stored (float32)
    for k in range(hits.shape[0]):
        c = int(math.floor(hits[k, 0] / res))
        r = int(math.floor(hits[k, 1] / res))
        if 0 <= r < h and 0 <= c < w:
            _update(lo, prob, stamp, r, c, stamp_id, l_hit, lo_min, lo_max)
    n_hits = hits.shape[0]
    for k in range(n_hits + misses.shape[0]):
        if k < n_hits:
            ex, ey = hits[k, 0], hits[k, 1]
        else:
            ex, ey = misses[k - n_hits, 0], misses[k - n_hits, 1]
        x0, y0 = sx / res, sy / res
        x1, y1 = ex / res, ey / res
        c, r = int(math.floor(x0)), int(math.floor(y0))
        ce, re = int(math.floor(x1)), int(math.floor(y1))
        dx, dy = x1 - x0, y1 - y0
        step_c = 1 if dx > 0 else -1
        step_r = 1 if dy > 0 else -1
        t_dc = abs(1.0 / dx) if dx != 0 else 1e30
        t_dr = abs(1.0 / dy) if dy != 0 else 1e30
        t_c = ((c + 1 - x0) if dx > 0 else (x0 - c)) * t_dc
        t_r = ((r + 1 - y0) if dy > 0 else (y0 - r)) * t_dr
        n = abs(ce - c) + abs(re - r)
        for _ in range(n):
            # A miss on a cell already at the lower clamp changes nothing and needs no stamp (the
            # scan's hits came first, so only misses can follow). Testing that here, before the call,
            # is what makes the common case cheap.
            if 0 <= r < h and 0 <= c < w and lo[r, c] > lo_floor:
                _update(lo, prob, stamp, r, c, stamp_id, l_miss, lo_min, lo_max)
            if t_c < t_r:
                c += step_c
                t_c += t_dc
            else:
                r += step_r
                t_r += t_dr


class ProbabilityGrid:
    """A fixed-size log-odds grid.

    Parameters
    ----------
    origin : (float, float)
        Lower-left corner of cell (0, 0) in the parent frame [m].
    shape : (int, int)
        (rows, cols).
    resolution : float
        Cell size [m].
    hit_probability, miss_probability, min_probability, max_probability : float
        Update model (see the module docstring).
    """

    def __init__(self, origin, shape, resolution, hit_probability=0.55, miss_probability=0.49,
                 min_probability=0.1, max_probability=0.9):
        self.origin = np.array(origin, float)
        self.resolution = float(resolution)
        self.lo = np.zeros(shape, np.float32)
        self.prob = np.full(shape, min_probability, np.float32)
        self.stamp = np.full(shape, -1, np.int32)
        self.min_probability = min_probability
        self._model = (logit(hit_probability), logit(miss_probability), logit(min_probability),
                       logit(max_probability))
        self.inserted = 0

    def insert(self, sensor_xy, hits_xy, misses_xy) -> None:
        """Insert a scan: sensor position (2,), hit and no-return ray ends (K, 2), (M, 2) in the parent frame [m]."""
        if self.lo is None:
            raise ValueError("the grid is frozen (a finished submap takes no more scans)")
        o = self.origin
        l_hit, l_miss, lo_min, lo_max = self._model
        insert_rays(self.lo, self.prob, self.stamp, self.inserted, sensor_xy[0] - o[0], sensor_xy[1] - o[1],
                    np.ascontiguousarray(hits_xy - o), np.ascontiguousarray(misses_xy - o), self.resolution,
                    l_hit, l_miss, lo_min, lo_max)
        self.inserted += 1

    def crop(self, margin: int = 2) -> None:
        """Shrink the grid to the observed cells plus ``margin`` cells (keeps the parent-frame geometry)."""
        known = self.stamp >= 0
        rows = np.flatnonzero(known.any(axis=1))
        cols = np.flatnonzero(known.any(axis=0))
        if len(rows) == 0:
            return
        r0, r1 = max(rows[0] - margin, 0), min(rows[-1] + margin + 1, self.lo.shape[0])
        c0, c1 = max(cols[0] - margin, 0), min(cols[-1] + margin + 1, self.lo.shape[1])
        self.lo = np.ascontiguousarray(self.lo[r0:r1, c0:c1])
        self.prob = np.ascontiguousarray(self.prob[r0:r1, c0:c1])
        self.stamp = np.ascontiguousarray(self.stamp[r0:r1, c0:c1])
        self.origin = self.origin + self.resolution * np.array([c0, r0])

    def freeze(self) -> None:
        """Keep only :attr:`prob` (for matching) and drop the update state; the grid takes no more scans."""
        self.lo = None
        self.stamp = None

    def occupancy(self) -> np.ndarray:
        """int8 (H, W) occupancy 0…100 from the probabilities, -1 where never observed."""
        occ = np.rint(100.0 / (1.0 + np.exp(-self.lo))).astype(np.int8)
        occ[self.stamp < 0] = -1
        return occ
