"""Wheel odometry's travel in the SLAM graph (``odometry_travel_sigma``, ``odometry_track``; docs/slam.md,
*Markers in the graph*): where the scans and the wheels disagree along the track, the graph follows the wheels."""

import numpy as np

from tagloc.geometry import relative
from tagloc.slam import run_slam
from tagloc.slam.config import SlamConfig
from tests.slam.synthetic import ranges_at

ANGLES = np.radians(np.arange(-135.0, 135.01, 1.0))


def _path_length(poses):
    return float(np.hypot(*np.diff(poses[:, :2], axis=0).T).sum())


def test_travel_edges_take_the_length_of_the_track_from_the_wheels():
    # A lap of the synthetic room, the LiDAR reading 1 % long (a range-scale error): the scans then match a
    # room 1 % larger, and the trajectory grows with it. Exact wheel odometry says how far the robot went.
    t = np.linspace(0.0, 1.0, 240)
    truth = np.column_stack([5.0 + 3.3 * np.cos(2 * np.pi * t), 3.0 + 1.8 * np.sin(2 * np.pi * t), np.zeros(len(t))])
    truth[:, 2] = np.arctan2(np.gradient(truth[:, 1]), np.gradient(truth[:, 0]))
    odom = relative(np.array([0.3, -0.2, 0.1]), truth)
    ranges = 1.01 * np.array([ranges_at(p, ANGLES) for p in truth])
    times = np.arange(len(truth), dtype=float)
    plain = run_slam(times, ranges, ANGLES, ranges < 30.0, odom, config=SlamConfig(motion_filter_max_distance=0.05))
    wheels = run_slam(times, ranges, ANGLES, ranges < 30.0, odom,
                      config=SlamConfig(motion_filter_max_distance=0.05, odometry_travel_sigma=0.0014,
                                        odometry_track=0.33))
    assert wheels.stats["constraints"] - plain.stats["constraints"] == wheels.stats["nodes"] - 1
    scans_only = _path_length(plain.poses[plain.node_scans]) / _path_length(truth[plain.node_scans]) - 1
    with_wheels = _path_length(wheels.poses[wheels.node_scans]) / _path_length(truth[wheels.node_scans]) - 1
    assert scans_only > 0.005  # the LiDAR's scale
    assert abs(with_wheels) < 0.1 * scans_only  # +1.1 % against +0.05 %
    # And the lap, fitted rigidly onto the truth, is closer to it than the scans' 1 % larger one (1.8 against 4.6 cm).
    fit_plain = _rigid_fit_error(plain.poses[plain.node_scans], truth[plain.node_scans])
    fit_wheels = _rigid_fit_error(wheels.poses[wheels.node_scans], truth[wheels.node_scans])
    assert fit_wheels < 0.5 * fit_plain


def _rigid_fit_error(poses, truth):
    """Largest position error [m] of ``poses`` (N, 3) after the least-squares rigid fit onto ``truth``."""
    p, q = poses[:, :2] - poses[:, :2].mean(axis=0), truth[:, :2] - truth[:, :2].mean(axis=0)
    u, _, vt = np.linalg.svd(p.T @ q)
    rot = (u @ vt).T
    return float(np.max(np.hypot(*(p @ rot.T - q).T)))
