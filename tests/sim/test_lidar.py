"""LiDAR ranges against analytic distances in a rectangular room."""

import math

import numpy as np
import pytest

from tagloc.errors import ConfigError
from tagloc.sim.lidar import Lidar, LidarConfig, lidar_preset
from tagloc.sim.world import world_from_mapping
from tests.maps.test_raycast_distance import analytic_room_range

XMAX, YMAX = 10.0, 6.0


def _room(doors=None, rooms=None):
    data = {"name": "room", "ceiling_height": 2.5, "outline": [[0, 0], [XMAX, 0], [XMAX, YMAX], [0, YMAX]]}
    if doors:
        data["doors"] = doors
    if rooms:
        data["rooms"] = rooms
    return world_from_mapping(data, "room")


def _analytic(x, y, angles):
    """Distance from (x, y) inside [0, XMAX] × [0, YMAX] to its boundary along each world angle."""
    return analytic_room_range(x, y, angles, XMAX, YMAX)


def test_presets():
    ust = lidar_preset("ust10lx")
    assert ust.num_beams == 1081
    assert math.degrees(ust.angle_max - ust.angle_min) == pytest.approx(270.0)
    assert (ust.range_min, ust.range_max, ust.rate_hz, ust.range_sigma) == (0.06, 10.0, 40.0, 0.015)
    rp = lidar_preset("rplidar_a1")
    assert rp.num_beams == 360 and rp.range_max == 12.0 and rp.rate_hz == 5.5
    with pytest.raises(ConfigError, match="unknown LiDAR preset 'sick'"):
        lidar_preset("sick")


def test_exact_ranges_match_the_analytic_room():
    cfg = LidarConfig(range_max=30.0, laser_x=0.2, laser_yaw=0.1)
    lidar = Lidar(cfg, _room())
    pose = np.array([3.0, 2.0, 0.7])
    laser = pose[:2] + 0.2 * np.array([math.cos(0.7), math.sin(0.7)])
    expected = _analytic(laser[0], laser[1], pose[2] + 0.1 + cfg.angles)
    np.testing.assert_allclose(lidar.true_ranges(pose), expected, rtol=0, atol=1e-9)


def test_noise_matches_sigma_and_max_range_is_inf():
    cfg = lidar_preset("ust10lx")
    lidar = Lidar(cfg, _room())
    rng = np.random.default_rng(11)
    pose = np.array([4.0, 3.0, -0.3])
    truth = _analytic(4.0, 3.0, pose[2] + cfg.angles)
    scans = np.array([lidar.scan(pose, rng) for _ in range(40)], float)
    finite = truth <= cfg.range_max
    resid = (scans[:, finite] - truth[finite]).ravel()
    n = resid.size
    assert abs(resid.mean()) < 4 * cfg.range_sigma / math.sqrt(n)
    assert resid.std() == pytest.approx(cfg.range_sigma, rel=4 / math.sqrt(2 * n) + 0.01)
    assert np.all(np.isinf(scans[:, ~finite]))


def test_dropouts_have_the_configured_rate():
    cfg = LidarConfig(dropout_prob=0.1)
    lidar = Lidar(cfg, _room())
    scans = np.array([lidar.scan([5.0, 3.0, 0.0], np.random.default_rng(k)) for k in range(20)])
    n = scans.size
    rate = np.isinf(scans).mean()
    assert abs(rate - 0.1) < 4 * math.sqrt(0.1 * 0.9 / n)


def test_glass_door_passes_beams_only_when_enabled():
    door = [{"name": "glass", "points": [[XMAX, 2.0], [XMAX, 4.0]], "glass": True}]
    room = [{"name": "lab", "points": [[XMAX, 0.0], [XMAX + 3.0, 0.0], [XMAX + 3.0, YMAX], [XMAX, YMAX]]}]
    world = _room(door, room)
    pose = [5.0, 3.0, 0.0]
    opaque = Lidar(LidarConfig(range_sigma=0.0), world).true_ranges(pose)
    clear = Lidar(LidarConfig(range_sigma=0.0, see_through_glass=True), world).true_ranges(pose)
    centre = 540
    assert opaque[centre] == pytest.approx(5.0, abs=1e-12)
    assert clear[centre] == pytest.approx(8.0, abs=1e-12)
    # Beams that miss the door (|tan| > 1/5) are unchanged.
    angles = LidarConfig().angles
    miss = np.abs(np.tan(angles)) > 1.0 / 5.0 + 1e-6
    np.testing.assert_array_equal(opaque[miss], clear[miss])


def test_people_are_circles_in_the_scan():
    lidar = Lidar(LidarConfig(range_sigma=0.0), _room())
    circles = np.array([[6.0, 3.0, 0.25]])
    r = lidar.true_ranges([2.0, 3.0, 0.0], circles)
    assert r[540] == pytest.approx(4.0 - 0.25, abs=1e-12)
    # The beam tangent to the circle: sin(a) = 0.25 / 4, just inside hits, just outside does not.
    a = LidarConfig().angles
    edge = math.asin(0.25 / 4.0)
    assert np.all(r[np.abs(a) < edge - 1e-3] < 4.0)
    outside = np.abs(a) > edge + 1e-3
    np.testing.assert_allclose(r[outside], _analytic(2.0, 3.0, a[outside]), atol=1e-9)
