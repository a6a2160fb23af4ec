"""Pure pursuit: the curvature law and following a path with the simulated base."""

import math

import numpy as np
import pytest

from tagloc.planning.pursuit import PurePursuit, PurePursuitConfig
from tagloc.sim.robot import DiffDriveRobot, RobotConfig


def test_curvature_is_two_sin_alpha_over_lookahead():
    cfg = PurePursuitConfig(lookahead=1.0, max_lateral_acc=100.0, max_vel_theta=10.0)
    # Path along y = 0.3; from the origin facing +x the lookahead point is 1 m on from the
    # projection (0, 0.3): (1, 0.3), so κ = 2 y / d² (Coulter's eq.) with d² = 1.09.
    pp = PurePursuit([[0.0, 0.3], [50.0, 0.3]], cfg)
    v, w, reached = pp.command([0.0, 0.0, 0.0])
    assert reached == []
    assert w / v == pytest.approx(2 * 0.3 / 1.09, rel=1e-9)
    assert v == pytest.approx(cfg.max_vel_x)


def test_turns_in_place_at_a_corner_and_reports_waypoints_in_order():
    pts = [[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [6.0, 3.0]]
    pp = PurePursuit(pts, PurePursuitConfig())
    assert list(pp.corner) == [False, True, True, True]
    robot = DiffDriveRobot(RobotConfig(), (0.0, 0.0, 0.0))
    rng = np.random.default_rng(0)
    order, cross = [], 0.0
    for _ in range(4000):
        v, w, reached = pp.command(robot.base_in_world)
        order += reached
        if pp.done and abs(robot.v) < 1e-3:
            break
        for _ in range(10):
            robot.step(v, w, 0.005, rng)
        x, y = robot.x, robot.y
        cross = max(cross, min(abs(y) if x < 3 else 9, abs(x - 3) if 0 < y < 3 else 9, abs(y - 3) if x > 3 else 9))
    assert order == [1, 2, 3]
    assert math.hypot(robot.x - 6.0, robot.y - 3.0) <= PurePursuitConfig().xy_goal_tolerance
    assert cross < 0.1
