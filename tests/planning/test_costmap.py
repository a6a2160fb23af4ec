"""Costmap layers against costmap_2d's formulas on hand-built grids."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tagloc.maps.grid import OccupancyGrid
from tagloc.planning.costmap import (
    INSCRIBED_INFLATED_OBSTACLE,
    LETHAL_OBSTACLE,
    NO_INFORMATION,
    Costmap,
    CostmapConfig,
    inflation_cost,
)


def _grid(h=41, w=41, res=0.1, occupied=()):
    data = np.zeros((h, w), np.int8)
    for r, c in occupied:
        data[r, c] = 100
    return OccupancyGrid(data, res, (0.0, 0.0, 0.0))


def _compute_cost(distance_cells, res, inscribed, inflation_radius, weight):
    """costmap_2d InflationLayer::computeCost, written out per cell, with its cell_inflation_radius cut."""
    if distance_cells > math.ceil(inflation_radius / res):
        return 0
    if distance_cells == 0:
        return 254
    if distance_cells * res <= inscribed:
        return 253
    return int(252 * math.exp(-weight * (distance_cells * res - inscribed)))


def test_inflation_around_one_cell_matches_costmap_2d_formula():
    cfg = CostmapConfig(robot_radius=0.25, footprint_padding=0.0, inflation_radius=0.55, cost_scaling_factor=10.0)
    cm = Costmap(_grid(occupied=[(20, 20)]), cfg)
    rows, cols = np.mgrid[0:41, 0:41]
    want = np.array([[_compute_cost(math.hypot(r - 20, c - 20), 0.1, 0.25, 0.55, 10.0) for c in range(41)]
                     for r in range(41)])
    assert np.array_equal(cm.static_costs, want)
    # Spot values on paper: 3 cells = 0.3 m → 252·e^(−0.5) = 152.8; 6 cells = 0.6 m → 252·e^(−3.5) = 7.6;
    # 7 cells is beyond ceil(0.55 / 0.1) = 6 cells.
    assert cm.static_costs[20, 23] == 152
    assert cm.static_costs[20, 26] == 7
    assert cm.static_costs[20, 27] == 0
    assert cm.static_costs[20, 22] == INSCRIBED_INFLATED_OBSTACLE
    assert cm.static_costs[20, 20] == LETHAL_OBSTACLE


def test_inflation_cost_function_vectorised_equals_scalar():
    cells = np.hypot(*np.mgrid[0:20, 0:20]).ravel()
    got = inflation_cost(cells, 0.05, 0.3, 0.8, 3.0)
    want = [_compute_cost(x, 0.05, 0.3, 0.8, 3.0) for x in cells]
    assert got.tolist() == want


def test_polygon_footprint_radii_and_inflation():
    cfg = CostmapConfig(footprint=((0.29, 0.19), (-0.29, 0.19), (-0.29, -0.19), (0.29, -0.19)),
                        footprint_padding=0.01, inflation_radius=0.5)
    assert cfg.inscribed_radius == pytest.approx(0.2)
    assert cfg.circumscribed_radius == pytest.approx(math.hypot(0.3, 0.2))
    assert CostmapConfig(robot_radius=0.2, footprint_padding=0.05).inscribed_radius == pytest.approx(0.25)
    cm = Costmap(_grid(occupied=[(20, 20)]), cfg)
    assert cm.static_costs[20, 22] == INSCRIBED_INFLATED_OBSTACLE  # 0.2 m
    assert cm.static_costs[20, 23] == int(252 * math.exp(-10.0 * 0.1))  # 0.3 m


def test_unknown_cells_are_no_information_and_not_inflated():
    data = np.zeros((10, 10), np.int8)
    data[:, :3] = -1
    cm = Costmap(OccupancyGrid(data, 0.1), CostmapConfig())
    assert (cm.static_costs[:, :3] == NO_INFORMATION).all()
    assert (cm.static_costs[:, 3:] == 0).all()


def test_scan_marks_clears_and_decays():
    cfg = CostmapConfig(obstacle_range=2.5, raytrace_range=3.0, obstacle_decay=5.0, width=4.0, height=4.0)
    cm = Costmap(_grid(81, 81, 0.1), cfg)
    laser = (4.05, 4.05, 0.0)
    angles = np.array([0.0, math.pi / 2])
    cm.update_scan(0.0, laser, angles, np.array([2.0, 2.7]), 0.06, 10.0)
    live = cm.obstacles(0.0)
    # The beam along +x ends at x = 6.05 → cell col 60; the one at 2.7 m is beyond obstacle_range.
    assert np.argwhere(live).tolist() == [[40, 60]]
    # A later return at 3.5 m clears the old mark (raytrace_range 3.0 reaches past it) and marks nothing.
    cm.update_scan(1.0, laser, angles[:1], np.array([3.5]), 0.06, 10.0)
    assert not cm.obstacles(1.0).any()
    # A mark nothing sees again is gone after obstacle_decay.
    cm.update_scan(2.0, laser, angles[:1], np.array([1.0]), 0.06, 10.0)
    assert cm.obstacles(6.9)[40, 50] and not cm.obstacles(7.1)[40, 50]
    # A beam with no return clears out to raytrace_range.
    cm.update_scan(3.0, laser, angles[:1], np.array([np.inf]), 0.06, 10.0)
    assert not cm.obstacles(3.0).any()


def test_local_window_agrees_with_global_costs_and_inflates_marks():
    cfg = CostmapConfig(footprint_padding=0.0, width=3.0, height=3.0)
    cm = Costmap(_grid(81, 81, 0.1, occupied=[(40, 70)]), cfg)
    cm.update_scan(0.0, (4.05, 4.05, 0.0), np.array([0.0]), np.array([1.0]), 0.06, 10.0)
    local = cm.local(0.0, (4.05, 4.05))
    glob = cm.global_costs(0.0)
    r0, c0 = local.row0, local.col0
    h, w = local.cost.shape
    assert (h, w) == (30, 30)
    assert np.array_equal(local.cost, glob[r0:r0 + h, c0:c0 + w])
    assert local.cost[40 - r0, 50 - c0] == LETHAL_OBSTACLE
    cost, dist = local.lookup(np.array([[5.35, 4.05], [9.0, 9.0]]))
    assert cost.tolist() == [152, NO_INFORMATION] and dist[0] == pytest.approx(0.3, abs=1e-6)
    # The static obstacle 3 m away is outside the window but in the global costs.
    assert glob[40, 70] == LETHAL_OBSTACLE


def test_clear_keeps_only_the_square_around_the_robot():
    cm = Costmap(_grid(81, 81, 0.1), CostmapConfig())
    cm.update_scan(0.0, (4.05, 4.05, 0.0), np.array([0.0, math.pi]), np.array([0.5, 2.0]), 0.06, 10.0)
    assert cm.obstacles(0.0).sum() == 2
    assert cm.clear((4.05, 4.05), 1.0) == 1
    assert np.argwhere(cm.obstacles(0.0)).tolist() == [[40, 45]]
