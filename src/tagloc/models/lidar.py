"""What every laser model shares: beam selection, range clean-up and the laser pose.

ROS amcl (``amcl_node.cpp``, ``amcl_laser.cpp``) rules, which all three models follow:

* Beams: of the B ranges of a scan, beams ``0, step, 2·step, …`` are used. ``beam`` and
  ``likelihood_field`` take ``step = max(1, (B − 1) // (laser_max_beams − 1))``
  (:attr:`LaserSetup.step`): with B = 1081 and ``laser_max_beams = 60`` the step is 18 and 61
  beams are used. ``likelihood_field_prob`` takes ``step = max(1, ceil(B / laser_max_beams))``
  (:attr:`LaserSetup.prob_step`): step 19, 57 beams. ROS 1 and Nav2 differ between the models
  in the same way (``amcl_laser.cpp``, ``LikelihoodFieldModelProb``).
* Range limits: ``range_max`` is the sensor's (``LaserScan.range_max``), lowered to
  ``laser_max_range`` when that is > 0; ``range_min`` is the sensor's, raised to
  ``laser_min_range`` when that is > 0 (ROS defaults -1: use the sensor's).
* A range ``r <= range_min`` (including ``-inf``) becomes a max-range reading, as ROS maps
  short readings to ``range_max``.
* ``+inf`` (REP 117: no return) and any ``r > range_max`` also become a max-range reading
  ``r = range_max``. (ROS keeps finite ``r > range_max`` unchanged; the likelihood-field
  models skip them either way, the beam model scores them with its ``z_max`` term, which is
  how Nav2 and the peer benchmark treat ``inf``.)
* ``NaN`` (REP 117: invalid) beams are ignored by every model (ROS's likelihood-field models
  skip them; its beam model would propagate the NaN into the weight).
* The likelihood-field models ignore max-range readings; the beam model uses them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from tagloc.errors import ConfigError, InputError

LASER_MODELS = ("beam", "likelihood_field", "likelihood_field_prob")


@dataclass(frozen=True, eq=False)
class LaserSetup:
    """Fixed facts about one laser: its beams, its pose on the robot and its range limits.

    Parameters
    ----------
    beam_angles : ndarray, shape (B,)
        Bearing [rad] of each range in the laser frame, CCW positive.
    laser_in_base : tuple of float
        Laser pose in base_link: x [m], y [m], yaw [rad].
    range_min, range_max : float
        Effective range limits [m] (after ``laser_min_range`` / ``laser_max_range``).
    max_beams : int
        ``laser_max_beams`` (≥ 2).
    """

    beam_angles: np.ndarray
    laser_in_base: tuple[float, float, float]
    range_min: float
    range_max: float
    max_beams: int

    def __post_init__(self):
        angles = np.asarray(self.beam_angles, dtype=np.float64)
        if angles.ndim != 1 or angles.size == 0 or not np.isfinite(angles).all():
            raise ConfigError(f"beam_angles must be a non-empty 1-D array of finite angles, got shape {angles.shape}")
        pose = tuple(float(v) for v in self.laser_in_base)
        if len(pose) != 3 or not all(math.isfinite(v) for v in pose):
            raise ConfigError(f"laser_in_base={self.laser_in_base} must be three finite numbers (x, y, yaw)")
        if not (math.isfinite(self.range_max) and self.range_max > 0):
            raise ConfigError(f"laser range_max={self.range_max} must be a positive number")
        if not (math.isfinite(self.range_min) and self.range_min < self.range_max):
            raise ConfigError(f"laser range_min={self.range_min} must be finite and < range_max={self.range_max}")
        if self.max_beams < 2:
            raise ConfigError(f"laser_max_beams={self.max_beams} must be >= 2")
        object.__setattr__(self, "beam_angles", angles)
        object.__setattr__(self, "laser_in_base", pose)

    @property
    def n_ranges(self) -> int:
        return int(self.beam_angles.size)

    @property
    def step(self) -> int:
        """Beam step of ``beam`` and ``likelihood_field``: ``max(1, (B − 1) // (max_beams − 1))``."""
        return max(1, (self.n_ranges - 1) // (self.max_beams - 1))

    @property
    def prob_step(self) -> int:
        """Beam step of ``likelihood_field_prob``: ``max(1, ceil(B / max_beams))``."""
        return max(1, -(-self.n_ranges // self.max_beams))

    def used(self, step: int) -> np.ndarray:
        """Indices ``0, step, 2·step, …`` (< B) of the beams a model with that step evaluates."""
        return np.arange(0, self.n_ranges, step)

    def clean(self, ranges, step: int) -> tuple[np.ndarray, np.ndarray]:
        """Select and clean a scan.

        Parameters
        ----------
        ranges : array_like, shape (B,)
            Ranges [m] of one scan, in the order of ``beam_angles``.
        step : int
            The model's beam step (:attr:`step` or :attr:`prob_step`).

        Returns
        -------
        obs : ndarray, shape (M,), float64
            Cleaned ranges of the used beams that are not NaN (see the module docstring).
        bearings : ndarray, shape (M,), float64
            Their bearings [rad] in the laser frame.
        """
        r = np.asarray(ranges, dtype=np.float64)
        if r.shape != (self.n_ranges,):
            got = r.size if r.ndim == 1 else r.shape
            raise InputError(f"scan has {got} ranges, the laser config (beam_angles) has {self.n_ranges}")
        sel = self.used(step)
        r = r[sel]
        keep = ~np.isnan(r)
        r = r[keep]
        r = np.where((r <= self.range_min) | (r > self.range_max), self.range_max, r)
        return r, self.beam_angles[sel][keep]

    def endpoints_in_base(self, obs, bearings) -> tuple[np.ndarray, np.ndarray]:
        """Beam end points (x, y) [m] in base_link for ranges ``obs`` along ``bearings``."""
        lx, ly, lth = self.laser_in_base
        c, s = math.cos(lth), math.sin(lth)
        px, py = obs * np.cos(bearings), obs * np.sin(bearings)
        return lx + c * px - s * py, ly + s * px + c * py


def grid_frame(grid):
    """(ox, oy, cos(oyaw), sin(oyaw), oyaw, 1/resolution) of a grid's origin, for the kernels."""
    ox, oy, oyaw = grid.origin
    return ox, oy, math.cos(oyaw), math.sin(oyaw), oyaw, 1.0 / grid.resolution


@numba.njit(cache=True, inline="always")
def pose_in_grid(x, y, yaw, frame):
    """A pose in map (x, y [m], yaw [rad]) in grid coordinates: (gx, gy) [cells], cos and sin of
    its yaw relative to the grid. ``frame`` is :func:`grid_frame` as an array."""
    dx = x - frame[0]
    dy = y - frame[1]
    th = yaw - frame[4]
    return ((frame[2] * dx + frame[3] * dy) * frame[5], (frame[2] * dy - frame[3] * dx) * frame[5],
            math.cos(th), math.sin(th))


@numba.njit(cache=True, inline="always")
def end_cell(gx, gy, c, s, ex, ey):
    """(column, row) of the cell holding the point (ex, ey) [cells, base_link axes] of a base at
    grid point (gx, gy) with yaw cosine/sine (c, s) (:func:`pose_in_grid`)."""
    return int(math.floor(gx + c * ex - s * ey)), int(math.floor(gy + s * ex + c * ey))
