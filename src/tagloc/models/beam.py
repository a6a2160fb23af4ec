"""ROS amcl's ``beam`` laser model, with exact ray casting.

For each particle and used beam the expected range ``m`` is cast on the map from the laser
pose (capped at ``range_max``: no hit reads as ``range_max``, as ``map_calc_range`` does),
and with ``z = r − m``

    pz = z_hit · exp(−z² / (2 σ_hit²))
       + z_short · λ_short · exp(−λ_short · r)   if z < 0
       + z_max                                    if r == range_max
       + z_rand / range_max                       if r < range_max.

ROS 1 amcl combines the beams as ``p = 1 + Σ pz³`` (the product ``Π pz`` of the original
Player code is commented out there), and so does this model.

Differences from ROS: rays stop at the boundary of the first non-free cell (obstacle or
unknown, exact DDA of :func:`tagloc.maps.cast_ray`) instead of at its centre (Bresenham),
which removes amcl's half-cell range bias.

Speed: a ray first jumps through open space by the distance to the nearest blocking cell
(sphere tracing on a precomputed cell-to-cell clearance, so a jump can never skip a
blocking cell) and finishes with exact DDA near walls, so the result equals a pure DDA
cast. Ray directions are rotated, not recomputed with trigonometry, per beam. ``fastmath`` is
on except for its no-inf/no-NaN assumptions: ``inf`` means "no hit".
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy import ndimage

from tagloc.maps import cast_ray
from tagloc.maps.raycast import blocking_mask
from tagloc.models.lidar import LaserSetup, grid_frame, pose_in_grid

_FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}  # fastmath without "ninf"/"nnan": inf means "no hit"
_JUMP_MIN = 1.0  # cells of clearance below which the cast switches to DDA
_DDA_CELLS = 2.0  # cells walked by DDA before clearance is checked again


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def trace_rays(blocked, clearance, gx, gy, dxs, dys, max_cells, out, t, idx):
    """Distances [cells] from grid point (gx, gy) along unit directions (dxs, dys) to the first
    blocking cell, or inf beyond ``max_cells``, into ``out``.

    The same results as ``cast_ray`` for each ray; ``clearance`` is :func:`box_clearance` of
    ``blocked``; ``t`` and ``idx`` are scratch arrays as long as ``dxs``. The rays advance in
    lockstep, one step each per pass, so that the CPU overlaps their dependency chains
    (about 2x faster than one ray after another).
    """
    nb = dxs.shape[0]
    h, w = blocked.shape
    ix = int(math.floor(gx))
    iy = int(math.floor(gy))
    if ix < 0 or iy < 0 or ix >= w or iy >= h or blocked[iy, ix]:
        out[:nb] = 0.0
        return
    for b in range(nb):
        t[b] = 0.0
        idx[b] = b
    active = nb
    while active > 0:
        na = 0
        for a in range(active):
            b = idx[a]
            tb = t[b]
            px = gx + tb * dxs[b]
            py = gy + tb * dys[b]
            d = clearance[int(py) + 1, int(px) + 1]  # px, py >= 0: inside a free cell of the grid
            if d >= _JUMP_MIN:
                tb += d
            else:
                seg = cast_ray(blocked, px, py, dxs[b], dys[b], _DDA_CELLS)
                if seg != math.inf:
                    tb += seg
                    out[b] = tb if tb <= max_cells else math.inf
                    continue
                tb += _DDA_CELLS
            if tb > max_cells:
                out[b] = math.inf
                continue
            t[b] = tb
            idx[na] = b
            na += 1
        active = na


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def _weigh_beam(particles, n, weights, laser, cb, sb, obs, const, short, z_hit, inv_denom,
                blocked, clearance, frame, max_cells, res, dxs, dys, out, t, idx):
    inv_res = frame[5]
    lx, ly = laser[0], laser[1]
    clt, slt = math.cos(laser[2]), math.sin(laser[2])
    nb = obs.shape[0]
    total = 0.0
    for j in range(n):
        gx, gy, c, s = pose_in_grid(particles[j, 0], particles[j, 1], particles[j, 2], frame)
        gx += (c * lx - s * ly) * inv_res
        gy += (s * lx + c * ly) * inv_res
        cl = c * clt - s * slt
        sl = s * clt + c * slt
        for b in range(nb):
            dxs[b] = cl * cb[b] - sl * sb[b]
            dys[b] = sl * cb[b] + cl * sb[b]
        trace_rays(blocked, clearance, gx, gy, dxs, dys, max_cells, out, t, idx)
        p = 1.0
        for b in range(nb):
            m = max_cells * res if out[b] == math.inf else out[b] * res
            z = obs[b] - m
            pz = z_hit * math.exp(-z * z * inv_denom) + const[b]
            if z < 0.0:
                pz += short[b]
            p += pz * pz * pz
        weights[j] *= p
        total += weights[j]
    return total


def box_clearance(blocked):
    """Per cell, the smallest distance [cells] from any point of it to any blocking cell.

    Returns an (H + 2, W + 2) float32 array (rounded down) for the grid padded by one blocking
    cell on every side. Between cells offset by (i, j) the squares are ``√(max(0,|i|−1)² + max(0,|j|−1)²)``
    apart, which is the centre distance to the blocking set dilated by 3 × 3 cells.
    """
    padded = np.pad(blocked, 1, constant_values=True)
    dilated = ndimage.binary_dilation(padded, structure=np.ones((3, 3), bool))
    exact = ndimage.distance_transform_edt(~dilated)
    clearance = exact.astype(np.float32)
    clearance = np.where(clearance > exact, np.nextafter(clearance, np.float32(0)), clearance)  # never overestimate
    return np.ascontiguousarray(clearance, dtype=np.float32)


class BeamModel:
    """ROS amcl ``beam`` model (see the module docstring)."""

    def __init__(self, grid, laser: LaserSetup, *, z_hit, z_short, z_max, z_rand, sigma_hit, lambda_short):
        self.laser = laser
        self.blocked = blocking_mask(grid)
        self.clearance = box_clearance(self.blocked)
        self.frame = np.array(grid_frame(grid))
        self.res = grid.resolution
        self.z_hit, self.z_short, self.z_max, self.z_rand = z_hit, z_short, z_max, z_rand
        self.inv_denom = 1.0 / (2.0 * sigma_hit * sigma_hit)
        self.lambda_short = lambda_short
        self.laser_pose = np.array(laser.laser_in_base)
        n_used = laser.used(laser.step).size
        self._scratch = np.zeros((4, n_used))
        self._idx = np.zeros(n_used, dtype=np.int64)

    def weigh(self, particles, n, weights, ranges, converged=False):
        """Multiply ``weights[:n]`` by ``1 + Σ pz³``; returns 0 (the weights are exact)."""
        obs, bearings = self.laser.clean(ranges, self.laser.step)
        rmax = self.laser.range_max
        const = np.where(obs == rmax, self.z_max, 0.0) + np.where(obs < rmax, self.z_rand / rmax, 0.0)
        short = self.z_short * self.lambda_short * np.exp(-self.lambda_short * obs)
        nb = obs.size
        dxs, dys, out, t = self._scratch[:, :nb]
        _weigh_beam(particles, n, weights, self.laser_pose, np.cos(bearings), np.sin(bearings), obs, const, short,
                    self.z_hit, self.inv_denom, self.blocked, self.clearance, self.frame, rmax / self.res, self.res,
                    dxs, dys, out, t, self._idx[:nb])
        return 0.0

    def log_likelihood(self, poses, ranges) -> np.ndarray:
        """``log(1 + Σ pz³)`` (K,) of one scan at each of ``poses`` (K, 3) [base_link in map]."""
        w = np.ones(len(poses))
        self.weigh(poses, len(poses), w, ranges)
        return np.log(w)
