"""Resampling is unbiased; KLD limits follow ROS's formula."""

import math

import numpy as np
import pytest

from tagloc.errors import InputError
from tagloc.filters import systematic_resample
from tagloc.filters.kld import BinTable, count_bins, kld_limits
from tagloc.filters.resampling import kld_resample, sample_gaussian_poses
from tagloc.geometry import wrap_angle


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
                         np.zeros(1, np.int32), 1, np.zeros(6), 0.05, rng, pool, table.keys, table.stamps,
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


def test_systematic_counts_of_a_repeated_set():
    w = np.array([0.5, 0.25, 0.125, 0.125])
    idx = systematic_resample(np.repeat(w, 25) / 25, 100, np.random.default_rng(3))
    counts = np.bincount(idx // 25, minlength=4)
    assert counts.tolist() in ([50, 25, 12, 13], [50, 25, 13, 12])
    assert (np.diff(idx) >= 0).all()


def test_kld_resample_with_a_fixed_count_is_the_systematic_resampler():
    """One resampler: kld_resample with min == max draws exactly systematic_resample's indices."""
    rng = np.random.default_rng(30)
    n = 200
    w = rng.random(n) ** 2
    w /= w.sum()
    src = np.column_stack([np.arange(n, dtype=float), np.zeros(n), np.zeros(n)])
    dst = np.zeros((n, 3))
    table = BinTable(n)
    m = kld_resample(src, w, n, dst, n, n, kld_limits(n, n, 0.01, 0.99), 0.0, np.zeros(1, np.int32), 1,
                     np.zeros(6), 0.05, np.random.default_rng(31), np.zeros(n, np.int64), table.keys, table.stamps,
                     table.values, table.next_generation())
    assert m == n
    np.testing.assert_array_equal(dst[:, 0].astype(int), systematic_resample(w, n, np.random.default_rng(31)))


def test_gaussian_pose_sampler_matches_its_covariance_also_when_rank_deficient():
    n = 40000
    pose = np.array([1.0, -2.0, 3.1])
    a = np.array([[0.04, 0.03, 0.0], [0.03, 0.09, 0.0], [0.0, 0.0, 0.01]])
    line = np.outer([1.0, 2.0, 0.0], [1.0, 2.0, 0.0]) * 0.01  # rank 1: all spread along (1, 2, 0)
    for cov in (a, line):
        p = sample_gaussian_poses(pose, cov, n, np.random.default_rng(32))
        assert (p[:, 2] >= -math.pi).all() and (p[:, 2] < math.pi).all()
        d = p - pose
        d[:, 2] = wrap_angle(d[:, 2])
        se = np.sqrt((np.outer(np.diag(cov), np.diag(cov)) + cov**2) / n)  # std error of each sample covariance
        np.testing.assert_allclose(np.cov(d.T, bias=True), cov, atol=5 * se.max())
    d = sample_gaussian_poses(pose, line, 100, np.random.default_rng(33)) - pose
    np.testing.assert_allclose(d[:, 1], 2.0 * d[:, 0], atol=1e-12)  # nothing off the line


@pytest.mark.parametrize("cov,match", [(-np.eye(3), "positive semi-definite"), (np.triu(np.ones((3, 3))), "symmetric"),
                                       (np.full((3, 3), np.nan), "finite"), (np.eye(2), "3x3")])
def test_gaussian_pose_sampler_rejects_bad_covariances(cov, match):
    with pytest.raises(InputError, match=match):
        sample_gaussian_poses(np.zeros(3), cov, 5, np.random.default_rng(0))
