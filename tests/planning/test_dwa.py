"""DWA: exact roll-outs, stopping before a wall, reaching a goal pose within tolerance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tagloc.maps.grid import OccupancyGrid
from tagloc.planning.costmap import Costmap, CostmapConfig
from tagloc.planning.dwa import DWAPlanner, DWAPlannerConfig, point_to_polyline, rollout
from tagloc.sim.robot import DiffDriveRobot, RobotConfig, robot_preset


def test_rollout_is_exact_on_lines_and_circles():
    traj = rollout((1.0, 2.0, math.pi / 2), [0.5, 1.0], [0.0, 1.0], [1.0, math.pi])
    assert traj[0, 0] == pytest.approx([1.0, 2.5, math.pi / 2])
    # A unit circle turning left from heading +y: after half a turn, 2 m to the -x side.
    assert traj[1, 1, :2] == pytest.approx([-1.0, 2.0], abs=1e-12)


def test_ramped_rollout_brakes_at_the_acceleration_limit():
    # From 1 m/s, braking to 0 at 1 m/s²: 0.5 m in 1 s, then at rest.
    times = np.arange(1, 41) * 0.05
    traj = rollout((0.0, 0.0, 0.0), [0.0], [0.0], times, twist=(1.0, 0.0), acc=(1.0, 2.0))
    assert traj[0, 19, 0] == pytest.approx(0.5, abs=1e-12)
    assert traj[0, -1, 0] == pytest.approx(0.5, abs=1e-12)
    # Spinning up from rest to 1 rad/s at 2 rad/s²: 0.25 rad after 0.5 s, then 1 rad/s.
    spin = rollout((0.0, 0.0, 0.0), [0.0], [1.0], times, twist=(0.0, 0.0), acc=(1.0, 2.0))
    assert spin[0, 9, 2] == pytest.approx(0.25, abs=1e-12)
    assert spin[0, 19, 2] == pytest.approx(0.75, abs=1e-12)


def test_point_to_polyline_distances():
    path = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    pts = np.array([[1.0, 0.5], [3.0, 1.0], [-1.0, 0.0], [2.0, 3.0]])
    assert point_to_polyline(pts, path) == pytest.approx([0.5, 1.0, 1.0, 1.0])
    assert point_to_polyline(pts[:1], path[:1]) == pytest.approx([math.hypot(1.0, 0.5)])


def _room(wall_x=None, size=(4.0, 8.0), res=0.05):
    h, w = int(size[0] / res), int(size[1] / res)
    data = np.zeros((h, w), np.int8)
    data[[0, -1], :] = 100
    data[:, [0, -1]] = 100
    if wall_x is not None:
        data[:, int(wall_x / res)] = 100
    return OccupancyGrid(data, res)


def _drive(planner, costmap, plan, goal, pose, seconds, bias=(0.0, 0.0, 0.0)):
    """Drive for ``seconds``, steering from the true pose plus ``bias`` (3,) (a localization error);
    returns the robot, the statuses and the true positions (N, 2) at every physics step."""
    robot = DiffDriveRobot(RobotConfig(), pose)
    rng = np.random.default_rng(0)
    statuses, xy = [], []
    for _ in range(int(seconds * 20)):
        believed = robot.base_in_world + np.asarray(bias)
        local = costmap.local(0.0, believed[:2])
        v, w, status = planner.compute(believed, (robot.v, robot.w), local, plan, goal)
        statuses.append(status)
        for _ in range(10):
            robot.step(v, w, 0.005, rng)
            xy.append((robot.x, robot.y))
        if status == "arrived":
            break
    return robot, statuses, np.array(xy)


def test_dwa_stops_before_a_wall_across_the_path():
    grid = _room(wall_x=4.0)
    cm = Costmap(grid, CostmapConfig(width=4.0, height=4.0))
    plan = np.stack([np.linspace(0.5, 7.5, 141), np.full(141, 2.0)], axis=-1)
    planner = DWAPlanner(DWAPlannerConfig(), inscribed_radius=0.25)
    robot, statuses, xy = _drive(planner, cm, plan, np.array([7.5, 2.0, 0.0]), (0.5, 2.0, 0.0), 12.0)
    xs = xy[:, 0]
    # The wall's cells span x in [4.0, 4.05): no point of a trajectory comes within the inscribed
    # radius of them, wherever in its cell the point lies.
    assert xs.max() <= 4.0 - 0.25
    assert xs.max() > 3.0
    # Blocked head-on, it ends creeping (at most min_vel_trans) along the wall, never toward it.
    assert "blocked" in statuses or abs(robot.v) <= planner.config.min_vel_trans + 1e-9
    assert abs(robot.v * math.cos(robot.yaw)) <= planner.config.min_vel_trans + 1e-9
    assert cm.local(0.0, robot.base_in_world[:2]).lookup(robot.base_in_world[:2])[1] >= 0.25


@pytest.mark.parametrize("error", [0.0, 0.04])
def test_padded_footprint_keeps_the_padding_from_a_wall_less_the_localization_error(error):
    # A wall's cells span y in [2.0, 2.05); the plan runs along it 0.28 m below its face, nearer than
    # the padded footprint may go. Steering from an estimate `error` below the truth (the robot
    # believes itself farther from the wall), the true footprint (0.25 m) keeps at least
    # footprint_padding − error from the face, and no more than a cell's diagonal more at each end.
    padding, res = 0.05, 0.05
    data = np.zeros((80, 160), np.int8)
    data[[0, -1], :] = data[:, [0, -1]] = 100
    data[int(2.0 / res), :] = 100
    cm = Costmap(OccupancyGrid(data, res),
                 CostmapConfig(robot_radius=0.25, footprint_padding=padding, width=4.0, height=4.0))
    plan = np.stack([np.linspace(0.5, 7.5, 141), np.full(141, 2.0 - 0.28)], axis=-1)
    planner = DWAPlanner(DWAPlannerConfig(), inscribed_radius=cm.config.inscribed_radius)
    _, _, xy = _drive(planner, cm, plan, np.array([7.5, 1.72, 0.0]), (0.5, 1.5, 0.0), 8.0, bias=(0.0, -error, 0.0))
    clearance = 2.0 - xy[:, 1].max() - 0.25
    assert clearance >= padding - error
    assert clearance <= padding - error + 2 * res * math.sqrt(2.0)
    assert xy[:, 0].max() > 6.0


def test_dwa_reaches_a_goal_pose_within_both_tolerances():
    grid = _room()
    cm = Costmap(grid, CostmapConfig(width=6.0, height=4.0))
    plan = np.stack([np.linspace(1.0, 5.0, 81), np.full(81, 2.0)], axis=-1)
    cfg = DWAPlannerConfig()
    planner = DWAPlanner(cfg, inscribed_radius=0.25)
    goal = np.array([5.0, 2.0, math.pi / 2])
    robot, statuses, _ = _drive(planner, cm, plan, goal, (1.0, 2.0, -math.pi / 2), 20.0)
    assert statuses[-1] == "arrived"
    assert math.hypot(robot.x - 5.0, robot.y - 2.0) <= cfg.xy_goal_tolerance + 0.05
    assert abs((robot.yaw - goal[2] + math.pi) % (2 * math.pi) - math.pi) <= cfg.yaw_goal_tolerance


def test_oscillation_ban_forbids_turning_back_in_place():
    planner = DWAPlanner(DWAPlannerConfig(), 0.25)
    planner._update_oscillation((0.0, 0.0, 0.0), 0.0, 0.5)
    planner._update_oscillation((0.0, 0.0, 0.01), 0.0, -0.5)
    assert planner._osc_ban == 1.0  # only positive turns in place until the robot moves or turns
    planner._update_oscillation((0.1, 0.0, 0.01), 0.3, 0.0)  # moved 0.1 m > oscillation_reset_dist
    assert planner._osc_ban == 0.0


def test_turning_to_the_goal_yaw_on_noisy_odometry_takes_the_analytic_time():
    # At the goal, a quarter turn to go, the twist read from the Magni's odometry, which is noisy
    # while turning in place (slip std 2 mm·sqrt(d) per wheel, 0.2 mm per 5 ms tick: a few cm/s).
    cfg = DWAPlannerConfig()
    planner = DWAPlanner(cfg, inscribed_radius=0.25)
    cm = Costmap(_room(), CostmapConfig(width=4.0, height=4.0))
    goal = np.array([2.0, 2.0, math.pi / 2])
    robot = DiffDriveRobot(robot_preset("magni"), (2.0, 2.0, 0.0))
    rng = np.random.default_rng(3)
    t, status = 0.0, ""
    while status != "arrived" and t < 20.0:
        local = cm.local(0.0, robot.base_in_world[:2])
        v, w, status = planner.compute(robot.base_in_world, robot.odom_twist, local, goal[None, :2], goal)
        for _ in range(10):
            robot.step(v, w, 0.005, rng)
        t += 0.05
    # Up to 1 rad/s at 2 rad/s² and down again: pi/2 / 1 + 1 / 2 = 2.07 s, plus a control period per
    # phase. (Braking again whenever the odometry's noisy speed exceeded 1 mm/s, as before ROS's
    # stopped thresholds and rotating latch, took 15.3 s.)
    assert status == "arrived"
    assert t <= math.pi / 2 + 0.5 + 0.3
    assert abs((robot.yaw - goal[2] + math.pi) % (2 * math.pi) - math.pi) <= cfg.yaw_goal_tolerance
