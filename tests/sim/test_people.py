"""Pedestrians stay in the corridors, walk at their speed and follow the seed."""

import numpy as np
import pytest

from tagloc.errors import ConfigError
from tagloc.sim.people import People, PeopleConfig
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
