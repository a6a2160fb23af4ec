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
(sphere tracing on a precomputed distance transform; a jump of ``d − √2`` cells can never
skip a blocking cell) and finishes with exact DDA near walls, so the result equals a pure DDA
cast. Ray directions are rotated, not recomputed with trigonometry, per beam.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy import ndimage

from tagloc.maps import cast_ray
from tagloc.maps.raycast import blocking_mask
from tagloc.models.lidar import LaserSetup, grid_frame

_JUMP_MIN = 2.5  # cells of clearance below which the cast switches to DDA
_DDA_CELLS = 2.0  # cells walked by DDA before clearance is checked again
_SAFE = math.sqrt(2.0)  # half diagonals of the start cell and of the blocking cell


@numba.njit(cache=True, nogil=True, inline="always")
def trace_ray(blocked, clearance, gx, gy, dx, dy, max_cells):
    """Distance [cells] to the first blocking cell, or inf beyond ``max_cells``.

    Same result as ``cast_ray(blocked, gx, gy, dx, dy, max_cells)``; ``clearance`` is the
    distance transform of ``~blocked`` padded by one blocking cell on every side.
    """
    h, w = blocked.shape
    ix = int(math.floor(gx))
    iy = int(math.floor(gy))
    if ix < 0 or iy < 0 or ix >= w or iy >= h:
        return 0.0
    t = 0.0
    px, py = gx, gy
    while True:
        d = clearance[iy + 1, ix + 1]
        if d >= _JUMP_MIN:
            t += d - _SAFE
        else:
            seg = cast_ray(blocked, px, py, dx, dy, _DDA_CELLS)
            if seg != math.inf:
                t += seg
                return t if t <= max_cells else math.inf
            t += _DDA_CELLS
        if t > max_cells:
            return math.inf
        px = gx + t * dx
        py = gy + t * dy
        ix = int(math.floor(px))
        iy = int(math.floor(py))
        if ix < 0 or iy < 0 or ix >= w or iy >= h:
            return t


@numba.njit(cache=True, nogil=True, fastmath=True)
def _weigh_beam(particles, n, weights, laser, cb, sb, obs, const, short, z_hit, inv_denom,
                blocked, clearance, frame, max_cells, res):
    ox, oy, c0, s0, oyaw, inv_res = frame
    lx, ly, lth = laser[0], laser[1], laser[2]
    nb = obs.shape[0]
    total = 0.0
    for j in range(n):
        th = particles[j, 2] - oyaw
        c = math.cos(th)
        s = math.sin(th)
        dx = particles[j, 0] - ox
        dy = particles[j, 1] - oy
        gx = (c0 * dx + s0 * dy) * inv_res + (c * lx - s * ly) * inv_res
        gy = (c0 * dy - s0 * dx) * inv_res + (s * lx + c * ly) * inv_res
        cl = math.cos(th + lth)
        sl = math.sin(th + lth)
        p = 1.0
        for b in range(nb):
            rx = cl * cb[b] - sl * sb[b]
            ry = sl * cb[b] + cl * sb[b]
            t = trace_ray(blocked, clearance, gx, gy, rx, ry, max_cells)
            m = max_cells * res if t == math.inf else t * res
            z = obs[b] - m
            pz = z_hit * math.exp(-z * z * inv_denom) + const[b]
            if z < 0.0:
                pz += short[b]
            p += pz * pz * pz
        weights[j] *= p
        total += weights[j]
    return total


class BeamModel:
    """ROS amcl ``beam`` model (see the module docstring)."""

    def __init__(self, grid, laser: LaserSetup, *, z_hit, z_short, z_max, z_rand, sigma_hit, lambda_short):
        self.laser = laser
        self.blocked = blocking_mask(grid)
        padded = np.pad(~self.blocked, 1, constant_values=False)
        self.clearance = np.ascontiguousarray(ndimage.distance_transform_edt(padded))
        self.frame = np.array(grid_frame(grid))
        self.res = grid.resolution
        self.z_hit, self.z_short, self.z_max, self.z_rand = z_hit, z_short, z_max, z_rand
        self.inv_denom = 1.0 / (2.0 * sigma_hit * sigma_hit)
        self.lambda_short = lambda_short
        self.laser_pose = np.array(laser.laser_in_base)

    def weigh(self, particles, n, weights, ranges, converged=False):
        """Multiply ``weights[:n]`` by ``1 + Σ pz³``; returns 0 (the weights are exact)."""
        obs, bearings = self.laser.clean(ranges)
        rmax = self.laser.range_max
        const = np.where(obs == rmax, self.z_max, 0.0) + np.where(obs < rmax, self.z_rand / rmax, 0.0)
        short = self.z_short * self.lambda_short * np.exp(-self.lambda_short * obs)
        _weigh_beam(particles, n, weights, self.laser_pose, np.cos(bearings), np.sin(bearings), obs, const, short,
                    self.z_hit, self.inv_denom, self.blocked, self.clearance, self.frame, rmax / self.res, self.res)
        return 0.0
