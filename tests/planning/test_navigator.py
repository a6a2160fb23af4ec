"""The move_base-like Navigator: any free goal, re-planning around what a scan shows, recoveries."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tagloc.maps.grid import OccupancyGrid
from tagloc.planning.costmap import CostmapConfig
from tagloc.planning.grid_planner import path_length
from tagloc.planning.navigator import RECOVERIES, MoveBaseConfig, NavConfig, Navigator
from tagloc.sim.robot import DiffDriveRobot, RobotConfig

RES = 0.05


def _room(w=8.0, h=4.0):
    data = np.zeros((int(h / RES), int(w / RES)), np.int8)
    data[[0, -1], :] = 100
    data[:, [0, -1]] = 100
    return OccupancyGrid(data, RES)


def _run(nav, pose, seconds, scan=None):
    robot = DiffDriveRobot(RobotConfig(), pose)
    rng = np.random.default_rng(1)
    trace = []
    for k in range(int(seconds * 20)):
        t = k * 0.05
        if scan is not None:
            nav.on_scan(t, robot.base_in_world, *scan)
        v, w, _ = nav.command(t, robot.base_in_world, (robot.v, robot.w))
        for _ in range(10):
            robot.step(v, w, 0.005, rng)
        trace.append(robot.base_in_world)
        if nav.done:
            break
    return robot, np.array(trace)


def test_reaches_a_free_goal_pose_by_a_short_path():
    nav = Navigator(_room())
    goal = np.array([6.8, 1.3, math.pi])
    nav.set_goal(goal)
    robot, trace = _run(nav, (1.0, 2.5, 0.0), 30.0)
    assert nav.state == "arrived"
    dwa = nav.config.dwa
    assert math.hypot(robot.x - goal[0], robot.y - goal[1]) <= dwa.xy_goal_tolerance + 0.05
    assert abs((robot.yaw - math.pi + math.pi) % (2 * math.pi) - math.pi) <= dwa.yaw_goal_tolerance
    driven = path_length(trace[:, :2])
    assert driven <= 1.15 * math.hypot(5.8, 1.2)
    assert nav.stats.recoveries == []


def test_an_obstacle_seen_on_the_plan_is_planned_around():
    grid = _room()
    nav = Navigator(grid, NavConfig(costmap=CostmapConfig(obstacle_decay=0.0)))
    nav.set_goal(np.array([7.0, 2.0, 0.0]))
    robot = np.array([1.0, 2.0, 0.0])
    nav.command(0.0, robot, (0.0, 0.0))
    assert np.abs(nav.plan[:, 1] - 2.0).max() < 0.03  # straight along y = 2
    # A box 2 m ahead (inside obstacle_range), seen by a fan of beams: its face is at x = 3.
    angles = np.linspace(-0.12, 0.12, 25)
    ranges = 2.0 / np.cos(angles)
    nav.on_scan(0.05, robot, angles, ranges, 0.06, 10.0)
    nav.command(0.1, robot, (0.0, 0.0))
    assert nav.stats.blocked_replans == 1
    marks = np.argwhere(nav.costmap.obstacles(0.1))
    marks_xy = grid.cell_to_world(marks[:, 0], marks[:, 1])
    gaps = np.min(np.hypot(*(nav.plan[:, None, :] - marks_xy[None]).transpose(2, 0, 1)), axis=1)
    assert gaps.min() >= nav.config.costmap.inscribed_radius


def test_recoveries_run_in_order_when_boxed_in_then_abort():
    nav = Navigator(_room(), NavConfig(move_base=MoveBaseConfig(controller_patience=0.5),
                                       costmap=CostmapConfig(obstacle_decay=0.0)))
    nav.set_goal(np.array([7.0, 2.0, 0.0]))
    # A ring of returns 0.35 m around the robot: nothing but turning in place is safe.
    angles = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    nav.on_scan(0.0, (3.0, 2.0, 0.0), angles, np.full(720, 0.35), 0.06, 10.0)
    robot, _ = _run(nav, (3.0, 2.0, 0.0), 60.0)
    assert [name for _, name in nav.stats.recoveries] == list(RECOVERIES)
    assert nav.state == "aborted"
    assert math.hypot(robot.x - 3.0, robot.y - 2.0) < 0.1
    assert nav.stats.recovery_counts() == {name: 1 for name in RECOVERIES}


def test_goal_must_be_finite():
    nav = Navigator(_room())
    with pytest.raises(Exception, match="finite"):
        nav.set_goal([1.0, math.nan, 0.0])


def test_a_via_point_counts_as_reached_once_passed():
    nav = Navigator(_room())
    nav.set_goal(np.array([6.0, 1.0, 0.0]), via=[[4.0, 3.0], [4.0, 1.0]])
    assert nav.command(0.0, np.array([1.0, 3.0, 0.0]), (0.0, 0.0))[2] == []
    # 0.57 m from (4, 3), beyond the line x = 4 square to the leg leading to it; (4, 1) not yet.
    assert nav.command(0.05, np.array([4.4, 2.6, 0.0]), (0.0, 0.0))[2] == [0]
    # 0.67 m from (4, 1) and nearer the goal (6, 1) than (4, 1) is: passed too.
    assert nav.command(0.1, np.array([4.6, 1.3, 0.0]), (0.0, 0.0))[2] == [1]
    assert nav.next_via == 2


def test_nav_config_from_yaml_sections_and_unknown_keys():
    from tagloc.errors import ConfigError
    from tagloc.planning.navigator import nav_config_from_mapping

    cfg = nav_config_from_mapping({"costmap": {"inflation_radius": 0.8, "footprint": [[0.3, 0.2], [-0.3, 0.2],
                                                                                      [-0.3, -0.2], [0.3, -0.2]]},
                                   "dwa": {"max_vel_x": 0.5}})
    assert cfg.costmap.inflation_radius == 0.8 and cfg.dwa.max_vel_x == 0.5
    assert cfg.costmap.inscribed_radius == pytest.approx(0.21)
    assert cfg.move_base == MoveBaseConfig()
    with pytest.raises(ConfigError, match="unknown parameter.*inflation_radiuss"):
        nav_config_from_mapping({"costmap": {"inflation_radiuss": 0.8}})
    with pytest.raises(ConfigError, match="unknown section"):
        nav_config_from_mapping({"local_costmap": {}})


def test_a_plan_turning_back_through_a_door_is_followed():
    # A wall across the room at y = 2 with a 1 m door at x in [3.5, 4.5]; the robot just below the
    # wall west of the door, the goal above it further west: the plan goes east, through the door,
    # and back west, and its end is nearer the robot through the wall than along the plan.
    grid = _room()
    row = int(2.0 / RES)
    grid.data[row, :int(3.5 / RES)] = 100
    grid.data[row, int(4.5 / RES):] = 100
    grid = OccupancyGrid(grid.data, RES)
    nav = Navigator(grid)
    goal = np.array([1.0, 3.0, math.pi])
    nav.set_goal(goal)
    robot, trace = _run(nav, (3.0, 1.5, 0.0), 40.0)
    # DWA on the stretch of the plan in line of sight goes through the door: along the plan that is
    # 1.1 + 1.5 + 3.2 m or so, in 12.4 s. (With the stretch to the window's edge, as before, the
    # robot turned in place below the wall for the whole 60 s tried, the goal's straight-line
    # distance pulling it into the wall.)
    assert nav.state == "arrived"
    assert len(trace) * 0.05 <= 20.0
    assert math.hypot(robot.x - goal[0], robot.y - goal[1]) <= nav.config.dwa.xy_goal_tolerance + 0.05
    assert nav.stats.recoveries == []
