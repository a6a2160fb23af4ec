"""Likelihood-field laser models of ROS amcl: ``likelihood_field`` and ``likelihood_field_prob``.

For a beam end point at distance ``z`` [m] from the nearest obstacle (capped at
``laser_likelihood_max_dist``; off the map ``z`` is that cap) the beam probability is

    pz = z_hit · exp(−z² / (2 σ_hit²)) + z_rand / range_max.

``likelihood_field`` combines the beams as ROS does, ``p = 1 + Σ pz³`` (amcl's "ad-hoc
weighting scheme"); ``likelihood_field_prob`` uses the product ``Π pz``, computed here as a
sum of logs (see :class:`LikelihoodFieldProbModel` for beam skipping). Max-range and NaN
readings are skipped (:mod:`tagloc.models.lidar`).

``laser_likelihood_surface`` (tagloc's addition, default off = ROS): measure ``z`` to the
nearest obstacle *surface* cell (an obstacle cell with a non-obstacle 4-neighbour) instead of
the nearest obstacle cell. A laser only measures surfaces; with ROS's field an end point deep
inside a solid block of obstacle cells scores as a perfect hit, so on maps drawn with solid
walls (like the benchmark's hallway) poses facing thick walls look as good as the true pose.

Speed: ``pz³`` (or ``log pz``) is precomputed for every cell once per map (float32), so a beam
costs one rigid transform, two floors and one table lookup; beam end points are computed in grid
coordinates [cells]. See ``tagloc bench amcl`` for the timings, and ``tagloc bench bigmap`` for
the build on a building-sized map.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from tagloc.maps.distance import cap_cells, distance_lookup, squared_cell_distances, table_in_place
from tagloc.models.lidar import LaserSetup, end_cell, grid_frame, pose_in_grid


@numba.njit(cache=True, nogil=True, fastmath=True)
def _weigh_sum(particles, n, weights, ex, ey, table, outside, frame):
    """weights[j] *= 1 + Σ_b table[cell of end point b]; returns Σ weights."""
    h, w = table.shape
    nb = ex.shape[0]
    total = 0.0
    for j in range(n):
        gx, gy, c, s = pose_in_grid(particles[j, 0], particles[j, 1], particles[j, 2], frame)
        p = 1.0
        for b in range(nb):
            iu, iv = end_cell(gx, gy, c, s, ex[b], ey[b])
            if iu >= 0 and iv >= 0 and iu < w and iv < h:
                p += table[iv, iu]
            else:
                p += outside
        weights[j] *= p
        total += weights[j]
    return total


@numba.njit(cache=True, nogil=True, fastmath=True)
def _log_terms(particles, n, ex, ey, table, outside, near, frame, logp, temp, count):
    """Σ_b log pz per particle into ``logp``; with ``temp`` (N, M) also keep every term and
    count in ``count[b]`` the particles whose end point b lies within beam_skip_distance."""
    h, w = table.shape
    nb = ex.shape[0]
    keep = temp.shape[0] > 0
    for j in range(n):
        gx, gy, c, s = pose_in_grid(particles[j, 0], particles[j, 1], particles[j, 2], frame)
        acc = 0.0
        for b in range(nb):
            iu, iv = end_cell(gx, gy, c, s, ex[b], ey[b])
            if iu >= 0 and iv >= 0 and iu < w and iv < h:
                t = table[iv, iu]
                if keep and near[iv, iu]:
                    count[b] += 1
            else:
                t = outside
            acc += t
            if keep:
                temp[j, b] = t
        logp[j] = acc


@numba.njit(cache=True, nogil=True)
def _masked_sums(temp, n, mask, logp):
    for j in range(n):
        acc = 0.0
        for b in range(mask.shape[0]):
            if mask[b]:
                acc += temp[j, b]
        logp[j] = acc


def surface_cells(grid) -> np.ndarray:
    """Obstacle cells (H, W) bool with at least one 4-neighbour inside the grid that is not an obstacle."""
    occ = grid.occupied
    pad = np.pad(occ, 1, constant_values=True)
    interior = pad[:-2, 1:-1] & pad[2:, 1:-1] & pad[1:-1, :-2] & pad[1:-1, 2:]
    return occ & ~interior


def surface_distance_field(grid, max_dist: float) -> np.ndarray:
    """Distance [m] from each cell centre to the nearest obstacle surface cell (:func:`surface_cells`),
    capped at ``max_dist``. Returns float32 (H, W); ``max_dist`` everywhere when there is none."""
    cap = cap_cells(max_dist, grid.resolution)
    return table_in_place(squared_cell_distances(surface_cells(grid), cap), distance_lookup(cap, grid.resolution,
                                                                                              max_dist))


class _FieldBase:
    """Shared set-up: the per-cell beam probabilities, the per-beam end points and the grid frame.

    Every per-cell quantity is a function of the squared distance [cells²] to the nearest obstacle
    (:func:`tagloc.maps.distance.squared_cell_distances`), an integer below cap², so it is a lookup in
    a table of cap² + 1 values; the per-cell tables are float32 (half the memory of float64; they
    change a scan's likelihood by less than 1e-5 relative, see tests/models/test_lidar.py).
    """

    def __init__(self, grid, laser: LaserSetup, step: int, *, z_hit, z_rand, sigma_hit, likelihood_max_dist,
                 surface=False):
        self.laser = laser
        self.step = step
        cap = cap_cells(likelihood_max_dist, grid.resolution)
        self.dist_lut = distance_lookup(cap, grid.resolution, likelihood_max_dist)
        denom = 2.0 * sigma_hit * sigma_hit
        self.pz_lut = z_hit * np.exp(-(self.dist_lut**2) / denom) + z_rand / laser.range_max
        self.pz_outside = z_hit * math.exp(-(likelihood_max_dist**2) / denom) + z_rand / laser.range_max
        self.frame = np.array(grid_frame(grid))
        self.res = grid.resolution
        self._tables(squared_cell_distances(surface_cells(grid) if surface else grid.occupied, cap))

    def _tables(self, d2: np.ndarray) -> None:
        """Build the per-cell tables from the squared distances ``d2`` (H, W) [cells²]: ``lut[d2]``, in
        ``d2``'s memory (:func:`table_in_place`)."""
        raise NotImplementedError

    def _endpoints(self, ranges):
        obs, bearings = self.laser.clean(ranges, self.step)
        keep = obs < self.laser.range_max
        ex, ey = self.laser.endpoints_in_base(obs[keep], bearings[keep])
        return np.ascontiguousarray(ex / self.res), np.ascontiguousarray(ey / self.res)


class LikelihoodFieldModel(_FieldBase):
    """ROS amcl ``likelihood_field``: ``weight *= 1 + Σ pz³``, beams at :attr:`LaserSetup.step`."""

    def __init__(self, grid, laser, *, z_hit, z_rand, sigma_hit, likelihood_max_dist, surface=False):
        super().__init__(grid, laser, laser.step, z_hit=z_hit, z_rand=z_rand, sigma_hit=sigma_hit,
                         likelihood_max_dist=likelihood_max_dist, surface=surface)

    def _tables(self, d2):
        self.table = table_in_place(d2, self.pz_lut**3)
        self.outside = self.pz_outside**3

    def weigh(self, particles, n, weights, ranges, converged=False):
        """Multiply ``weights[:n]`` by each particle's scan likelihood.

        Returns the natural log of the factor that the stored weights omit (0 here: they
        are the true unnormalised products).
        """
        ex, ey = self._endpoints(ranges)
        _weigh_sum(particles, n, weights, ex, ey, self.table, self.outside, self.frame)
        return 0.0

    def log_likelihood(self, poses, ranges) -> np.ndarray:
        """``log(1 + Σ pz³)`` (K,) of one scan at each of ``poses`` (K, 3) [base_link in map]."""
        w = np.ones(len(poses))
        self.weigh(poses, len(poses), w, ranges)
        return np.log(w)


class LikelihoodFieldProbModel(_FieldBase):
    """ROS amcl ``likelihood_field_prob``: ``weight *= Π pz`` over the beams at
    :attr:`LaserSetup.prob_step`, with optional beam skipping.

    Beam skipping (``do_beamskip``, only once the filter has converged, as in ROS): a beam is
    kept when more than ``beam_skip_threshold`` of the particles put its end point on the map
    within ``beam_skip_distance`` of an obstacle. Skipped beams are counted as ROS counts them,
    over ``laser_max_beams`` slots: the beams that fail that test, the max-range and NaN beams
    (no particle counts for them) and the slots beyond the last used beam (with the ceil step,
    ``laser_max_beams − ⌈B / step⌉`` of them: 3 of 60 for 1081 ranges) all count. When
    ``skipped ≥ beam_skip_error_threshold · laser_max_beams`` every beam is used, meaning
    every valid beam: ROS would also add ``log`` of stale or zero values for the max-range,
    NaN and empty slots, from an earlier scan or from allocation.
    ``last_skipped`` is that count when beams were skipped, 0 otherwise.

    The product is accumulated as a sum of logs and the weights are rescaled by the largest
    log-likelihood, so 180 beams cannot underflow to zero (ROS's ``exp(log_p)`` can).
    """

    def __init__(self, grid, laser, *, z_hit, z_rand, sigma_hit, likelihood_max_dist, do_beamskip,
                 beam_skip_distance, beam_skip_threshold, beam_skip_error_threshold, max_particles, surface=False):
        self.beam_skip_distance = beam_skip_distance
        super().__init__(grid, laser, laser.prob_step, z_hit=z_hit, z_rand=z_rand, sigma_hit=sigma_hit,
                         likelihood_max_dist=likelihood_max_dist, surface=surface)
        self.do_beamskip = do_beamskip
        self.threshold = beam_skip_threshold
        self.error_threshold = beam_skip_error_threshold
        self.logp = np.empty(max_particles)
        n_used = laser.used(self.step).size
        self.temp = np.empty((max_particles if do_beamskip else 0, n_used))
        self.count = np.zeros(n_used, dtype=np.int64)
        self.last_skipped = 0

    def _tables(self, d2):
        self.near = (self.dist_lut < self.beam_skip_distance)[d2]
        self.table = table_in_place(d2, np.log(self.pz_lut))
        self.outside = math.log(self.pz_outside)

    def _log_likelihoods(self, particles, n, ranges, skip):
        """Σ log pz (n,) per particle, and the skipped-beam count (0 when no beam was skipped)."""
        ex, ey = self._endpoints(ranges)
        nb = ex.size
        temp = self.temp[:, :nb] if skip else self.temp[:0, :nb]
        count = self.count[:nb]
        count[:] = 0
        logp = self.logp[:n] if n <= self.logp.size else np.empty(n)
        _log_terms(particles, n, ex, ey, self.table, self.outside, self.near, self.frame, logp, temp, count)
        if skip and nb:
            mask = count / n > self.threshold
            skipped = self.laser.max_beams - int(mask.sum())
            if skipped < self.laser.max_beams * self.error_threshold:
                _masked_sums(temp, n, mask, logp)
                return logp, skipped
        return logp, 0

    def weigh(self, particles, n, weights, ranges, converged=False):
        """Multiply ``weights[:n]`` by ``Π pz / exp(m)``; returns ``m``, the largest log-likelihood."""
        logp, self.last_skipped = self._log_likelihoods(particles, n, ranges, self.do_beamskip and converged)
        m = float(logp.max()) if n else 0.0
        weights[:n] *= np.exp(logp - m)
        return m

    def log_likelihood(self, poses, ranges) -> np.ndarray:
        """``Σ log pz`` (K,) of one scan at each of ``poses`` (K, 3), every beam (no skipping)."""
        return self._log_likelihoods(poses, len(poses), ranges, False)[0].copy()
