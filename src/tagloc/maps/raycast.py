"""Exact ray casting on an occupancy grid (Amanatides & Woo 1987 voxel traversal).

A ray stops at the boundary of the first *blocking* cell it enters: an obstacle, an unknown
cell (as ROS amcl's ``map_calc_range`` treats them) or the outside of the grid. The result is
the exact Euclidean distance to that boundary, not to the cell centre.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from tagloc.maps.grid import OccupancyGrid


@numba.njit(cache=True, fastmath=False, nogil=True)
def cast_ray(blocked, gx, gy, dx, dy, max_cells):
    """Distance in cells from grid point (gx, gy) along unit direction (dx, dy).

    Parameters
    ----------
    blocked : ndarray, shape (H, W), bool
        True where a ray stops; outside the grid counts as blocked.
    gx, gy : float
        Start in continuous grid coordinates [cells] (col, row).
    dx, dy : float
        Unit direction in the grid frame.
    max_cells : float
        Range limit [cells].

    Returns
    -------
    float
        Distance [cells] to the first blocking cell's boundary, 0 when the start cell blocks,
        or ``inf`` when nothing blocks within ``max_cells``.
    """
    h, w = blocked.shape
    ix = int(math.floor(gx))
    iy = int(math.floor(gy))
    if ix < 0 or iy < 0 or ix >= w or iy >= h or blocked[iy, ix]:
        return 0.0
    if dx > 0.0:
        sx = 1
        tdx = 1.0 / dx
        tmx = (ix + 1 - gx) * tdx
    elif dx < 0.0:
        sx = -1
        tdx = -1.0 / dx
        tmx = (gx - ix) * tdx
    else:
        sx = 0
        tdx = math.inf
        tmx = math.inf
    if dy > 0.0:
        sy = 1
        tdy = 1.0 / dy
        tmy = (iy + 1 - gy) * tdy
    elif dy < 0.0:
        sy = -1
        tdy = -1.0 / dy
        tmy = (gy - iy) * tdy
    else:
        sy = 0
        tdy = math.inf
        tmy = math.inf
    while True:
        if tmx < tmy:
            t = tmx
            ix += sx
            tmx += tdx
        else:
            t = tmy
            iy += sy
            tmy += tdy
        if t > max_cells:
            return math.inf
        if ix < 0 or iy < 0 or ix >= w or iy >= h or blocked[iy, ix]:
            return t


@numba.njit(cache=True, nogil=True)
def _cast_many(blocked, gx, gy, ang, max_cells, out):
    for i in range(gx.shape[0]):
        out[i] = cast_ray(blocked, gx[i], gy[i], math.cos(ang[i]), math.sin(ang[i]), max_cells)


def blocking_mask(grid: OccupancyGrid) -> np.ndarray:
    """Cells that stop a ray: obstacles and unknown cells (ROS amcl ``map_calc_range``)."""
    return np.ascontiguousarray(~grid.free)


def raycast(grid: OccupancyGrid, x, y, angle, max_range: float, blocked: np.ndarray | None = None):
    """Ranges [m] from world points (x, y) along world angles ``angle`` [rad].

    All of ``x``, ``y`` and ``angle`` broadcast to one shape; the result has that shape, with
    ``inf`` where nothing blocks within ``max_range`` [m]. ``blocked`` overrides
    :func:`blocking_mask` (pass ``grid.occupied`` to let rays through unknown space).
    """
    x, y, angle = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float), np.asarray(angle, float))
    shape = x.shape
    g = grid.world_to_grid(np.stack([x.ravel(), y.ravel()], axis=-1))
    ang = angle.ravel() - grid.origin[2]
    if blocked is None:
        blocked = blocking_mask(grid)
    out = np.empty(g.shape[0])
    _cast_many(
        np.ascontiguousarray(blocked, dtype=np.bool_),
        np.ascontiguousarray(g[:, 0]),
        np.ascontiguousarray(g[:, 1]),
        np.ascontiguousarray(ang),
        max_range / grid.resolution,
        out,
    )
    return (out * grid.resolution).reshape(shape)
