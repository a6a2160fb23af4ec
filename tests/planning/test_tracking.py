"""People tracking from scans: detections against the circle geometry, velocities against the truth,
and DWA giving way to a person crossing its path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tagloc.planning.costmap import Costmap, CostmapConfig
from tagloc.planning.dwa import DWAPlanner, DWAPlannerConfig
from tagloc.planning.tracking import PeopleTracker, TrackerConfig, detect
from tagloc.sim.robot import DiffDriveRobot, RobotConfig
from tests.planning.test_dwa import _room


def _scan_of_circle(laser, centre, radius, angles):
    """Exact ranges from ``laser`` (2,) to one circle (inf where a beam misses)."""
    d = np.stack([np.cos(angles), np.sin(angles)], -1)
    oc = np.asarray(laser) - centre
    b = d @ oc
    disc = b * b - (oc @ oc - radius**2)
    r = -b - np.sqrt(np.maximum(disc, 0.0))
    return np.where((disc > 0) & (r > 0), r, np.inf)


def test_detection_recovers_the_centre_of_a_round_body():
    angles = np.linspace(-math.pi, math.pi, 1081, endpoint=False)
    laser, centre = np.array([0.0, 0.0]), np.array([3.0, 1.0])
    r = _scan_of_circle(laser, centre, 0.25, angles)
    ends = laser + np.stack([np.cos(angles), np.sin(angles)], -1) * np.where(np.isfinite(r), r, 0.0)[:, None]
    det = detect(laser, ends, np.isfinite(r), TrackerConfig())
    assert det.shape == (1, 3)
    # The visible arc is a little less than a half circle from 3.2 m: centre within 3 cm, radius within 2 cm.
    assert np.hypot(*(det[0, :2] - centre)) < 0.03
    assert det[0, 2] == pytest.approx(0.25, abs=0.02)


def test_tracker_measures_a_walking_velocity():
    rng = np.random.default_rng(3)
    tracker = PeopleTracker()
    v = np.array([0.8, -0.6])
    for k in range(40):  # 1 s at 40 Hz, 1 cm noise on the detection
        t = k / 40.0
        xy = np.array([2.0, 1.0]) + v * t + 0.01 * rng.standard_normal(2)
        tracker.update(t, [[*xy, 0.25]])
    tracks = tracker.predict(1.0)
    assert len(tracks) == 1
    assert np.hypot(*(tracks[0, 2:4] - v)) < 0.1
    assert np.hypot(*(tracks[0, :2] - (np.array([2.0, 1.0]) + v * 1.0))) < 0.05
    assert len(tracker.predict(1.0 + TrackerConfig().track_timeout + 0.1)) == 0


def test_dwa_gives_way_to_a_person_crossing_its_path():
    # The robot drives +x along y = 2 at 1 m/s; a person walks +y across x = 3 so that both would be
    # at (3, 2) at t = 2 s. Told the person's velocity, DWA lets them pass: the footprints never touch.
    cm = Costmap(_room(), CostmapConfig(width=6.0, height=4.0))
    plan = np.stack([np.linspace(1.0, 7.5, 131), np.full(131, 2.0)], axis=-1)
    planner = DWAPlanner(DWAPlannerConfig(), inscribed_radius=0.26)
    robot = DiffDriveRobot(RobotConfig(), (1.0, 2.0, 0.0))
    robot.v = 1.0
    rng = np.random.default_rng(0)
    person_v = np.array([0.0, 1.0])
    gaps, blind = [], []
    for step in range(120):
        t = step / 20.0
        person = np.array([3.0, 0.0]) + person_v * t
        gaps.append(math.hypot(robot.x - person[0], robot.y - person[1]) - 0.5)
        v, w, _ = planner.compute(robot.base_in_world, (robot.v, robot.w), cm.local(0.0, robot.base_in_world[:2]),
                                  plan, np.array([7.5, 2.0, 0.0]), people=np.array([[*person, *person_v, 0.25]]))
        for _ in range(10):
            robot.step(v, w, 0.005, rng)
    # It keeps people_margin less the centre's travel in one control period (0.05 s at up to 1 m/s).
    assert min(gaps) > planner.config.people_margin - 0.05
    assert robot.x > 5.0  # and goes on once they have passed (by t = 6 s)
    # Without the person's velocity (a person standing where first seen, as the costmap has them) it
    # would drive straight through the crossing point at full speed.
    robot = DiffDriveRobot(RobotConfig(), (1.0, 2.0, 0.0))
    robot.v = 1.0
    for step in range(40):
        person = np.array([3.0, 0.0]) + person_v * step / 20.0
        blind.append(math.hypot(robot.x - person[0], robot.y - person[1]) - 0.5)
        v, w, _ = planner.compute(robot.base_in_world, (robot.v, robot.w), cm.local(0.0, robot.base_in_world[:2]),
                                  plan, np.array([7.5, 2.0, 0.0]))
        for _ in range(10):
            robot.step(v, w, 0.005, rng)
    assert min(blind) < 0.0


def test_navigator_tracks_people_beyond_the_costmaps_obstacle_range():
    # A room 4 m × 8 m; the laser at (0.5, 2) sees a person walking at 1 m/s along y = 2 from 6 m
    # away, beyond obstacle_range (2.5 m) but within the tracker's max_range (6 m).
    from tagloc.planning.navigator import NavConfig, Navigator

    nav = Navigator(_room(), NavConfig())
    assert nav.config.costmap.obstacle_range < 5.0 <= nav.config.tracker.max_range
    angles = np.linspace(-math.pi, math.pi, 1081, endpoint=False)
    base = np.array([0.5, 2.0, 0.0])
    for k in range(20):  # 0.5 s at 40 Hz
        person = np.array([6.5 - k / 40.0, 2.0])
        nav.on_scan(k / 40.0, base, angles, _scan_of_circle(base[:2], person, 0.25, angles), 0.06, 10.0)
    tracks = nav.tracker.predict(19 / 40.0)
    assert len(tracks) == 1
    assert np.hypot(*(tracks[0, :2] - person)) < 0.05
    assert tracks[0, 2] < -0.5  # walking at the robot, already measured
