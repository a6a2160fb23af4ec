"""A* on a costmap against the analytic octile distance and scipy's Dijkstra."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from tagloc.planning.grid_planner import GlobalPlannerConfig, GridPlanner, astar, path_length


def _centre(r, c, res):
    return np.array([(c + 0.5) * res, (r + 0.5) * res])


def test_free_grid_path_is_the_octile_shortest_path():
    res = 0.05
    costs = np.zeros((40, 60), np.uint8)
    planner = GridPlanner(res, (0.0, 0.0, 0.0), 0.25, GlobalPlannerConfig(cost_factor=0.0))
    path = planner.plan(costs, _centre(2, 2, res), _centre(12, 32, res))
    # 10 diagonal and 20 straight steps.
    assert path_length(path) == pytest.approx((20 + 10 * math.sqrt(2)) * res, abs=1e-12)
    assert np.allclose(path[0], _centre(2, 2, res)) and np.allclose(path[-1], _centre(12, 32, res))


def test_path_around_a_wall_goes_by_its_end():
    res = 0.1
    costs = np.zeros((30, 30), np.uint8)
    costs[0:20, 15] = 254  # a wall from the bottom edge up to row 19
    planner = GridPlanner(res, (0.0, 0.0, 0.0), 0.0, GlobalPlannerConfig(cost_factor=0.0))
    path = planner.plan(costs, _centre(5, 5, res), _centre(5, 25, res))
    # Octile distances (5,5)→(20,15) and (20,15)→(5,25): 15-row rises with 10 and 10 columns.
    leg1 = (15 - 10) + 10 * math.sqrt(2)
    assert path_length(path) == pytest.approx(2 * leg1 * res, abs=1e-9)
    rows = np.floor(path[:, 1] / res).astype(int)
    cols = np.floor(path[:, 0] / res).astype(int)
    assert (costs[rows, cols] < 253).all()


def test_astar_cost_equals_scipy_dijkstra_on_random_costs():
    rng = np.random.default_rng(8380)
    h, w = 25, 30
    costs = rng.integers(0, 200, size=(h, w)).astype(np.uint8)
    passable = rng.random((h, w)) > 0.2
    passable[0, 0] = passable[h - 1, w - 1] = True
    neutral, factor = 50.0, 3.0
    rows, cols, vals = [], [], []
    for r in range(h):
        for c in range(w):
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    vr, vc = r + dr, c + dc
                    if (dr or dc) and 0 <= vr < h and 0 <= vc < w and passable[vr, vc] and passable[r, c]:
                        rows.append(r * w + c)
                        cols.append(vr * w + vc)
                        vals.append(math.hypot(dr, dc) * (neutral + factor * costs[vr, vc]))
    graph = coo_matrix((vals, (rows, cols)), shape=(h * w, h * w)).tocsr()
    ref = dijkstra(graph, indices=0)
    for goal in [(h - 1, w - 1), (10, 3), (3, 20)]:
        cells, cost = astar(costs, passable, np.array([0, 0]), np.array(goal), neutral, factor)
        want = ref[goal[0] * w + goal[1]]
        if math.isinf(want):
            assert len(cells) == 0
        else:
            assert cost == pytest.approx(want, rel=1e-12)
            assert cells[0] == 0 and cells[-1] == goal[0] * w + goal[1]


def test_no_path_when_the_goal_is_cut_off_or_in_a_wall():
    costs = np.zeros((20, 20), np.uint8)
    costs[:, 10] = 254
    planner = GridPlanner(0.1, (0.0, 0.0, 0.0), 0.2)
    assert planner.plan(costs, _centre(5, 5, 0.1), _centre(5, 15, 0.1)) is None
    assert planner.plan(costs, _centre(5, 5, 0.1), _centre(5, 10, 0.1)) is None
    # default_tolerance moves a goal in a wall to the nearest free cell.
    tolerant = GridPlanner(0.1, (0.0, 0.0, 0.0), 0.2, GlobalPlannerConfig(default_tolerance=0.15))
    path = tolerant.plan(costs, _centre(5, 5, 0.1), _centre(5, 10, 0.1))
    assert np.allclose(path[-1], _centre(5, 9, 0.1))


def test_start_inside_the_inscribed_band_can_leave_it():
    costs = np.zeros((20, 20), np.uint8)
    costs[8:13, 8:13] = 253
    costs[10, 10] = 254
    planner = GridPlanner(0.1, (0.0, 0.0, 0.0), 0.25)
    path = planner.plan(costs, _centre(10, 11, 0.1), _centre(10, 18, 0.1))
    assert path is not None and np.allclose(path[-1], _centre(10, 18, 0.1))
