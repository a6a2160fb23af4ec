"""Adaptive Monte Carlo localisation with ROS 1 amcl's parameters and behaviour.

The filter keeps ``max_particles`` rows of storage and a live count; everything the update
needs (likelihood table, distance transforms, bin hash table, scratch arrays) is built once
in the constructor. One update (:meth:`Amcl.update`) follows ``amcl_node.cpp``'s
``laserReceived``: gate on odometry motion, sample the motion model, weigh the scan, resample
every ``resample_interval`` updates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tagloc.errors import ConfigError, InputError
from tagloc.filters.clusters import all_near_mean, cluster_stats
from tagloc.filters.kld import BinTable, count_bins, kld_limits
from tagloc.filters.resampling import fill_random, free_cell_index, kld_resample, sample_gaussian_poses
from tagloc.maps import OccupancyGrid
from tagloc.models.beam import BeamModel
from tagloc.models.lidar import LASER_MODELS, LaserSetup, grid_frame
from tagloc.models.likelihood import LikelihoodFieldModel, LikelihoodFieldProbModel
from tagloc.models.motion import ODOM_MODELS, odom_delta, sample_motion


@dataclass(frozen=True)
class AmclConfig:
    """ROS 1 amcl parameters (names and defaults of ``amcl_node.cpp``).

    Only the parameters of the filter itself; frame names, rates and topics belong to the
    ROS node. ``laser_min_range`` / ``laser_max_range`` ≤ 0 mean "use the sensor's".
    ``laser_likelihood_surface`` is tagloc's (off = ROS): see :mod:`tagloc.models.likelihood`.
    """

    min_particles: int = 100
    max_particles: int = 5000
    kld_err: float = 0.01
    kld_z: float = 0.99
    update_min_d: float = 0.2
    update_min_a: float = math.pi / 6.0
    resample_interval: int = 2
    recovery_alpha_slow: float = 0.001
    recovery_alpha_fast: float = 0.1
    selective_resampling: bool = False
    initial_pose_x: float = 0.0
    initial_pose_y: float = 0.0
    initial_pose_a: float = 0.0
    initial_cov_xx: float = 0.5 * 0.5
    initial_cov_yy: float = 0.5 * 0.5
    initial_cov_aa: float = (math.pi / 12.0) ** 2
    laser_model_type: str = "likelihood_field"
    laser_min_range: float = -1.0
    laser_max_range: float = -1.0
    laser_max_beams: int = 30
    laser_z_hit: float = 0.95
    laser_z_short: float = 0.1
    laser_z_max: float = 0.05
    laser_z_rand: float = 0.05
    laser_sigma_hit: float = 0.2
    laser_lambda_short: float = 0.1
    laser_likelihood_max_dist: float = 2.0
    laser_likelihood_surface: bool = False
    do_beamskip: bool = False
    beam_skip_distance: float = 0.5
    beam_skip_threshold: float = 0.3
    beam_skip_error_threshold: float = 0.9
    odom_model_type: str = "diff"
    odom_alpha1: float = 0.2
    odom_alpha2: float = 0.2
    odom_alpha3: float = 0.2
    odom_alpha4: float = 0.2
    odom_alpha5: float = 0.2

    def __post_init__(self):
        if self.laser_model_type not in LASER_MODELS:
            raise ConfigError(f"laser_model_type={self.laser_model_type!r} is not one of {', '.join(LASER_MODELS)}")
        if self.odom_model_type not in ODOM_MODELS:
            raise ConfigError(f"odom_model_type={self.odom_model_type!r} is not one of {', '.join(ODOM_MODELS)}")
        for name in ("min_particles", "max_particles", "resample_interval", "laser_max_beams"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ConfigError(f"{name}={value!r} must be an integer")
        if self.min_particles < 1:
            raise ConfigError(f"min_particles={self.min_particles} must be >= 1")
        if self.min_particles > self.max_particles:
            raise ConfigError(f"min_particles={self.min_particles} > max_particles={self.max_particles}")
        if self.resample_interval < 1:
            raise ConfigError(f"resample_interval={self.resample_interval} must be >= 1")
        if self.laser_max_beams < 2:
            raise ConfigError(f"laser_max_beams={self.laser_max_beams} must be >= 2")
        for name in [f for f, t in self.__dataclass_fields__.items() if t.type == "bool"]:
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ConfigError(f"{name}={getattr(self, name)!r} must be true or false")
        floats = [f for f, t in self.__dataclass_fields__.items() if t.type == "float"]
        for name in floats:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(f"{name}={value!r} must be a finite number")
        positive = ("kld_err", "kld_z", "laser_sigma_hit", "laser_likelihood_max_dist", "laser_lambda_short")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ConfigError(f"{name}={getattr(self, name)} must be > 0")
        nonneg = ("update_min_d", "update_min_a", "initial_cov_xx", "initial_cov_yy", "initial_cov_aa",
                  "laser_z_hit", "laser_z_short", "laser_z_max", "laser_z_rand", "beam_skip_distance",
                  "odom_alpha1", "odom_alpha2", "odom_alpha3", "odom_alpha4", "odom_alpha5")
        for name in nonneg:
            if getattr(self, name) < 0:
                raise ConfigError(f"{name}={getattr(self, name)} must be >= 0")
        for name in ("recovery_alpha_slow", "recovery_alpha_fast", "beam_skip_threshold", "beam_skip_error_threshold"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{name}={getattr(self, name)} must be in [0, 1]")
        if self.laser_z_hit + self.laser_z_rand <= 0:
            raise ConfigError("laser_z_hit + laser_z_rand must be > 0")


@dataclass(frozen=True, eq=False)
class Estimate:
    """A pose estimate as ROS amcl publishes it: the heaviest cluster's weighted mean, with the
    covariance of the whole particle set (:mod:`tagloc.filters.clusters`).

    Attributes
    ----------
    pose : ndarray, shape (3,)
        The heaviest cluster's mean, base_link in map: x [m], y [m], yaw [rad].
    cov : ndarray, shape (3, 3)
        Covariance of (x, y, yaw) [m², m·rad, rad²] of the whole weighted particle set, about
        its own mean (ROS's ``amcl_pose`` covariance): large while several clusters remain.
    cluster_cov : ndarray, shape (3, 3)
        Covariance of the heaviest cluster alone, about ``pose``.
    weight : float
        Total weight of that cluster (0 … 1).
    n_clusters : int
        Number of clusters of connected pose bins.
    """

    pose: np.ndarray
    cov: np.ndarray
    cluster_cov: np.ndarray
    weight: float = 1.0
    n_clusters: int = 1


def _finite_pose(pose, name: str) -> np.ndarray:
    p = np.asarray(pose, dtype=np.float64)
    if p.shape != (3,):
        raise InputError(f"{name} must have 3 values (x, y, yaw), got shape {p.shape}")
    if not np.isfinite(p).all():
        raise InputError(f"{name}={p.tolist()} contains NaN or inf")
    return p


class Amcl:
    """The filter (see the module docstring).

    Parameters
    ----------
    cfg : AmclConfig
    grid : OccupancyGrid
        The map.
    beam_angles : ndarray, shape (B,)
        Bearing [rad] of each range of the scans, in the laser frame.
    laser_in_base : tuple of float
        Laser pose in base_link (x [m], y [m], yaw [rad]).
    rng : numpy.random.Generator
        The only source of randomness.
    range_min, range_max : float
        The sensor's range limits [m] (``LaserScan.range_min/range_max``); ``laser_min_range``
        and ``laser_max_range`` > 0 tighten them. ``range_max`` may be omitted only when
        ``laser_max_range`` > 0.

    Notes
    -----
    The constructor calls :meth:`reset` with the config's ``initial_pose_*`` and
    ``initial_cov_*`` (ROS amcl starts from them too).
    """

    def __init__(self, cfg: AmclConfig, grid: OccupancyGrid, beam_angles, laser_in_base=(0.0, 0.0, 0.0), *,
                 rng: np.random.Generator, range_min: float = 0.0, range_max: float | None = None):
        if not isinstance(cfg, AmclConfig):
            raise ConfigError(f"cfg must be an AmclConfig, got {type(cfg).__name__}")
        if not isinstance(grid, OccupancyGrid):
            raise ConfigError(f"grid must be an OccupancyGrid, got {type(grid).__name__}")
        if not isinstance(rng, np.random.Generator):
            raise ConfigError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self.cfg = cfg
        self.grid = grid
        self.rng = rng
        rmax = range_max
        if cfg.laser_max_range > 0:
            rmax = cfg.laser_max_range if rmax is None else min(rmax, cfg.laser_max_range)
        if rmax is None:
            raise ConfigError("range_max: give the sensor's range_max or set laser_max_range > 0")
        rmin = max(range_min, cfg.laser_min_range) if cfg.laser_min_range > 0 else range_min
        self.laser = LaserSetup(np.asarray(beam_angles, float), tuple(laser_in_base), float(rmin), float(rmax),
                                cfg.laser_max_beams)
        self.model = self._make_model()
        self._free_cells = free_cell_index(grid.free)
        if self._free_cells.size == 0:
            raise ConfigError("the map has no free cell")
        self._frame = np.array(grid_frame(grid))
        n = cfg.max_particles
        self._parts = np.zeros((n, 3))
        self._other = np.zeros((n, 3))
        self._w = np.zeros(n)
        self._n = 0
        self._pool = np.zeros(n, dtype=np.int64)
        self._bins = BinTable(n)
        self._scratch = (np.zeros(n, np.int64), np.zeros((n, 3), np.int64), np.zeros(n, np.int64),
                         np.zeros(n, np.int64), np.zeros((n, 5)))
        self._limits = kld_limits(cfg.min_particles, n, cfg.kld_err, cfg.kld_z)
        self._alphas = np.array([cfg.odom_alpha1, cfg.odom_alpha2, cfg.odom_alpha3, cfg.odom_alpha4, cfg.odom_alpha5])
        self._odom_model = ODOM_MODELS.index(cfg.odom_model_type)
        self.w_slow = 0.0
        self.w_fast = 0.0
        self.n_effective = 0.0
        self.converged = False
        self._odom_ref: np.ndarray | None = None
        self._force = False
        self._resample_count = 0
        self._estimate: Estimate | None = None
        init_cov = np.diag([cfg.initial_cov_xx, cfg.initial_cov_yy, cfg.initial_cov_aa])
        self.reset((cfg.initial_pose_x, cfg.initial_pose_y, cfg.initial_pose_a), init_cov)

    def _make_model(self):
        c = self.cfg
        field = dict(z_hit=c.laser_z_hit, z_rand=c.laser_z_rand, sigma_hit=c.laser_sigma_hit,
                     likelihood_max_dist=c.laser_likelihood_max_dist, surface=c.laser_likelihood_surface)
        if c.laser_model_type == "likelihood_field":
            return LikelihoodFieldModel(self.grid, self.laser, **field)
        if c.laser_model_type == "likelihood_field_prob":
            return LikelihoodFieldProbModel(
                self.grid, self.laser, **field, do_beamskip=c.do_beamskip, beam_skip_distance=c.beam_skip_distance,
                beam_skip_threshold=c.beam_skip_threshold, beam_skip_error_threshold=c.beam_skip_error_threshold,
                max_particles=c.max_particles)
        return BeamModel(self.grid, self.laser, z_hit=c.laser_z_hit, z_short=c.laser_z_short, z_max=c.laser_z_max,
                         z_rand=c.laser_z_rand, sigma_hit=c.laser_sigma_hit, lambda_short=c.laser_lambda_short)

    # -- state ---------------------------------------------------------------------------
    @property
    def particles(self) -> np.ndarray:
        """(N, 3) float64 view: base_link in map, x [m], y [m], yaw [rad] in [−π, π)."""
        return self._parts[: self._n]

    @property
    def weights(self) -> np.ndarray:
        """(N,) float64 view of the normalised weights (sum 1)."""
        return self._w[: self._n]

    def _changed(self):
        self._estimate = None

    def _restart(self):
        """What ROS does after pf_init / pf_init_model: uniform weights, averages and ``converged``
        reset (``pf_init_converged``), the resample counter zeroed (``laserReceived`` on the first
        scan after ``pf_init_ = false``); the next scan re-anchors odometry."""
        self._w[: self._n] = 1.0 / self._n
        self.w_slow = self.w_fast = 0.0
        self._odom_ref = None
        self._resample_count = 0
        self.converged = False
        self._changed()

    def reset(self, pose, cov) -> None:
        """Draw ``max_particles`` from N(pose, cov) (ROS ``pf_init``; the initial-pose topic).

        Parameters
        ----------
        pose : array_like, shape (3,)
            base_link in map: x [m], y [m], yaw [rad].
        cov : array_like, shape (3, 3)
            Symmetric positive semi-definite covariance of (x, y, yaw)
            (:func:`tagloc.filters.resampling.sample_gaussian_poses`).
        """
        n = self.cfg.max_particles
        self._parts[:n] = sample_gaussian_poses(_finite_pose(pose, "pose"), cov, n, self.rng)
        self._n = n
        self._restart()

    def global_localization(self) -> None:
        """``max_particles`` poses uniform over the free cells, yaw uniform (ROS global_localization)."""
        n = self.cfg.max_particles
        fill_random(self._parts, n, self._free_cells, self.grid.width, self._frame, self.grid.resolution, self.rng)
        self._n = n
        self._restart()

    def set_particles(self, particles, weights) -> None:
        """Replace the particle set (N ≤ max_particles) and its weights (normalised here).

        The odometry reference, ``w_slow``/``w_fast`` and the resample counter are kept.
        """
        p = np.asarray(particles, dtype=np.float64)
        w = np.asarray(weights, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3 or not 1 <= p.shape[0] <= self.cfg.max_particles:
            raise InputError(f"particles must have shape (N, 3) with 1 <= N <= {self.cfg.max_particles}, got {p.shape}")
        if w.shape != (p.shape[0],):
            raise InputError(f"weights must have shape ({p.shape[0]},), got {w.shape}")
        if not np.isfinite(p).all():
            raise InputError("particles contain NaN or inf")
        if not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
            raise InputError("weights must be finite, >= 0 and not all 0")
        n = p.shape[0]
        self._parts[:n] = p
        yaw = p[:, 2]
        outside = (yaw < -math.pi) | (yaw >= math.pi)  # wrap only these: the wrap moves others by an ulp
        self._parts[:n, 2] = np.where(outside, (yaw + math.pi) % (2.0 * math.pi) - math.pi, yaw)
        self._w[:n] = w / w.sum()
        self._n = n
        self._update_converged()
        self._changed()

    def force_update(self) -> None:
        """Make the next :meth:`update` run even without motion (ROS ``request_nomotion_update``)."""
        self._force = True

    # -- the steps -----------------------------------------------------------------------
    @property
    def odom_ref(self) -> np.ndarray | None:
        """base_link in odom (3,) at the particles' instant (the last weighed scan), or None.

        ROS's ``pf_odom_pose_``: it moves only when a scan is weighed, or by :meth:`anchor`.
        """
        return None if self._odom_ref is None else self._odom_ref.copy()

    def anchor(self, odom_pose) -> None:
        """Declare that the particles stand at ``odom_pose`` (3,) (base_link in odom) and force an update.

        After :meth:`reset` at a pose known at some odometry instant (``/initialpose``, a marker
        reset), the next scan moves the particles from there by the motion model and is always
        weighed, as the first scan after ``/initialpose`` is in ROS.
        """
        self._odom_ref = _finite_pose(odom_pose, "odom_pose")
        self._force = True

    def predict(self, odom_prev, odom_now) -> None:
        """Move every particle by one sampled step of the odometry motion model.

        Parameters
        ----------
        odom_prev, odom_now : array_like, shape (3,)
            base_link in odom (x [m], y [m], yaw [rad]) at the previous and the current update.
            The delta is formed as in ROS (:func:`tagloc.models.motion.odom_delta`).
        """
        prev = _finite_pose(odom_prev, "odom_prev")
        now = _finite_pose(odom_now, "odom_now")
        sample_motion(self._parts, self._n, odom_delta(prev, now), float(prev[2]), self._odom_model, self._alphas,
                      self.rng)
        self._changed()

    def weigh(self, ranges) -> None:
        """Multiply the weights by the scan likelihood, normalise, update ``w_slow``/``w_fast``.

        Parameters
        ----------
        ranges : array_like, shape (B,)
            One scan [m], in the order of ``beam_angles``; NaN, inf and out-of-range values are
            handled as described in :mod:`tagloc.models.lidar`.

        As ``pf_update_sensor``, the averages start at the first ``w_avg`` and a zero total
        resets the weights to uniform. ``w_avg`` is the prior-weighted mean scan likelihood
        ``Σ w·p`` (Probabilistic Robotics, Table 8.3, where the prior weights are uniform);
        ROS uses ``Σ w·p / N``, which jumps whenever KLD changes N (a shrinking set suppresses
        recovery, a growing one triggers it).
        """
        n = self._n
        w = self._w[:n]
        log_scale = self.model.weigh(self._parts, n, self._w, ranges, self.converged)
        total = float(w.sum())
        if total > 0 and math.isfinite(total):
            w /= total
            self.n_effective = 1.0 / float(np.dot(w, w))
            w_avg = math.exp(math.log(total) + log_scale)
            if w_avg > 0 and math.isfinite(w_avg):
                a_s, a_f = self.cfg.recovery_alpha_slow, self.cfg.recovery_alpha_fast
                self.w_slow = w_avg if self.w_slow == 0.0 else self.w_slow + a_s * (w_avg - self.w_slow)
                self.w_fast = w_avg if self.w_fast == 0.0 else self.w_fast + a_f * (w_avg - self.w_fast)
        else:
            w[:] = 1.0 / n
            self.n_effective = float(n)
        self._changed()

    def scan_log_likelihood(self, poses, ranges) -> np.ndarray:
        """The sensor model's log-likelihood (K,) of one scan at each of ``poses`` (K, 3) [base_link in map].

        The log of the factor :meth:`weigh` would multiply a particle's weight by (every beam:
        no beam skipping); only differences between poses are meaningful. Finite even where the
        linear likelihood underflows (``likelihood_field_prob``). The particles are not touched.
        """
        p = np.ascontiguousarray(np.asarray(poses, dtype=np.float64).reshape(-1, 3))
        if not np.isfinite(p).all():
            raise InputError("poses contain NaN or inf")
        return self.model.log_likelihood(p, ranges)

    def resample(self) -> None:
        """KLD low-variance resampling with random injection (``pf_update_resample``).

        With ``selective_resampling`` it is skipped while N_eff > N/2.
        """
        n = self._n
        if self.cfg.selective_resampling and self.n_effective > 0.5 * n:
            return
        w_diff = 0.0
        if self.w_slow > 0:
            w_diff = max(0.0, 1.0 - self.w_fast / self.w_slow)
        t = self._bins
        m = kld_resample(self._parts, self._w, n, self._other, self.cfg.min_particles, self.cfg.max_particles,
                         self._limits, w_diff, self._free_cells, self.grid.width, self._frame, self.grid.resolution,
                         self.rng, self._pool, t.keys, t.stamps, t.values, t.next_generation())
        if w_diff > 0:
            self.w_slow = self.w_fast = 0.0
        self._parts, self._other = self._other, self._parts
        self._n = m
        self._w[:m] = 1.0 / m
        self._update_converged()
        self._changed()

    def _update_converged(self):
        """ROS ``pf_update_converged``: every particle within 0.5 m (x and y) of the mean."""
        self.converged = bool(all_near_mean(self._parts, self._w, self._n, 0.5))

    def estimate(self) -> Estimate:
        """The heaviest cluster's mean, the whole set's covariance and the cluster's (:class:`Estimate`)."""
        if self._estimate is None:
            pose = np.zeros(3)
            cluster_cov = np.zeros((3, 3))
            cov = np.zeros((3, 3))
            t = self._bins
            weight, k = cluster_stats(self._parts, self._w, self._n, t.keys, t.stamps, t.values, t.next_generation(),
                                      *self._scratch, pose, cluster_cov, cov)
            self._estimate = Estimate(pose, cov, cluster_cov, float(weight), int(k))
        return self._estimate

    def bin_count(self) -> int:
        """Number of occupied 0.5 m / 10° bins of the current particles."""
        t = self._bins
        return int(count_bins(self._parts, self._n, t.keys, t.stamps, t.values, t.next_generation()))

    def update(self, odom_pose, ranges) -> bool:
        """One ``laserReceived`` step; returns True when the filter was updated.

        Parameters
        ----------
        odom_pose : array_like, shape (3,)
            base_link in odom at the scan's time (x [m], y [m], yaw [rad]).
        ranges : array_like, shape (B,)
            The scan [m].

        The first scan after construction, :meth:`reset` or :meth:`global_localization` only
        anchors the odometry and weighs the scan. Later scans update when ``|dx| >
        update_min_d`` or ``|dy| > update_min_d`` (odom-frame components, as ROS) or ``|dyaw| >
        update_min_a``, or after :meth:`force_update`. Every ``resample_interval``-th update
        resamples.
        """
        odom = _finite_pose(odom_pose, "odom_pose")
        if self._odom_ref is None:
            self._odom_ref = odom
        else:
            d = odom_delta(self._odom_ref, odom)
            moved = abs(d[0]) > self.cfg.update_min_d or abs(d[1]) > self.cfg.update_min_d
            if not (moved or abs(d[2]) > self.cfg.update_min_a or self._force):
                return False
            self.predict(self._odom_ref, odom)
        self._force = False
        self.weigh(ranges)
        self._odom_ref = odom
        self._resample_count += 1
        if self._resample_count % self.cfg.resample_interval == 0:
            self.resample()
        return True
