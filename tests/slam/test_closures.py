import math

import numpy as np

from tagloc.geometry import compose
from tagloc.slam.closures import (
    WALL_PROBABILITY,
    max_clique,
    pairwise_consistent,
    see_through_fraction,
    within_drift,
)
from tests.slam.test_matching import CORNER, RES, _grid, _points


def test_see_through_fraction_is_zero_at_the_true_pose_and_large_off_it():
    grid = _grid(5)
    pose = np.array([5.0, 3.0, 0.4])
    pts = _points(pose)
    at = np.array([pose[0] - CORNER[0], pose[1] - CORNER[1], pose[2]])
    true = see_through_fraction(grid.prob, pts, at, RES, WALL_PROBABILITY, 0.3)
    # The same scan 0.6 m to the side: many rays now end beyond a wall of the room or the box.
    off = see_through_fraction(grid.prob, pts, at + [0.0, 0.6, 0.0], RES, WALL_PROBABILITY, 0.3)
    assert true < 0.02
    assert off > 0.2


def test_see_through_fraction_counts_blocked_beams_exactly():
    prob = np.full((40, 40), 0.1, np.float32)
    prob[:, 20] = 0.9  # a wall at x in [1.0, 1.05) m
    pts = np.array([[1.5, 0.0], [0.8, 0.0], [0.0, 1.5], [1.5, 0.3]])  # two beyond the wall, two not
    frac = see_through_fraction(prob, pts, np.array([0.3, 1.0, 0.0]), 0.05, WALL_PROBABILITY, 0.3)
    assert frac == 0.5
    # A margin longer than the overshoot ignores the wall the beams end in.
    assert see_through_fraction(prob, pts, np.array([0.3, 1.0, 0.0]), 0.05, WALL_PROBABILITY, 1.0) == 0.0


def test_within_drift_grows_with_distance():
    assert within_drift([0.9, 0.0, 0.0], 0.0, 1.0, 0.1, 0.05, 0.01)
    assert not within_drift([1.2, 0.0, 0.0], 0.0, 1.0, 0.1, 0.05, 0.01)
    assert within_drift([1.2, 0.0, 0.0], 5.0, 1.0, 0.1, 0.05, 0.01)
    assert not within_drift([0.0, 0.0, 0.2], 5.0, 1.0, 0.1, 0.05, 0.01)
    assert within_drift([0.0, 0.0, -0.2 + 2 * math.pi], 11.0, 1.0, 0.1, 0.05, 0.01)


def test_max_clique():
    adj = np.eye(6, dtype=bool)
    for i, j in [(0, 1), (0, 2), (1, 2), (2, 3), (3, 4), (1, 3), (0, 3), (4, 5)]:
        adj[i, j] = adj[j, i] = True
    assert max_clique(adj) == [0, 1, 2, 3]
    assert max_clique(np.eye(3, dtype=bool)) in ([0], [1], [2])


def test_pairwise_consistency_rejects_the_closure_that_disagrees():
    rng = np.random.default_rng(4)
    truth = np.column_stack([np.linspace(0, 4, 5), np.zeros(5), np.zeros(5)])
    drift = np.array([0.4, -0.3, 0.05])  # the current estimate is off by the same drift at each node
    estimated = compose(drift, truth)
    implied = truth + rng.normal(scale=[0.01, 0.01, 0.002], size=truth.shape)
    implied[3] += [0.0, 0.8, 0.0]  # a false closure: 0.8 m off sideways
    travel = np.column_stack([truth[:, 0], np.zeros(5)])

    def bound(d, dist):
        return within_drift(d, dist, 0.3, math.radians(2), 0.05, math.radians(0.2))

    ok = pairwise_consistent(implied, estimated, travel, bound)
    assert ok.sum(axis=1).tolist() == [4, 4, 4, 1, 4]
    assert max_clique(ok) == [0, 1, 2, 4]
