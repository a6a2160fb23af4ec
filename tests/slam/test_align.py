import math

import numpy as np
import pytest

from tagloc.errors import InputError
from tagloc.geometry import compose, inverse, wrap_angle
from tagloc.maps import OccupancyGrid
from tagloc.slam.align import align_to_markers, transform_grid

DATABASE = {0: (0.0, 0.0, 2.8), 1: (4.0, 0.5, 2.8), 2: (8.0, -0.5, 2.8), 3: (12.0, 0.0, 2.8), 4: (19.5, -6.0, 2.8)}


def _sightings(slam_in_markers, rng, noise, per_marker=(3, 8, 1, 5, 4)):
    markers_in_slam = inverse(slam_in_markers)
    ids, xy = [], []
    for (i, p), n in zip(DATABASE.items(), per_marker, strict=True):
        q = compose(markers_in_slam, np.array([p[0], p[1], 0.0]))[:2]
        ids += [i] * n
        xy.append(q + rng.normal(scale=noise, size=(n, 2)))
    return np.array(ids), np.concatenate(xy)


def test_recovers_transform_exactly_without_noise():
    truth = np.array([1.7, -2.2, math.radians(4.0)])
    ids, xy = _sightings(truth, np.random.default_rng(3), 0.0)
    res = align_to_markers(ids, xy, DATABASE)
    np.testing.assert_allclose(res.slam_in_markers[:2], truth[:2], atol=1e-9)
    assert wrap_angle(res.slam_in_markers[2] - truth[2]) == pytest.approx(0.0, abs=1e-12)
    assert res.rms_residual < 1e-9
    assert res.marker_ids == (0, 1, 2, 3, 4) and list(res.sightings) == [3, 8, 1, 5, 4]
    marker0 = compose(res.slam_in_markers, np.append(xy[0], 0.0))
    assert np.hypot(*marker0[:2]) < 1e-9  # marker 0 is the origin after alignment


def test_noisy_sightings_and_unknown_ids():
    truth = np.array([-0.4, 0.9, math.radians(-2.5)])
    rng = np.random.default_rng(21)
    ids, xy = _sightings(truth, rng, 0.03, per_marker=(40, 40, 40, 40, 40))
    ids = np.append(ids, 99)  # not in the database: ignored
    xy = np.vstack([xy, [50.0, 50.0]])
    res = align_to_markers(ids, xy, DATABASE)
    # each mean has std 0.03/sqrt(40) ≈ 5 mm per axis
    assert np.hypot(*(res.slam_in_markers[:2] - truth[:2])) < 0.015
    assert abs(res.slam_in_markers[2] - truth[2]) < math.radians(0.15)
    assert 99 not in res.marker_ids
    assert res.rms_residual < 0.015


def test_needs_two_known_markers():
    with pytest.raises(InputError, match="at least 2 known markers"):
        align_to_markers([0, 0, 7], [[0, 0], [0.1, 0], [3, 3]], DATABASE)
    with pytest.raises(InputError, match="finite"):
        align_to_markers([0, 1], [[0, np.nan], [1, 1]], DATABASE)


def test_transform_grid_moves_cells():
    data = np.zeros((40, 60), np.int8)
    data[10, 20] = 100
    grid = OccupancyGrid(data, 0.1, (-1.0, 2.0, 0.0))
    centre = grid.cell_to_world(10, 20)
    pose = np.array([3.0, -1.0, math.radians(30.0)])
    moved = transform_grid(grid, pose)
    assert moved.origin[2] == 0.0
    rows, cols = np.nonzero(moved.occupied)
    got = moved.cell_to_world(rows, cols)
    want = compose(pose, np.append(centre, 0.0))[:2]
    assert np.min(np.hypot(*(got - want).T)) < 0.1
    assert np.all(np.hypot(*(got - want).T) < 0.15)
    assert moved.free.sum() == pytest.approx(grid.free.sum(), rel=0.02)
