"""Layered costmap as ROS costmap_2d builds it: a static layer, an obstacle layer and inflation.

Cell costs are costmap_2d's bytes: 0 free, 253 ``INSCRIBED_INFLATED_OBSTACLE`` (the robot's
centre there means its inscribed circle touches an obstacle), 254 ``LETHAL_OBSTACLE`` and 255
``NO_INFORMATION`` (unknown map cells; not inflated, as with ``inflate_unknown: false``).

* **Static layer**: occupied cells of the map are lethal, unknown cells are 255.
* **Obstacle layer**: each scan marks the cells of its returns closer than ``obstacle_range``
  and clears, by ray tracing (Bresenham, as costmap_2d's ``raytraceLine``), the cells between
  the sensor and each return out to ``raytrace_range``. A beam with no return clears to
  ``raytrace_range``. Deviation: a mark also *decays* after ``obstacle_decay`` seconds without
  being seen again (costmap_2d keeps a mark until a ray clears it; the decay is what
  spatio_temporal_voxel_layer's ``voxel_decay`` does), so a person who walked out of view goes.
* **Inflation** (costmap_2d ``inflation_layer.h``, ``computeCost``): with ``d`` the distance
  [m] from a cell centre to the nearest lethal cell centre, ``r_i`` the footprint's inscribed
  radius and ``w = cost_scaling_factor``::

      d = 0              254
      0 < d <= r_i       253
      r_i < d <= R       floor(252 · exp(−w · (d − r_i)))
      d > R              0

  where ``R = ceil(inflation_radius / resolution)`` cells. Distances are exact Euclidean (scipy's
  distance transform), where costmap_2d's wavefront propagates each obstacle cell's own distance
  and so is exact too for a single source and within a cell otherwise.

:class:`Costmap` keeps the layers; :meth:`Costmap.local` rolls a window around the robot (the local
costmap, ``width`` × ``height``) and :meth:`Costmap.global_costs` gives the whole map (the global
costmap), both with the obstacle layer at that instant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from scipy import ndimage

from tagloc.config import check_range
from tagloc.errors import InputError
from tagloc.maps.grid import OccupancyGrid

FREE_SPACE = 0
INSCRIBED_INFLATED_OBSTACLE = 253
LETHAL_OBSTACLE = 254
NO_INFORMATION = 255


@dataclass(frozen=True)
class CostmapConfig:
    """costmap_2d parameters (ROS names and defaults unless said otherwise).

    Attributes
    ----------
    robot_radius : float
        Radius [m] of a circular footprint (used when ``footprint`` is empty).
    footprint : tuple of (x, y)
        Polygon [m] in base_link; empty for a circle of ``robot_radius``.
    footprint_padding : float
        Added to the footprint [m] (a circle's radius; each polygon vertex away from both axes, as
        costmap_2d's ``padFootprint``).
    inflation_radius : float
        Inflation reaches this far from obstacles [m].
    cost_scaling_factor : float
        Exponential decay rate of the inflated cost [1/m].
    obstacle_range : float
        Returns up to this range mark obstacles [m].
    raytrace_range : float
        Rays clear free space up to this range [m].
    obstacle_decay : float
        A mark not seen again for this long is forgotten [s] (ours; 0 keeps marks until cleared).
    width, height : float
        Size of the rolling local window [m] (local costmap ``width``/``height``).
    """

    robot_radius: float = 0.25
    footprint: tuple = ()
    footprint_padding: float = 0.01
    inflation_radius: float = 0.55
    cost_scaling_factor: float = 10.0
    obstacle_range: float = 2.5
    raytrace_range: float = 3.0
    obstacle_decay: float = 5.0
    width: float = 6.0
    height: float = 6.0

    def __post_init__(self):
        check_range("robot_radius", self.robot_radius, 0.0)
        check_range("footprint_padding", self.footprint_padding, 0.0)
        check_range("inflation_radius", self.inflation_radius, 0.0)
        check_range("cost_scaling_factor", self.cost_scaling_factor, 0.0)
        check_range("obstacle_range", self.obstacle_range, 0.0)
        check_range("raytrace_range", self.raytrace_range, 0.0)
        check_range("obstacle_decay", self.obstacle_decay, 0.0)
        check_range("width", self.width, 0.1)
        check_range("height", self.height, 0.1)
        fp = np.asarray(self.footprint, float).reshape(-1, 2) if len(self.footprint) else np.zeros((0, 2))
        if len(fp) and (len(fp) < 3 or not np.isfinite(fp).all()):
            raise ValueError(f"footprint={self.footprint} must be at least 3 finite (x, y) points")
        object.__setattr__(self, "footprint", tuple(map(tuple, fp.tolist())))

    @property
    def padded_footprint(self) -> np.ndarray | None:
        """The padded polygon (K, 2) [m, base_link], None for a circle."""
        if not self.footprint:
            return None
        p = np.asarray(self.footprint, float)
        return p + np.sign(p) * self.footprint_padding

    @property
    def inscribed_radius(self) -> float:
        """Largest circle about base_link inside the padded footprint [m] (costmap_2d
        ``calculateMinAndMaxDistances``)."""
        if not self.footprint:
            return self.robot_radius + self.footprint_padding
        p = self.padded_footprint
        q = np.roll(p, -1, axis=0)
        seg = q - p
        t = np.clip(np.einsum("ij,ij->i", -p, seg) / np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12), 0, 1)
        return float(np.min(np.hypot(*(p + t[:, None] * seg).T)))

    @property
    def circumscribed_radius(self) -> float:
        """Smallest circle about base_link holding the padded footprint [m]."""
        if not self.footprint:
            return self.robot_radius + self.footprint_padding
        return float(np.max(np.hypot(*self.padded_footprint.T)))


def inflation_cost(distance_cells, resolution: float, inscribed_radius: float, inflation_radius: float,
                   cost_scaling_factor: float) -> np.ndarray:
    """costmap_2d's ``computeCost`` for distances [cells] to the nearest lethal cell (any shape).

    Returns uint8 costs of the same shape (see the module docstring for the formula).
    """
    cells = np.asarray(distance_cells, float)
    d = cells * resolution
    cell_radius = max(0.0, math.ceil(inflation_radius / resolution))
    with np.errstate(over="ignore"):
        factor = np.exp(-cost_scaling_factor * (d - inscribed_radius))
    cost = np.floor((INSCRIBED_INFLATED_OBSTACLE - 1) * np.minimum(factor, 1.0))
    cost = np.where(d <= inscribed_radius, INSCRIBED_INFLATED_OBSTACLE, cost)
    cost = np.where(cells > cell_radius, FREE_SPACE, cost)
    return np.where(cells == 0.0, LETHAL_OBSTACLE, cost).astype(np.uint8)


@numba.njit(cache=True, nogil=True)
def _trace(marks, ox, oy, ex, ey):
    """Clear the cells from (ox, oy) to (ex, ey) [cells, continuous], the end cell excluded.
    Bresenham over cell indices, clipped to the grid."""
    h, w = marks.shape
    x0, y0 = int(math.floor(ox)), int(math.floor(oy))
    x1, y1 = int(math.floor(ex)), int(math.floor(ey))
    dx, dy = abs(x1 - x0), abs(y1 - y0)
    sx = 1 if x1 > x0 else -1
    sy = 1 if y1 > y0 else -1
    err = dx - dy
    x, y = x0, y0
    while x != x1 or y != y1:
        if 0 <= x < w and 0 <= y < h:
            marks[y, x] = -np.inf
        e2 = 2 * err
        if e2 > -dy:
            err -= dy
            x += sx
        if e2 < dx:
            err += dx
            y += sy


@numba.njit(cache=True, nogil=True)
def _update_marks(marks, stamp, ox, oy, ends, marking):
    """All beams of a scan: clear first, then mark (costmap_2d clears, then marks)."""
    for k in range(ends.shape[0]):
        _trace(marks, ox, oy, ends[k, 0], ends[k, 1])
    for k in range(ends.shape[0]):
        if marking[k]:
            x, y = int(math.floor(ends[k, 0])), int(math.floor(ends[k, 1]))
            if 0 <= x < marks.shape[1] and 0 <= y < marks.shape[0]:
                marks[y, x] = stamp


@numba.njit(cache=True, nogil=True)
def _first_hidden(cost, x0, y0, points, res, ox, oy, row0, col0):
    """Index of the first of ``points`` (K, 2) [m] whose straight segment from (x0, y0) crosses a
    lethal or unknown cell of the window ``cost`` (or leaves it); K when none does. Samples every
    half cell, the start cell excluded."""
    h, w = cost.shape
    for k in range(points.shape[0]):
        dx, dy = points[k, 0] - x0, points[k, 1] - y0
        n = int(math.ceil(math.hypot(dx, dy) / (0.5 * res))) + 1
        for i in range(1, n + 1):
            t = i / n
            c = int(math.floor((x0 + t * dx - ox) / res)) - col0
            r = int(math.floor((y0 + t * dy - oy) / res)) - row0
            if r < 0 or r >= h or c < 0 or c >= w or cost[r, c] >= LETHAL_OBSTACLE:
                return k
    return points.shape[0]


@dataclass(frozen=True)
class LocalCostmap:
    """A window of the costmap: ``cost`` (h, w) uint8 and ``distance`` (h, w) [m] to the
    nearest lethal cell, with cell (0, 0) at grid cell (``row0``, ``col0``) of the map."""

    cost: np.ndarray
    distance: np.ndarray
    row0: int
    col0: int
    resolution: float
    origin: tuple

    def lookup(self, xy):
        """Cost (...,) uint8 and distance (...,) [m] at map points ``xy`` (..., 2); outside the window
        counts as unknown (255, distance 0)."""
        xy = np.asarray(xy, float)
        ox, oy, _ = self.origin
        cols = np.floor((xy[..., 0] - ox) / self.resolution).astype(np.int64) - self.col0
        rows = np.floor((xy[..., 1] - oy) / self.resolution).astype(np.int64) - self.row0
        h, w = self.cost.shape
        ok = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        r, c = np.where(ok, rows, 0), np.where(ok, cols, 0)
        return (np.where(ok, self.cost[r, c], NO_INFORMATION).astype(np.uint8),
                np.where(ok, self.distance[r, c], 0.0))

    def first_hidden(self, from_xy, points) -> int:
        """Index of the first of ``points`` (K, 2) [m, map frame] not in line of sight from
        ``from_xy`` (2,): its straight segment crosses a lethal or unknown cell, or leaves the
        window; K when all are in sight."""
        pts = np.ascontiguousarray(points, dtype=float).reshape(-1, 2)
        ox, oy, _ = self.origin
        return int(_first_hidden(self.cost, float(from_xy[0]), float(from_xy[1]), pts, self.resolution,
                                 ox, oy, self.row0, self.col0))


class Costmap:
    """Static and obstacle layers over ``grid``, inflated on demand.

    Parameters
    ----------
    grid : OccupancyGrid
        The map (origin yaw must be 0).
    config : CostmapConfig
    """

    def __init__(self, grid: OccupancyGrid, config: CostmapConfig = CostmapConfig()):
        if grid.origin[2] != 0.0:
            raise InputError("the costmap needs a map whose origin yaw is 0")
        self.grid = grid
        self.config = config
        self.resolution = grid.resolution
        self.static_lethal = grid.occupied
        self.unknown = grid.unknown
        self.marks = np.full(grid.data.shape, -np.inf)
        self._pad = int(math.ceil(config.inflation_radius / grid.resolution)) + 1
        self.static_distance = self._distance(self.static_lethal)
        self.static_costs = self._cost(self.static_distance)
        self.static_costs[self.unknown] = NO_INFORMATION

    def _distance(self, lethal: np.ndarray) -> np.ndarray:
        """Distance [cells] from each cell centre to the nearest True cell centre of ``lethal`` (inf: none)."""
        if not lethal.any():
            return np.full(lethal.shape, np.inf)
        return ndimage.distance_transform_edt(~lethal)

    def _cost(self, cells: np.ndarray) -> np.ndarray:
        cfg = self.config
        return inflation_cost(cells, self.resolution, cfg.inscribed_radius, cfg.inflation_radius,
                              cfg.cost_scaling_factor)

    def update_scan(self, stamp: float, laser_in_map, angles, ranges, range_min: float, range_max: float):
        """Mark and clear with a LaserScan taken from ``laser_in_map`` (3,) [m, rad].

        ``angles`` (B,) [rad, laser frame], ``ranges`` (B,) [m]; non-finite or out-of-limits ranges
        are beams with no return: they clear to ``raytrace_range`` and mark nothing.

        Returns the beams' end points (B, 2) [m, map frame] and which of them are marking returns (B,).
        """
        cfg = self.config
        pose = np.asarray(laser_in_map, float)
        r = np.asarray(ranges, float)
        a = np.asarray(angles, float) + pose[2]
        valid = np.isfinite(r) & (r >= range_min) & (r < range_max)
        reach = np.where(valid, np.minimum(r, cfg.raytrace_range), min(cfg.raytrace_range, range_max))
        ends = pose[:2] + np.stack([np.cos(a), np.sin(a)], axis=-1) * reach[:, None]
        marking = valid & (r <= cfg.obstacle_range)
        self._apply(stamp, pose[:2], ends, marking)
        return ends, marking

    def static_clearance(self, xy) -> np.ndarray:
        """Distance (...,) [m] from the cells of map points ``xy`` (..., 2) to the nearest static lethal cell
        (0 outside the map)."""
        xy = np.asarray(xy, float)
        ox, oy, _ = self.grid.origin
        cols = np.floor((xy[..., 0] - ox) / self.resolution).astype(np.int64)
        rows = np.floor((xy[..., 1] - oy) / self.resolution).astype(np.int64)
        h, w = self.static_distance.shape
        ok = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        d = self.static_distance[np.where(ok, rows, 0), np.where(ok, cols, 0)]
        return np.where(ok, d * self.resolution, 0.0)

    def _apply(self, stamp, origin, ends, marking) -> None:
        ox, oy, _ = self.grid.origin
        res = self.resolution
        g = (ends - [ox, oy]) / res
        _update_marks(self.marks, float(stamp), (origin[0] - ox) / res, (origin[1] - oy) / res,
                      np.ascontiguousarray(g), np.ascontiguousarray(marking))

    def obstacles(self, stamp: float, rows=slice(None), cols=slice(None)) -> np.ndarray:
        """Boolean mask of live obstacle marks at ``stamp`` (in the slice given)."""
        m = self.marks[rows, cols]
        if self.config.obstacle_decay > 0:
            return m >= stamp - self.config.obstacle_decay
        return np.isfinite(m)

    def clear(self, center_xy, reset_distance: float) -> int:
        """Forget marks farther than ``reset_distance`` [m] from ``center_xy`` (2,) (clear_costmap_recovery's
        square window, as costmap_2d clears outside it). Returns the number of cells cleared."""
        ox, oy, _ = self.grid.origin
        res = self.resolution
        c0 = int(math.floor((center_xy[0] - reset_distance - ox) / res))
        c1 = int(math.ceil((center_xy[0] + reset_distance - ox) / res))
        r0 = int(math.floor((center_xy[1] - reset_distance - oy) / res))
        r1 = int(math.ceil((center_xy[1] + reset_distance - oy) / res))
        keep = np.zeros(self.marks.shape, bool)
        keep[max(r0, 0):max(r1, 0), max(c0, 0):max(c1, 0)] = True
        drop = np.isfinite(self.marks) & ~keep
        self.marks[drop] = -np.inf
        return int(drop.sum())

    def local(self, stamp: float, center_xy) -> LocalCostmap:
        """The rolling window of ``width`` × ``height`` centred on ``center_xy`` (2,) [m]."""
        cfg = self.config
        ox, oy, _ = self.grid.origin
        res = self.resolution
        h, w = int(round(cfg.height / res)), int(round(cfg.width / res))
        r0 = int(math.floor((center_xy[1] - oy) / res)) - h // 2
        c0 = int(math.floor((center_xy[0] - ox) / res)) - w // 2
        p = self._pad
        H, W = self.marks.shape
        pr0, pc0 = max(r0 - p, 0), max(c0 - p, 0)
        pr1, pc1 = min(r0 + h + p, H), min(c0 + w + p, W)
        if pr1 <= pr0 or pc1 <= pc0:
            raise InputError(f"the robot at {tuple(center_xy)} is outside the map")
        wr0, wc0 = max(r0, 0), max(c0, 0)
        wr1, wc1 = min(r0 + h, H), min(c0 + w, W)
        cost = self.static_costs[wr0:wr1, wc0:wc1].copy()
        dist = self.static_distance[wr0:wr1, wc0:wc1].copy()
        live = self.obstacles(stamp, slice(pr0, pr1), slice(pc0, pc1))
        if live.any():
            # Inflation is monotone in distance, so inflating the union is the maximum of the layers.
            d = self._distance(live)[wr0 - pr0:wr1 - pr0, wc0 - pc0:wc1 - pc0]
            np.minimum(dist, d, out=dist)
            np.maximum(cost, self._cost(d), out=cost)
        return LocalCostmap(cost, dist * res, wr0, wc0, res, self.grid.origin)

    def global_costs(self, stamp: float) -> np.ndarray:
        """The whole map's costs (H, W) uint8: static costs with the live marks inflated into them."""
        live = self.obstacles(stamp)
        if not live.any():
            return self.static_costs.copy()
        rr, cc = np.nonzero(live)
        p = self._pad
        H, W = live.shape
        rows = slice(max(rr.min() - p, 0), min(rr.max() + p + 1, H))
        cols = slice(max(cc.min() - p, 0), min(cc.max() + p + 1, W))
        out = self.static_costs.copy()
        out[rows, cols] = np.maximum(out[rows, cols], self._cost(self._distance(live[rows, cols])))
        return out
