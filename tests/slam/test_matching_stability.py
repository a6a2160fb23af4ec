"""The local scan matcher's refinement moves continuously with its input (issue 12, the hospital's chaos).

On the Freiburg hospital log a change of the ranges by a float32 rounding (< 4e-6 m) moved the
whole trajectory by 10 cm within 190 scans: Gauss-Newton that stopped at the first uphill step
returned its start or its last iterate, whichever side of that test a rounding put it. Here a
sparse, noisy submap (three scans at 2 cm range noise, as a new submap is) and scans matched from
starts a few centimetres off: a change of the ranges by 1e-6 m and of the start by 1e-7 m must
move the refined pose by less than 1e-4 m, in every one of 200 cases. And each result must be a
minimum of the cost: no pose 1 mm or 0.01° beside it costs less.
"""

import math

import numpy as np

from tagloc.slam.grid import ProbabilityGrid
from tagloc.slam.matching import _refine_terms, refine
from tests.slam.synthetic import ranges_at

ANGLES = np.radians(np.arange(-90.0, 90.0, 1.0))
RES = 0.05
CORNER = np.array([-1.013, -0.988])
NOISE = 0.02  # [m] range noise of the submap's and the matched scans


def _points(pose, rng):
    r = ranges_at(pose, ANGLES) + rng.normal(0.0, NOISE, len(ANGLES))
    return np.column_stack([r * np.cos(ANGLES), r * np.sin(ANGLES)])


def _sparse_grid(rng, n_scans=3):
    poses = np.column_stack([rng.uniform(4, 9, n_scans), rng.uniform(0.5, 5.5, n_scans),
                             rng.uniform(-np.pi, np.pi, n_scans)])
    g = ProbabilityGrid(CORNER, (160, 240), RES, hit_probability=0.65, miss_probability=0.45)
    for pose in poses:
        c, s = math.cos(pose[2]), math.sin(pose[2])
        g.insert(pose[:2], _points(pose, rng) @ np.array([[c, s], [-s, c]]) + pose[:2], np.zeros((0, 2)))
    return g


def test_refine_result_moves_continuously_with_the_input():
    rng = np.random.default_rng(3)
    g = _sparse_grid(rng)
    gaps, not_minimal = [], 0
    for _ in range(200):
        true = np.array([rng.uniform(4.5, 8.5), rng.uniform(1.0, 5.0), rng.uniform(-np.pi, np.pi)])
        pts = _points(true, rng)
        start = true - [*CORNER, 0.0] + [rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03),
                                         math.radians(rng.uniform(-1.0, 1.0))]
        a, _ = refine(g.prob, pts, start, start, RES, 1.0, 1.0, 4.0, 50, 0.1)
        r = np.hypot(pts[:, 0], pts[:, 1])
        moved = pts * ((r + rng.uniform(-1e-6, 1e-6, len(r))) / r)[:, None]
        b, _ = refine(g.prob, moved, start + 1e-7, start + 1e-7, RES, 1.0, 1.0, 4.0, 50, 0.1)
        gaps.append(np.hypot(*(a[:2] - b[:2])))
        cost = _cost(g.prob, pts, a, start)
        not_minimal += any(_cost(g.prob, pts, a + d, start) < cost for d in NEIGHBOURS)
    # the Gauss-Newton before this refinement (main at f6de91c): 2 of the 200 moved by 1.3 mm
    assert max(gaps) < 1e-4
    assert not_minimal == 0


NEIGHBOURS = [np.array(v) * s for v in ((1e-3, 0, 0), (0, 1e-3, 0), (0, 0, math.radians(0.01))) for s in (-1, 1)]


def _cost(prob, pts, pose, prior):
    n = len(pts)
    return _refine_terms(prob, pts, pose, prior, 1 / RES, 1 / math.sqrt(n), 1.0, 4.0, 0.1, np.zeros((3, 3)),
                         np.zeros(3))[0]
