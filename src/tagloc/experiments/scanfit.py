"""Self-consistency of a trajectory with its scans, for logs without ground truth (the BreezySLAM Mines logs).

:func:`scan_fit` builds the map that a trajectory implies (the SLAM's own map renderer,
:func:`tagloc.slam.mapper.render_map`, on the graph-node scans at the trajectory's poses) and
measures how well the scans agree with it: the fraction of scan end points that fall on occupied
cells. Walls seen from several poses stay thin and fully occupied when the poses agree; where they
do not, a wall smears over more cells, each hit less often than it is crossed by other rays, and
fewer end points land on occupied cells. The SLAM trajectory and the raw odometry are measured the
same way, each on its own map.
"""

from __future__ import annotations

import numpy as np

from tagloc.geometry import compose
from tagloc.slam.config import SlamConfig
from tagloc.slam.mapper import render_map, scan_points


def scan_fit(base_poses, ranges, angles, valid, laser_in_base, cfg: SlamConfig | None = None) -> dict:
    """How well scans (K, B) at base_link poses (K, 3) agree with the map they build together.

    ``angles`` is (B,) or (K, B). Returns ``fit`` (fraction of end points on occupied cells of the
    map rendered from these scans and poses), ``occupied_cells`` and ``points``.
    """
    cfg = cfg or SlamConfig()
    ranges = np.asarray(ranges, float)
    angles = np.broadcast_to(np.asarray(angles, float), ranges.shape)
    valid = np.asarray(valid, bool)
    laser = compose(np.asarray(base_poses, float), np.asarray(laser_in_base, float))
    grid = render_map(laser, ranges, angles, valid, cfg)
    pts = []
    for pose, r, a, v in zip(laser, ranges, angles, valid, strict=True):
        hits, _ = scan_points(r, a, v, cfg)
        if len(hits):
            pts.append(compose(pose, np.column_stack([hits, np.zeros(len(hits))]))[:, :2])
    xy = np.concatenate(pts) if pts else np.zeros((0, 2))
    rows, cols = grid.world_to_cell(xy)
    inside = (rows >= 0) & (rows < grid.height) & (cols >= 0) & (cols < grid.width)
    on = np.zeros(len(xy), bool)
    on[inside] = grid.occupied[rows[inside], cols[inside]]
    return {"fit": float(on.mean()) if len(on) else 0.0, "occupied_cells": int(grid.occupied.sum()),
            "points": int(len(xy))}
