"""Global planner on a costmap: A* over the 8-connected grid, as ROS global_planner does on navfn's cost.

A step from a cell to a neighbour costs its length in cells (1 or √2) times
``neutral_cost + cost_factor · c``, with ``c`` the neighbour's costmap cost (global_planner's
``neutral_cost``, ``cost_factor`` and ``lethal_cost``). Cells whose cost is ``lethal_cost`` or more are
walls, and so are unknown cells unless ``allow_unknown``. The heuristic ``neutral_cost`` × the
octile distance never overestimates, so the path is optimal on the 8-connected grid (with
``cost_factor = 0`` its length is the octile distance). Deviations: the grid is 8-connected
instead of global_planner's 4-connected potential with quadratic interpolation, and
``allow_unknown`` defaults to false (a map_server map's unknown cells are outside the building).

A robot whose centre is already in an inscribed cell (a person came close) may leave it: cells
within the inscribed radius of the start are walkable unless lethal.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numba
import numpy as np

from tagloc.config import check_range
from tagloc.planning.costmap import INSCRIBED_INFLATED_OBSTACLE, LETHAL_OBSTACLE, NO_INFORMATION

_SQRT2 = math.sqrt(2.0)


@dataclass(frozen=True)
class GlobalPlannerConfig:
    """global_planner parameters (ROS names; defaults ROS's except ``allow_unknown``).

    Attributes
    ----------
    neutral_cost : float
        Cost of one free cell step.
    cost_factor : float
        Multiplies the costmap cost of the cell entered.
    lethal_cost : int
        Cells of this cost or more are not entered.
    allow_unknown : bool
        Plan through unknown cells.
    default_tolerance : float
        A goal in a wall is moved to the nearest free cell within this distance [m].
    """

    neutral_cost: float = 50.0
    cost_factor: float = 3.0
    lethal_cost: int = INSCRIBED_INFLATED_OBSTACLE
    allow_unknown: bool = False
    default_tolerance: float = 0.0

    def __post_init__(self):
        check_range("neutral_cost", self.neutral_cost, 1e-6)
        check_range("cost_factor", self.cost_factor, 0.0)
        check_range("lethal_cost", self.lethal_cost, 1, 255)
        check_range("default_tolerance", self.default_tolerance, 0.0)


@numba.njit(cache=True, nogil=True)
def astar(costs, passable, start, goal, neutral_cost, cost_factor):
    """A* from cell ``start`` to cell ``goal`` (row, col) over ``passable`` (H, W) bool.

    Returns the path as flat cell indices (K,) int64 from start to goal, empty when the goal
    cannot be reached, and the path's cost.
    """
    h, w = costs.shape
    n = h * w
    g = np.full(n, np.inf)
    parent = np.full(n, -1, np.int64)
    closed = np.zeros(n, np.bool_)
    s = start[0] * w + start[1]
    t = goal[0] * w + goal[1]
    g[s] = 0.0
    drs = np.array([-1, -1, -1, 0, 0, 1, 1, 1])
    dcs = np.array([-1, 0, 1, -1, 1, -1, 0, 1])
    heap = [(0.0, s)]
    while len(heap) > 0:
        _, u = heapq.heappop(heap)
        if closed[u]:
            continue
        closed[u] = True
        if u == t:
            break
        ur, uc = u // w, u % w
        for k in range(8):
            vr, vc = ur + drs[k], uc + dcs[k]
            if vr < 0 or vr >= h or vc < 0 or vc >= w or not passable[vr, vc]:
                continue
            v = vr * w + vc
            if closed[v]:
                continue
            step = _SQRT2 if drs[k] != 0 and dcs[k] != 0 else 1.0
            cand = g[u] + step * (neutral_cost + cost_factor * costs[vr, vc])
            if cand < g[v]:
                g[v] = cand
                parent[v] = u
                dr, dc = abs(vr - goal[0]), abs(vc - goal[1])
                octile = max(dr, dc) + (_SQRT2 - 1.0) * min(dr, dc)
                heapq.heappush(heap, (cand + neutral_cost * octile, v))
    if not closed[t]:
        return np.zeros(0, np.int64), np.inf
    count = 1
    u = t
    while u != s:
        u = parent[u]
        count += 1
    path = np.empty(count, np.int64)
    u = t
    for i in range(count - 1, -1, -1):
        path[i] = u
        u = parent[u]
    return path, g[t]


class GridPlanner:
    """Plan between map points on a costmap grid.

    Parameters
    ----------
    resolution : float
        Cell size [m].
    origin : tuple
        Map origin (x, y, yaw=0) [m].
    inscribed_radius : float
        The footprint's inscribed radius [m] (for leaving an inscribed start cell).
    config : GlobalPlannerConfig
    """

    def __init__(self, resolution: float, origin, inscribed_radius: float,
                 config: GlobalPlannerConfig = GlobalPlannerConfig()):
        self.resolution = float(resolution)
        self.origin = tuple(float(v) for v in origin)
        self.inscribed_radius = float(inscribed_radius)
        self.config = config

    def _cell(self, xy) -> tuple[int, int]:
        return (int(math.floor((xy[1] - self.origin[1]) / self.resolution)),
                int(math.floor((xy[0] - self.origin[0]) / self.resolution)))

    def passable(self, costs: np.ndarray) -> np.ndarray:
        """Cells (H, W) bool the planner may enter."""
        cfg = self.config
        ok = costs < cfg.lethal_cost
        if cfg.allow_unknown:
            ok |= costs == NO_INFORMATION
        return ok

    def _goal_cell(self, passable: np.ndarray, cell: tuple[int, int]) -> tuple[int, int] | None:
        h, w = passable.shape
        r, c = cell
        if 0 <= r < h and 0 <= c < w and passable[r, c]:
            return cell
        k = int(math.floor(self.config.default_tolerance / self.resolution))
        if k == 0:
            return None
        rr, cc = np.mgrid[max(r - k, 0):min(r + k + 1, h), max(c - k, 0):min(c + k + 1, w)]
        d = np.hypot(rr - r, cc - c)
        ok = passable[rr, cc] & (d <= k)
        if not ok.any():
            return None
        i = np.argmin(np.where(ok, d, np.inf))
        return int(rr.flat[i]), int(cc.flat[i])

    def plan(self, costs: np.ndarray, start_xy, goal_xy) -> np.ndarray | None:
        """A path (K, 2) [m, map frame] from ``start_xy`` to ``goal_xy`` through cell centres, its
        ends replaced by the two points; None when there is none (goal in a wall, or cut off).

        ``costs`` (H, W) uint8 is the global costmap.
        """
        start, goal = self._cell(start_xy), self._cell(goal_xy)
        h, w = costs.shape
        if not (0 <= start[0] < h and 0 <= start[1] < w):
            return None
        passable = self.passable(costs)
        k = int(math.ceil(self.inscribed_radius / self.resolution))
        r0, r1 = max(start[0] - k, 0), min(start[0] + k + 1, h)
        c0, c1 = max(start[1] - k, 0), min(start[1] + k + 1, w)
        rr, cc = np.mgrid[r0:r1, c0:c1]
        near = np.hypot(rr - start[0], cc - start[1]) * self.resolution <= self.inscribed_radius
        passable[r0:r1, c0:c1] |= near & (costs[r0:r1, c0:c1] < LETHAL_OBSTACLE)
        passable[start] = True
        goal = self._goal_cell(passable, goal)
        if goal is None:
            return None
        cells, _ = astar(costs, passable, np.array(start, np.int64), np.array(goal, np.int64),
                         float(self.config.neutral_cost), float(self.config.cost_factor))
        if not len(cells):
            return None
        rows, cols = cells // w, cells % w
        res = self.resolution
        pts = np.stack([self.origin[0] + (cols + 0.5) * res, self.origin[1] + (rows + 0.5) * res], axis=-1)
        pts[0] = start_xy[:2]
        if goal == self._cell(goal_xy):
            pts[-1] = goal_xy[:2]
        return pts


def path_length(path: np.ndarray) -> float:
    """Length [m] of the polyline ``path`` (K, 2)."""
    return float(np.sum(np.hypot(*np.diff(path, axis=0).T))) if len(path) > 1 else 0.0
