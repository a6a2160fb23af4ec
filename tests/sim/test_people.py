"""Pedestrians stay in the corridors, walk at their speed and follow the seed."""

import numpy as np
import pytest

from tagloc.errors import ConfigError
from tagloc.sim.people import STAND_CLEARANCE, People, PeopleConfig
from tagloc.sim.world import load_world, world_from_mapping


def _walk(world, seed, steps=600, dt=0.1):
    people = People(PeopleConfig(count=12, speed=1.1, speed_sigma=0.2), world, np.random.default_rng(seed))
    track = []
    for _ in range(steps):
        people.advance(dt)
        track.append(people.circles().copy())
    return people, np.array(track)


def test_people_stay_inside_and_walk_at_their_speed():
    world = load_world("cedri")
    people, track = _walk(world, 12)
    xy = track[..., :2]
    assert world.contains(xy.reshape(-1, 2)).all()
    assert (world.clearance(xy.reshape(-1, 2)) - 0.25).min() > 0.0
    step = np.linalg.norm(np.diff(xy, axis=0), axis=-1)
    # Continuous paths: at most the speed along the edge plus the easing of the 0.5 m offset over 1 m.
    assert np.all(step <= people.speed * 0.1 * np.hypot(1.0, 0.5) + 1e-9)
    assert 1.0 - 1e-9 <= np.median(step / (people.speed * 0.1)) <= np.hypot(1.0, 0.5)
    # They spread over the building rather than staying put.
    assert np.ptp(xy[..., 0]) > 15 and np.ptp(xy[..., 1]) > 10


def test_people_follow_the_seed_whatever_the_sampling():
    world = load_world("cedri")
    _, a = _walk(world, 5, steps=300, dt=0.1)
    people = People(PeopleConfig(count=12, speed=1.1, speed_sigma=0.2), world, np.random.default_rng(5))
    for _ in range(30):
        people.advance(1.0)
        people.circles()
    np.testing.assert_allclose(people.circles(), a[-1], atol=1e-9)


def test_people_need_a_waypoint_graph():
    room = world_from_mapping({"name": "r", "ceiling_height": 2.5, "outline": [[0, 0], [4, 0], [4, 4], [0, 4]]})
    assert len(People(PeopleConfig(), room, np.random.default_rng(0)).circles()) == 0
    with pytest.raises(ConfigError, match="no waypoint graph for people"):
        People(PeopleConfig(count=2), room, np.random.default_rng(0))


def test_standing_people_stand_in_the_corridors_and_move_nobody_else():
    world = load_world("cedri")
    start = np.array([5.0, 0.0])
    walkers = People(PeopleConfig(count=6), world, np.random.default_rng(9), avoid_xy=start)
    both = People(PeopleConfig(count=6, standing=20), world, np.random.default_rng(9), avoid_xy=start)
    for p in (walkers, both):
        p.advance(7.0)
    np.testing.assert_array_equal(both.circles()[:6], walkers.circles())
    still = both.circles()[6:]
    assert still.shape == (20, 3)
    both.advance(3.0)
    np.testing.assert_array_equal(both.circles()[6:], still)
    # Inside, off the walls by their radius, away from the start, and spread across the corridors'
    # width (some on the centre line a robot drives, some off it).
    assert (world.clearance(still[:, :2]) - 0.25).min() > 0.0
    assert np.hypot(*(still[:, :2] - start).T).min() >= 3.0
    graph = world.waypoints
    seg_a, seg_b = graph.poses[graph.edges[:, 0], :2], graph.poses[graph.edges[:, 1], :2]
    d = seg_b - seg_a
    t = np.clip(np.einsum("kij,ij->ki", still[:, None, :2] - seg_a, d) / np.einsum("ij,ij->i", d, d), 0, 1)
    off = np.min(np.linalg.norm(still[:, None, :2] - seg_a - t[..., None] * d, axis=-1), axis=1)
    assert off.min() < 0.15 and off.max() > 0.3


def test_nobody_stands_in_or_just_in_front_of_a_door():
    # 200 people standing in cedri; the narrow stretches recomputed here, every <= 5 mm of the edges.
    world = load_world("cedri")
    ends = world.waypoints.poses[world.waypoints.edges, :2]
    pts = (ends[:, None, 0] + np.linspace(0.0, 1.0, 1000)[None, :, None] * (ends[:, None, 1] - ends[:, None, 0]))
    pts = pts.reshape(-1, 2)
    narrow = pts[world.clearance(pts) < STAND_CLEARANCE]
    # Among them the narrow door into the side hallway (its jambs at y = -1.25, x = 19.15 and 20.15).
    assert np.any((np.abs(narrow[:, 1] + 1.25) < 0.01) & (narrow[:, 0] > 19.15) & (narrow[:, 0] < 20.15))
    still = People(PeopleConfig(standing=200), world, np.random.default_rng(9), avoid_xy=(5.0, 0.0)).standing
    gap = np.min(np.hypot(*(still[:, None] - narrow[None]).transpose(2, 0, 1)), axis=1)
    # At least STAND_CLEARANCE from every narrow stretch, less half the 5 cm spacing of the points the
    # simulator tests. (Checking only the centre line next to each person, as before, let 65 of these
    # 200 stand nearer, one 0.03 m from a narrow stretch.)
    assert gap.min() >= STAND_CLEARANCE - 0.025


def _corridor(width):
    return world_from_mapping({
        "name": "corridor", "ceiling_height": 2.5, "outline": [[0, 0], [20, 0], [20, width], [0, width]],
        "waypoints": {"nodes": [{"id": 0, "pose": [1.0, width / 2, 0.0]}, {"id": 1, "pose": [19.0, width / 2, 0.0]}],
                      "edges": [[0, 1]]}})


def _walk_at_robot(world, reactive, robot_xy, seconds=20.0, dt=0.02):
    """One walker from x = 3 m towards node 1, a robot (radius 0.25 m) at rest at ``robot_xy``: the gaps
    (K,) [m] between the two circles, and the walker's x (K,) [m]."""
    people = People(PeopleConfig(count=1, speed=1.2, speed_sigma=0.0, reactive=reactive), world,
                    np.random.default_rng(0), avoid_xy=(30.0, 30.0))
    # Walking east along y = width / 2 - 0.5 (side +1 is to the right of the walking direction).
    people.a[0], people.b[0], people.s[0], people.side[0] = 0, 1, 2.0, 1.0
    robot = (*robot_xy, 0.25)
    gaps, xs = [], []
    for _ in range(int(seconds / dt)):
        people.advance(dt, robot)
        c = people.circles()[0]
        gaps.append(np.hypot(c[0] - robot[0], c[1] - robot[1]) - c[2] - robot[2])
        xs.append(c[0])
    return np.array(gaps), np.array(xs)


def test_blind_people_walk_into_a_robot_at_rest():
    gaps, xs = _walk_at_robot(_corridor(2.5), False, (10.0, 1.25 - 0.5))
    assert gaps.min() < -0.3 and xs.max() > 15.0


def test_reactive_people_step_aside_for_a_robot_at_rest_and_walk_past():
    cfg = PeopleConfig()
    # The robot in the walker's lane, and on the corridor's centre line.
    for lane_y in (1.25 - 0.5, 1.25):
        gaps, xs = _walk_at_robot(_corridor(2.5), True, (10.0, lane_y))
        # Never nearer than the passing margin (less one step of walking), and past the robot in the end.
        assert gaps.min() >= min(cfg.stop_gap, cfg.pass_margin) - 1.2 * 0.02
        assert gaps.min() < 1.0
        assert xs.max() > 15.0


def test_reactive_people_stop_short_of_a_robot_they_cannot_pass_and_turn_back():
    cfg = PeopleConfig()
    gaps, xs = _walk_at_robot(_corridor(1.2), True, (10.0, 0.6), seconds=20.0)
    assert cfg.stop_gap - 0.03 <= gaps.min() <= cfg.stop_gap + 0.05
    # Stood, then after `patience` walked back the way they came.
    stood = np.flatnonzero(np.abs(np.diff(xs)) < 0.1 * 1.2 * 0.02)
    assert len(stood) * 0.02 >= cfg.patience - 0.1
    assert xs[-1] < xs.max() - 3.0
