"""DWA: exact roll-outs, stopping before a wall, reaching a goal pose within tolerance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tagloc.maps.grid import OccupancyGrid
from tagloc.planning.costmap import Costmap, CostmapConfig
from tagloc.planning.dwa import DWAPlanner, DWAPlannerConfig, clearance_floor, point_to_polyline, rollout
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


def test_clearance_floor_keeps_the_inscribed_radius_from_an_obstacle_anywhere_in_its_cell():
    # One lethal cell (a post) spanning [1.0, 1.05)²; points on a 1 cm lattice around it. Every point
    # whose cell-centre distance passes the floor is at least the inscribed radius from the cell's
    # square; half the diagonal (the check before) lets points 2.5 cm nearer through.
    res = 0.05
    data = np.zeros((40, 40), np.int8)
    data[20, 20] = 100
    cm = Costmap(OccupancyGrid(data, res), CostmapConfig(robot_radius=0.25, footprint_padding=0.05,
                                                         width=2.0, height=2.0))
    r = cm.config.inscribed_radius
    assert clearance_floor(r, res) == pytest.approx(0.30 + 0.05 * math.sqrt(2.0))
    g = np.arange(0.1055, 1.9, 0.01)
    xy = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    _, dist = cm.local(0.0, (1.0, 1.0)).lookup(xy)
    exact = _clearance_to_cells(xy, np.array([(20, 20)]), res)
    assert exact[dist >= clearance_floor(r, res)].min() == pytest.approx(0.3219, abs=1e-3)
    assert exact[dist >= r + res / math.sqrt(2.0)].min() == pytest.approx(0.2751, abs=1e-3)


def _clearance_to_cells(xy, cells, res):
    """Distance (N,) [m] from each of the points ``xy`` (N, 2) to the nearest square of the grid cells
    ``cells`` (M, 2) (row, col)."""
    centres = (cells[:, ::-1] + 0.5) * res
    gap = np.maximum(np.abs(xy[:, None, :] - centres[None, :, :]) - res / 2, 0.0)
    return np.hypot(gap[..., 0], gap[..., 1]).min(axis=1)


@pytest.mark.parametrize("wall", ["straight", "diagonal"])
@pytest.mark.parametrize("error", [0.0, 0.04])
def test_padded_footprint_keeps_the_padding_from_a_wall_less_the_localization_error(wall, error):
    # A wall of cells (along y = 2 m, or a staircase along y = x), and a plan along it 0.28 m off its
    # face, nearer than the padded footprint may go. Steering from an estimate `error` off the truth
    # away from the wall (it believes itself farther), the true footprint (0.25 m) keeps at least
    # footprint_padding − error from every wall cell, and no more than a cell's diagonal more at each end.
    padding, res = 0.05, 0.05
    data = np.zeros((160, 160), np.int8)
    data[[0, -1], :] = data[:, [0, -1]] = 100
    if wall == "straight":
        cells = np.array([(40, c) for c in range(1, 159)])
        normal = np.array([0.0, -1.0])  # from the wall towards the robot
        start, end = np.array([0.5, 2.0 - 0.28]), np.array([7.5, 2.0 - 0.28])
    else:
        cells = np.array([(k, k) for k in range(1, 159)])
        normal = np.array([1.0, -1.0]) / math.sqrt(2.0)
        face = res / math.sqrt(2.0)  # the staircase's corners, off the line through its cell centres
        start, end = np.array([1.0, 1.0]) + (face + 0.28) * normal, np.array([7.0, 7.0]) + (face + 0.28) * normal
    data[cells[:, 0], cells[:, 1]] = 100
    cm = Costmap(OccupancyGrid(data, res),
                 CostmapConfig(robot_radius=0.25, footprint_padding=padding, width=4.0, height=4.0))
    plan = start + np.linspace(0.0, 1.0, 141)[:, None] * (end - start)
    heading = math.atan2(*(end - start)[::-1])
    planner = DWAPlanner(DWAPlannerConfig(), inscribed_radius=cm.config.inscribed_radius)
    pose = (*(start + 0.3 * normal), heading)
    _, _, xy = _drive(planner, cm, plan, np.array([*end, heading]), pose, 8.0, bias=(*(error * normal), 0.0))
    clearance = float(_clearance_to_cells(xy[::5], cells, res).min()) - 0.25
    assert clearance >= padding - error
    assert clearance <= padding - error + 2 * res * math.sqrt(2.0)
    assert np.hypot(*(xy[-1] - start)) > 5.0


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


def test_dwa_creeps_to_a_goal_just_beyond_the_tolerance_before_a_wall():
    # At rest 0.15 m short of the goal (xy_goal_tolerance 0.1 m), facing it, a wall 0.45 m beyond it
    # (the bench's goals keep 0.45 m from walls). The next sample above rest, 0.2 m/s for sim_time,
    # ends 0.32 m ahead, within the padded footprint's floor of the wall; the creeping one at
    # min_vel_trans (0.1 m/s) ends 0.165 m ahead. Without it the robot turned in place for good.
    cfg = DWAPlannerConfig()
    grid = _room(wall_x=2.45)
    cm = Costmap(grid, CostmapConfig(robot_radius=0.25, footprint_padding=0.05, width=4.0, height=4.0))
    planner = DWAPlanner(cfg, inscribed_radius=cm.config.inscribed_radius)
    goal = np.array([2.0, 2.0, 0.0])
    plan = np.stack([np.linspace(1.85, 2.0, 4), np.full(4, 2.0)], axis=-1)
    robot, statuses, _ = _drive(planner, cm, plan, goal, (1.85, 2.0, 0.0), 5.0)
    assert statuses[-1] == "arrived" and len(statuses) <= 2.0 * 20
    assert math.hypot(robot.x - 2.0, robot.y - 2.0) <= cfg.xy_goal_tolerance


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
