"""Resampling is unbiased; KLD limits follow ROS's formula."""

import math

import numpy as np

from tagloc.filters import systematic_resample
from tagloc.filters.kld import BinTable, count_bins, kld_limits
from tagloc.filters.resampling import kld_resample


def test_systematic_counts_are_floor_or_ceil_of_n_w():
    rng = np.random.default_rng(21)
    w = rng.random(300) ** 3
    w /= w.sum()
    for _ in range(20):
        idx = systematic_resample(w, 1000, rng)
        counts = np.bincount(idx, minlength=w.size)
        assert counts.sum() == 1000
        assert (counts >= np.floor(1000 * w) - 1e-9).all() and (counts <= np.ceil(1000 * w) + 1e-9).all()


def _kld_counts(w, particles, min_n, max_n, reps, seed):
    rng = np.random.default_rng(seed)
    n = w.size
    src = np.column_stack([np.arange(n, dtype=float), np.zeros(n), np.zeros(n)])  # x = index
    dst = np.zeros((max_n, 3))
    pool = np.zeros(max_n, np.int64)
    table = BinTable(max_n)
    limits = kld_limits(min_n, max_n, 0.01, 0.99)
    counts = np.zeros(n)
    sizes = []
    for _ in range(reps):
        m = kld_resample(particles if particles is not None else src, w, n, dst, min_n, max_n, limits, 0.0,
                         np.zeros((1, 2), np.int64), np.zeros(6), 0.05, rng, pool, table.keys, table.stamps,
                         table.values, table.next_generation())
        counts += np.bincount(dst[:m, 0].astype(int), minlength=n) / m
        sizes.append(m)
    return counts / reps, np.array(sizes)


def test_fixed_count_resampling_expected_count_is_n_w():
    w = np.random.default_rng(22).random(50)
    w /= w.sum()
    mean_frac, sizes = _kld_counts(w, None, 400, 400, 200, 23)
    assert (sizes == 400).all()
    # systematic: every single draw is within one count of N·w, so the mean is too
    np.testing.assert_allclose(mean_frac, w, atol=1.0 / 400)


def test_kld_resampling_is_unbiased():
    n = 8
    w = np.random.default_rng(24).random(n)
    w /= w.sum()
    # the particles are 1 m apart, so each is its own KLD bin: 8 bins allow 525 samples (ROS formula)
    mean_frac, sizes = _kld_counts(w, None, 10, 2000, 400, 25)
    assert sizes.max() == kld_limits(10, 2000, 0.01, 0.99)[8] + 1 and sizes.min() > 10
    tol = 5 * np.sqrt(w * (1 - w) / sizes.min() / 400)
    assert (np.abs(mean_frac - w) < tol + 1e-3).all()


def test_kld_limit_formula_and_ros_edge_cases():
    lim = kld_limits(100, 5000, 0.01, 0.99)
    assert lim[1] == 5000  # ROS: a single bin keeps max_particles
    k = 50
    b = 2 / (9 * (k - 1))
    assert lim[k] == math.ceil((k - 1) / 0.02 * (1 - b + math.sqrt(b) * 0.99) ** 3)
    assert lim[2] == 100 and lim[4000] == 5000
    assert (np.diff(lim[2:]) >= 0).all()


def test_bins_are_half_metre_ten_degree_and_cyclic_in_yaw():
    table = BinTable(10)
    p = np.array([[0.1, 0.1, 0.0], [0.4, 0.4, 0.1], [0.6, 0.1, 0.0], [0.1, 0.1, -math.pi], [0.1, 0.1, 0.2]])
    assert count_bins(p, 2, table.keys, table.stamps, table.values, table.next_generation()) == 1
    assert count_bins(p, 5, table.keys, table.stamps, table.values, table.next_generation()) == 4
