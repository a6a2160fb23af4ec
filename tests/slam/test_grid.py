import math

import numpy as np
import pytest

from tagloc.slam.grid import ProbabilityGrid


def test_frozen_grid_keeps_probabilities_and_refuses_scans():
    g = ProbabilityGrid((0.0, 0.0), (20, 20), 0.1, hit_probability=0.65, miss_probability=0.45)
    g.insert(np.array([0.05, 0.05]), np.array([[1.05, 0.05]]), np.zeros((0, 2)))
    assert g.prob[0, 10] == pytest.approx(0.65, abs=1e-6)  # one hit: the hit probability
    assert g.prob[0, 5] == pytest.approx(0.45, abs=1e-6)  # crossed once: the miss probability
    before = g.prob.copy()
    g.freeze()
    np.testing.assert_array_equal(g.prob, before)
    with pytest.raises(ValueError, match="frozen"):
        g.insert(np.array([0.05, 0.05]), np.array([[1.05, 0.05]]), np.zeros((0, 2)))


def _reference_insert(g, sensor, hits, misses):
    """Plain reference of one insertion: hits first, then each ray's cells by DDA, each cell changed once."""
    l_hit, l_miss, lo_min, lo_max = g._model
    seen = set()

    def update(r, c, delta):
        if not (0 <= r < g.lo.shape[0] and 0 <= c < g.lo.shape[1]) or (r, c) in seen:
            return
        if delta < 0 and g.lo[r, c] <= np.float32(lo_min):
            return  # at the lower clamp already: nothing changes (and no stamp)
        seen.add((r, c))
        g.stamp[r, c] = g.inserted
        v = min(max(float(g.lo[r, c]) + delta, lo_min), lo_max)
        g.lo[r, c] = v
        g.prob[r, c] = 1.0 / (1.0 + math.exp(-v))

    res, o = g.resolution, g.origin
    for x, y in hits - o:
        update(math.floor(y / res), math.floor(x / res), l_hit)
    x0, y0 = (sensor[0] - o[0]) / res, (sensor[1] - o[1]) / res
    for ex, ey in np.vstack([hits, misses]) - o:
        x1, y1 = ex / res, ey / res
        c, r = math.floor(x0), math.floor(y0)
        dx, dy = x1 - x0, y1 - y0
        t_dc = abs(1.0 / dx) if dx != 0 else 1e30
        t_dr = abs(1.0 / dy) if dy != 0 else 1e30
        t_c = ((c + 1 - x0) if dx > 0 else (x0 - c)) * t_dc
        t_r = ((r + 1 - y0) if dy > 0 else (y0 - r)) * t_dr
        for _ in range(abs(math.floor(x1) - c) + abs(math.floor(y1) - r)):
            update(r, c, l_miss)
            if t_c < t_r:
                c, t_c = c + (1 if dx > 0 else -1), t_c + t_dc
            else:
                r, t_r = r + (1 if dy > 0 else -1), t_r + t_dr
    g.inserted += 1


def test_insertion_equals_plain_reference_bit_for_bit():
    rng = np.random.default_rng(3)
    fast = ProbabilityGrid((-1.02, -0.97), (40, 50), 0.1, hit_probability=0.65, miss_probability=0.45)
    ref = ProbabilityGrid((-1.02, -0.97), (40, 50), 0.1, hit_probability=0.65, miss_probability=0.45)
    walls = rng.uniform([-1.5, -1.5], [4.5, 3.5], (60, 2))  # hit again and again (some off the grid)
    for _ in range(25):  # enough passes that cells reach both clamps
        sensor = rng.uniform([0.5, 0.5], [3.0, 2.5])
        hits = walls[rng.choice(60, 30, replace=False)]
        ang = rng.uniform(-np.pi, np.pi, 10)
        misses = sensor + rng.uniform(0.05, 4.0, (10, 1)) * np.column_stack([np.cos(ang), np.sin(ang)])
        fast.insert(sensor, hits, misses)
        _reference_insert(ref, sensor, hits, misses)
    seen = fast.stamp >= 0
    assert (seen & (fast.prob <= 0.1 + 1e-6)).sum() > 50 and (fast.prob >= 0.9 - 1e-6).sum() > 5
    np.testing.assert_array_equal(fast.lo, ref.lo)
    np.testing.assert_array_equal(fast.prob, ref.prob)
    np.testing.assert_array_equal(fast.stamp, ref.stamp)
