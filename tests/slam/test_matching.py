import math

import numpy as np
import pytest

from tagloc.slam.grid import ProbabilityGrid
from tagloc.slam.matching import branch_and_bound, correlative_search, precompute_grids, refine
from tests.slam.synthetic import ranges_at

ANGLES = np.radians(np.arange(-90.0, 90.0, 1.0))
RES = 0.05
CORNER = np.array([-1.013, -0.988])  # walls off the cell boundaries


def _points(pose):
    r = ranges_at(pose, ANGLES)
    return np.column_stack([r * np.cos(ANGLES), r * np.sin(ANGLES)])


def _grid(seed):
    """Submap in the world frame (corner at CORNER) from 20 scans at random free poses."""
    rng = np.random.default_rng(seed)
    poses = np.column_stack([rng.uniform(4, 9, 20), rng.uniform(0.5, 5.5, 20), rng.uniform(-np.pi, np.pi, 20)])
    g = ProbabilityGrid(CORNER, (160, 240), RES, hit_probability=0.65, miss_probability=0.45)
    for pose in poses:
        c, s = math.cos(pose[2]), math.sin(pose[2])
        hits = _points(pose) @ np.array([[c, s], [-s, c]]) + pose[:2]
        g.insert(pose[:2], hits, np.zeros((0, 2)))
    return g


def test_grid_update_model():
    g = ProbabilityGrid((0.0, 0.0), (10, 10), 1.0, hit_probability=0.6, miss_probability=0.4)
    g.insert(np.array([0.5, 0.5]), np.array([[5.5, 0.5]]), np.zeros((0, 2)))
    g.insert(np.array([0.5, 0.5]), np.array([[5.5, 0.5]]), np.zeros((0, 2)))
    odds = lambda p: p / (1 - p)  # noqa: E731
    assert g.prob[0, 5] == pytest.approx(odds(0.6) ** 2 / (1 + odds(0.6) ** 2), rel=1e-5)
    assert g.prob[0, 2] == pytest.approx(odds(0.4) ** 2 / (1 + odds(0.4) ** 2), rel=1e-5)
    assert g.prob[0, 6] == pytest.approx(0.1) and g.stamp[0, 6] == -1
    occ = g.occupancy()
    assert occ[0, 5] == round(100 * 0.6923, 0) and occ[0, 6] == -1


def test_local_search_and_refine_recover_known_offset():
    ref = np.array([5.0, 3.0, 0.2])
    g = _grid(1)
    true = ref + np.array([0.083, -0.061, math.radians(3.3)])
    pts = _points(true)
    guess = ref - [*CORNER, 0.0]  # start at the reference pose, in the grid frame
    best, score = correlative_search(g.prob, pts, guess, RES, 0.15, math.radians(6), math.radians(0.5), 0.0, 0.0)
    assert score > 0.5
    pose, _ = refine(g.prob, pts, best, best, RES, 1.0, 1e-3, 1e-3, 30, 0.1)
    pose[:2] += CORNER
    assert np.hypot(*(pose[:2] - true[:2])) < 0.025  # half a cell; the CSM start was 0.1 m, 3.3° off
    assert abs(pose[2] - true[2]) < math.radians(0.2)


def test_branch_and_bound_equals_exhaustive_search_in_large_window():
    ref = np.array([4.0, 2.5, -0.3])
    g = _grid(2)
    true = ref + np.array([1.37, -0.84, math.radians(7.5)])
    pts = _points(true)
    guess = ref - [*CORNER, 0.0]
    grids = precompute_grids(g.prob, 6)
    step = math.radians(0.5)
    best, score = branch_and_bound(grids, pts, guess, RES, 2.0, math.radians(10), step, 0.3)
    exhaustive, raw = correlative_search(g.prob, pts, guess, RES, 2.0, math.radians(10), step, 0.0, 0.0)
    assert score == pytest.approx(raw, abs=1e-9)
    np.testing.assert_allclose(best, exhaustive, atol=1e-9)
    assert np.hypot(*(best[:2] + CORNER - true[:2])) < 0.06
    assert abs(best[2] - true[2]) < step
    _, none = branch_and_bound(grids, pts, guess, RES, 2.0, math.radians(10), step, 0.99)
    assert none == -1.0


def test_precompute_grids_are_window_maxima():
    rng = np.random.default_rng(7)
    prob = rng.random((13, 17)).astype(np.float32)
    grids = precompute_grids(prob, 4)
    for d in range(4):
        w = 2**d
        for r in range(-(w - 1), 13):
            for c in range(-(w - 1), 17):
                block = prob[max(r, 0):r + w, max(c, 0):c + w]
                assert grids[d, r + w - 1, c + w - 1] == block.max()



def _window_scores(prob, pts, pose, res, n_lin, n_ang, step):
    """Plain reference: the mean cell value (0 off the grid) of every window pose, as [angle, row shift, col shift]."""
    out = np.zeros((2 * n_ang + 1, 2 * n_lin + 1, 2 * n_lin + 1))
    for a in range(-n_ang, n_ang + 1):
        c, s = math.cos(pose[2] + a * step), math.sin(pose[2] + a * step)
        cols = np.floor((pose[0] + c * pts[:, 0] - s * pts[:, 1]) / res).astype(int)
        rows = np.floor((pose[1] + s * pts[:, 0] + c * pts[:, 1]) / res).astype(int)
        for dr in range(-n_lin, n_lin + 1):
            for dc in range(-n_lin, n_lin + 1):
                r, cc = rows + dr, cols + dc
                ok = (r >= 0) & (r < prob.shape[0]) & (cc >= 0) & (cc < prob.shape[1])
                out[a + n_ang, dr + n_lin, dc + n_lin] = float(prob[r[ok], cc[ok]].astype(np.float64).sum()) / len(pts)
    return out


@pytest.mark.parametrize("seed", range(4))
def test_searches_equal_plain_exhaustive_search_on_random_grids(seed):
    """Early stopping, merged points and the children scored together change nothing, ties included."""
    rng = np.random.default_rng(seed)
    # Few distinct probabilities (ties are common), points off the grid's edges, runs of points in one cell.
    prob = rng.choice(np.float32([0.1, 0.1, 0.1, 0.45, 0.65, 0.9]), size=(70, 90))
    pts = rng.uniform(-2.5, 2.5, (rng.integers(20, 60), 2))
    pts[: len(pts) // 3] = pts[0] + rng.uniform(0, 0.01, (len(pts) // 3, 2))
    pose = np.array([rng.uniform(1.0, 3.5), rng.uniform(1.0, 2.5), rng.uniform(-np.pi, np.pi)])
    step = math.radians(1.0)
    raw = _window_scores(prob, pts, pose, RES, 4, 4, step)
    a, dr, dc = np.meshgrid(np.arange(-4, 5) * step, np.arange(-4, 5) * RES, np.arange(-4, 5) * RES, indexing="ij")
    pen = 3.0 * np.hypot(dc, dr) + 3.0 * np.abs(a)
    first = np.argmax(raw * np.exp(-pen * pen))  # the first best in the search's order
    best, score = correlative_search(prob, pts, pose, RES, 0.2, 4 * step, step, 3.0, 3.0)
    assert score == raw.flat[first]
    np.testing.assert_array_equal(best, pose + [dc.flat[first], dr.flat[first], a.flat[first]])
    raw = _window_scores(prob, pts, pose, RES, 12, 5, step)
    best, score = branch_and_bound(precompute_grids(prob, 4), pts, pose, RES, 0.6, 5 * step, step, 0.2)
    assert score == raw.max()  # bit for bit; on a tie, any pose that has it
    k = np.rint([(best[2] - pose[2]) / step + 5, (best[1] - pose[1]) / RES + 12, (best[0] - pose[0]) / RES + 12])
    assert raw[tuple(k.astype(int))] == score
