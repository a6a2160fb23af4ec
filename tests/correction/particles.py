"""A minimal particle set with the filter contract used by tagloc.correction (test helper)."""

import numpy as np


class Estimate:
    def __init__(self, pose, cov):
        self.pose = pose
        self.cov = cov


class ParticleSet:
    """particles (N, 3), weights (N,), set_particles, reset, estimate: the AMCL filter's contract."""

    def __init__(self, particles, weights=None, rng=None):
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.set_particles(particles, np.full(len(particles), 1.0 / len(particles)) if weights is None else weights)

    def set_particles(self, particles, weights):
        self.particles = np.array(particles, float)
        w = np.array(weights, float)
        self.weights = w / w.sum()

    def reset(self, pose, cov):
        n = len(self.particles)
        p = self.rng.multivariate_normal(pose, cov, n)
        p[:, 2] = (p[:, 2] + np.pi) % (2 * np.pi) - np.pi
        self.set_particles(p, np.full(n, 1.0 / n))

    def estimate(self):
        w, p = self.weights, self.particles
        yaw = np.arctan2(w @ np.sin(p[:, 2]), w @ np.cos(p[:, 2]))
        mean = np.array([w @ p[:, 0], w @ p[:, 1], yaw])
        d = p - mean
        d[:, 2] = (d[:, 2] + np.pi) % (2 * np.pi) - np.pi
        return Estimate(mean, (d * w[:, None]).T @ d)
