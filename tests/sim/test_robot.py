"""Differential drive limits and the odometry error model, against closed-form values."""

import math

import numpy as np
import pytest

from tagloc.errors import ConfigError
from tagloc.sim.robot import DiffDriveRobot, RobotConfig, robot_preset

DT = 0.02


def _drive(cfg, v, w, seconds, rng=None, pose=(0.0, 0.0, 0.0)):
    robot = DiffDriveRobot(cfg, pose)
    rng = rng or np.random.default_rng(0)
    for _ in range(int(round(seconds / DT))):
        robot.step(v, w, DT, rng)
    return robot


def test_acceleration_and_velocity_limits():
    cfg = RobotConfig(acc_lim_x=1.0, acc_lim_theta=2.0, max_vel_theta=0.8)
    robot = _drive(cfg, 5.0, 5.0, 0.3)
    assert robot.v == pytest.approx(0.3)
    assert robot.w == pytest.approx(0.6)
    robot = _drive(cfg, 5.0, 5.0, 2.0)
    assert robot.v == pytest.approx(1.0) and robot.w == pytest.approx(0.8)


def test_exact_arc_and_perfect_odometry():
    cfg = RobotConfig(acc_lim_x=1e6, acc_lim_theta=1e6)
    robot = _drive(cfg, 0.5, 0.25, 4.0)
    # A circle of radius 2 m for 1 rad (after one step of instantaneous acceleration).
    r, theta = 2.0, 0.25 * (4.0 - DT / 2)
    assert robot.x == pytest.approx(r * math.sin(theta), abs=1e-9)
    assert robot.y == pytest.approx(r * (1 - math.cos(theta)), abs=1e-9)
    np.testing.assert_allclose(robot.base_in_odom, robot.base_in_world, atol=1e-12)


def test_radius_error_scales_distance_and_track_error_scales_rotation():
    cfg = RobotConfig(acc_lim_x=1e6, left_radius_error=0.02, right_radius_error=0.02)
    robot = _drive(cfg, 1.0, 0.0, 5.0)
    assert robot.base_in_odom[0] == pytest.approx(robot.x / 1.02, rel=1e-12)
    cfg = RobotConfig(acc_lim_theta=1e6, wheel_separation_error=0.05)
    robot = _drive(cfg, 0.0, 0.5, 2.0)
    assert robot.base_in_odom[2] == pytest.approx(robot.yaw * 1.05, rel=1e-9)


def test_slip_noise_grows_with_the_square_root_of_distance():
    # A wide track keeps the heading noise (var ∝ 1/track²) from adding to the x error.
    cfg = RobotConfig(acc_lim_x=1e6, slip_sigma=0.01, wheel_separation=20.0)
    rng = np.random.default_rng(77)
    errs = np.array([_drive(cfg, 1.0, 0.0, 4.0, rng).base_in_odom[0] - 4.0 for _ in range(150)])
    # Each wheel: var = sigma^2 * d; the mean of the two: var = sigma^2 * d / 2.
    expected = 0.01 * math.sqrt(4.0 / 2)
    assert errs.std() == pytest.approx(expected, rel=4 / math.sqrt(2 * len(errs)))


def test_presets():
    assert robot_preset("magni").max_vel_x == 1.0
    assert robot_preset("cheap").slip_sigma > 5 * robot_preset("magni").slip_sigma
    with pytest.raises(ConfigError, match="unknown robot preset 'tank'"):
        robot_preset("tank")
