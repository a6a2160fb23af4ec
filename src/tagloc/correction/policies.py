"""Correction policies: how a marker fix P_r (pose + covariance) corrects a particle filter.

The filter is any object with ``particles`` (N, 3) [x, y, yaw] base_link in map, ``weights`` (N,)
summing to 1, ``set_particles(particles, weights)``, ``reset(pose, cov)`` and ``estimate()`` with
``.pose`` (3,) and ``.cov`` (3, 3) — :class:`tagloc.filters.amcl.Amcl` is one.

- ``reset`` (the dissertation's): re-draw the particles from N(P_r, Σ), like ROS ``/initialpose``.
- ``fuse``: multiply the weights by the marker likelihood p(z | x), a Gaussian in SE(2) with
  wrapped yaw, normalise, and resample when the effective sample size is low. No jumps.
- ``fuse+inject``: ``fuse``, but when the filter is inconsistent with the marker (Mahalanobis
  distance above a threshold, or no particle has a likelihood above ``collapse_likelihood`` of
  its peak) the least likely particles are replaced by samples
  of N(P_r, Σ) first (sensor-resetting localisation, Lenser & Veloso 2000), and the set is
  resampled. A kidnapped robot is recovered by one accepted marker.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tagloc.config import check_range
from tagloc.errors import InputError
from tagloc.filters.resampling import checked_cov, sample_gaussian_poses, systematic_resample
from tagloc.models.marker import gaussian_log_peak, mahalanobis2, marker_log_likelihood

POLICIES = ("reset", "fuse", "fuse+inject")


@dataclass(frozen=True)
class PolicyConfig:
    """Parameters of the correction policies.

    Parameters
    ----------
    policy : str
        ``reset``, ``fuse`` or ``fuse+inject``.
    min_std_xy, min_std_yaw : float
        Floors [m], [rad] (> 0) on the marker's standard deviations before use, so that a very
        sharp fix does not collapse the particle set onto one particle (:func:`floored_cov`).
    resample_neff_ratio : float
        After fusing, resample when N_eff < ratio · N.
    mahalanobis_threshold : float
        Squared Mahalanobis distance between the filter estimate and the fix above which they are
        inconsistent (default: chi-square, 3 DoF, 99.9 %).
    collapse_likelihood : float
        The likelihood has collapsed when no particle has ``p(z|x_i) / p_max`` above this (the
        default, 1e-4, means no particle within 4.3 standard units of the fix).
    inject_fraction : float
        Share of the particles replaced by samples around the fix when inconsistent.
    """

    policy: str = "fuse+inject"
    min_std_xy: float = 0.02
    min_std_yaw: float = 0.01
    resample_neff_ratio: float = 0.5
    mahalanobis_threshold: float = 16.27
    collapse_likelihood: float = 1e-4
    inject_fraction: float = 0.5

    def __post_init__(self):
        if self.policy not in POLICIES:
            raise ValueError(f"policy={self.policy!r} is not one of {', '.join(POLICIES)}")
        for name in ("min_std_xy", "min_std_yaw"):
            check_range(name, getattr(self, name), 0.0)
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name}={getattr(self, name)} must be > 0")
        check_range("resample_neff_ratio", self.resample_neff_ratio, 0.0, 1.0)
        check_range("mahalanobis_threshold", self.mahalanobis_threshold, 0.0)
        check_range("collapse_likelihood", self.collapse_likelihood, 0.0, 1.0)
        check_range("inject_fraction", self.inject_fraction, 0.0, 1.0)


@dataclass(frozen=True)
class PolicyResult:
    """What a policy did.

    ``action`` is ``reset``, ``fuse``, ``inject`` (fuse after injection) or ``skipped`` (``fuse``
    alone when the likelihood collapsed: weighting would hand all weight to a few stray
    particles). ``mahalanobis2`` is the squared distance of the filter estimate to the fix and
    ``likelihood`` the largest particle likelihood over its peak, ``max_i p(z|x_i) / p_max``
    (both before the correction).
    """

    action: str
    mahalanobis2: float
    likelihood: float


def _check_pose(pose) -> np.ndarray:
    p = np.asarray(pose, float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise InputError(f"marker pose must be 3 finite numbers, got {pose!r}")
    return p


def floored_cov(cov, min_std_xy: float, min_std_yaw: float) -> np.ndarray:
    """``cov`` (3, 3) of (x, y, yaw) with no direction's standard deviation below the floors.

    The eigenvalues are floored in the units of the floors, ``F = diag(min_std_xy,
    min_std_xy, min_std_yaw)`` (> 0): with ``F⁻¹ cov F⁻¹ = V diag(λ) Vᵀ`` the result is
    ``F V diag(max(λ, 1)) Vᵀ F``. So it is ⪰ F² (as sharp as the floors at most, in every
    direction, not only along the axes), it is ⪰ ``cov`` for a PSD ``cov`` and equals it when
    ``cov`` ⪰ F² already, and for a diagonal ``cov`` it raises each variance to its squared
    floor. A rank-deficient or indefinite (symmetric) ``cov`` from outside comes out positive
    definite. InputError unless ``cov`` is a finite, symmetric 3 × 3 matrix.
    """
    c = checked_cov(cov, "marker covariance")
    floors = np.array([min_std_xy, min_std_xy, min_std_yaw])
    scale = np.outer(floors, floors)
    vals, vecs = np.linalg.eigh(c / scale)
    out = (vecs * np.maximum(vals, 1.0)) @ vecs.T * scale
    return 0.5 * (out + out.T)


def effective_sample_size(weights) -> float:
    """``1 / Σ w²`` of normalised weights."""
    w = np.asarray(weights, float)
    return float(1.0 / np.sum(w * w))


def _fuse(filt, particles, weights, log_l, config, rng, force_resample=False) -> None:
    log_w = np.log(np.maximum(weights, 1e-300)) + log_l
    w = np.exp(log_w - log_w.max())
    w /= w.sum()
    if force_resample or effective_sample_size(w) < config.resample_neff_ratio * len(w):
        idx = systematic_resample(w, len(w), rng)
        filt.set_particles(particles[idx], np.full(len(w), 1.0 / len(w)))
    else:
        filt.set_particles(particles, w)


def apply_policy(filt, pose, cov, config: PolicyConfig, rng: np.random.Generator) -> PolicyResult:
    """Correct ``filt`` with one marker fix ``pose`` (3,) [m, m, rad] and ``cov`` (3, 3) in map."""
    pose = _check_pose(pose)
    cov = floored_cov(cov, config.min_std_xy, config.min_std_yaw)
    est = filt.estimate()
    maha = mahalanobis2(est.pose, est.cov, pose, cov)
    particles = np.array(filt.particles, float)
    weights = np.array(filt.weights, float)
    log_l = marker_log_likelihood(particles, pose, cov)
    log_peak = gaussian_log_peak(cov)
    like = float(np.exp(log_l.max() - log_peak))
    if config.policy == "reset":
        filt.reset(pose, cov)
        return PolicyResult("reset", maha, like)
    inconsistent = maha > config.mahalanobis_threshold or like < config.collapse_likelihood
    if config.policy == "fuse+inject" and inconsistent and config.inject_fraction > 0:
        _inject(filt, particles, weights, log_l, log_peak, pose, cov, config, rng)
        return PolicyResult("inject", maha, like)
    if like < config.collapse_likelihood:
        return PolicyResult("skipped", maha, like)
    _fuse(filt, particles, weights, log_l, config, rng)
    return PolicyResult("fuse", maha, like)


def _inject(filt, particles, weights, log_l, log_peak, pose, cov, config, rng) -> None:
    """Replace the least likely particles by draws from N(pose, cov), then fuse and resample."""
    n = len(particles)
    m = max(1, int(round(config.inject_fraction * n)))
    worst = np.argsort(log_l)[:m]
    injected = sample_gaussian_poses(pose, cov, m, rng)
    particles[worst] = injected
    log_inj = marker_log_likelihood(injected, pose, cov)
    # Injected poses were drawn from the fix itself: give them all the same (mean) likelihood,
    # so that weighting does not sharpen them twice.
    log_l[worst] = log_peak + math.log(np.mean(np.exp(log_inj - log_peak)))
    weights[worst] = 1.0 / n
    weights /= weights.sum()
    _fuse(filt, particles, weights, log_l, config, rng, force_resample=True)
