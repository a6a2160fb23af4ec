"""Simulated 2D LiDAR: exact ray casting against a world's segments and people's circles.

Beams are cast from the laser frame against every segment within range (a numba kernel over
beams × segments; see ``benchmarks/sim_speed.py`` for its speed) and every pedestrian circle.
The true range then gets Gaussian noise; returns beyond ``range_max`` or below ``range_min``,
and random dropouts, are reported as ``inf`` (no return). All beams of a scan are taken at
one instant (no motion distortion).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from tagloc.config import check_range
from tagloc.errors import ConfigError
from tagloc.sim.world import World


@dataclass(frozen=True)
class LidarConfig:
    """A 2D LiDAR, with ``sensor_msgs/LaserScan`` field names. Angles [rad] in the laser frame.

    ``range_sigma`` [m] plus ``range_sigma_rel`` × range is the noise std; ``dropout_prob`` is the
    chance that a beam returns nothing; ``see_through_glass`` lets beams pass glass door panes.
    ``laser_x``, ``laser_y`` [m] and ``laser_yaw`` [rad] are the laser's pose in base_link.
    """

    angle_min: float = -math.radians(135.0)
    angle_max: float = math.radians(135.0)
    angle_increment: float = math.radians(0.25)
    range_min: float = 0.06
    range_max: float = 10.0
    rate_hz: float = 40.0
    range_sigma: float = 0.015
    range_sigma_rel: float = 0.0
    dropout_prob: float = 0.0
    see_through_glass: bool = False
    laser_x: float = 0.0
    laser_y: float = 0.0
    laser_yaw: float = 0.0

    def __post_init__(self):
        check_range("angle_increment", self.angle_increment, 1e-6, math.pi)
        check_range("angle_min", self.angle_min, -math.pi - 1e-9, math.pi)
        check_range("angle_max", self.angle_max, self.angle_min, math.pi + 1e-9)
        check_range("range_min", self.range_min, 0.0)
        check_range("range_max", self.range_max, self.range_min + 1e-6)
        check_range("rate_hz", self.rate_hz, 1e-3)
        check_range("range_sigma", self.range_sigma, 0.0)
        check_range("range_sigma_rel", self.range_sigma_rel, 0.0)
        check_range("dropout_prob", self.dropout_prob, 0.0, 1.0)
        for name in ("laser_x", "laser_y", "laser_yaw"):
            check_range(name, getattr(self, name))

    @property
    def num_beams(self) -> int:
        return int(round((self.angle_max - self.angle_min) / self.angle_increment)) + 1

    @property
    def angles(self) -> np.ndarray:
        """Beam angles (num_beams,) [rad] in the laser frame."""
        return self.angle_min + self.angle_increment * np.arange(self.num_beams)

    @property
    def laser_in_base(self) -> np.ndarray:
        return np.array([self.laser_x, self.laser_y, self.laser_yaw])


LIDAR_PRESETS = {
    # Hokuyo UST-10LX: 270°, 0.25° (1081 beams), 0.06-10 m, sigma 15 mm, 40 Hz.
    "ust10lx": LidarConfig(),
    # Slamtec RPLiDAR A1: 360°, 1° (360 beams), 0.15-12 m, about 1 % of range, 5.5 Hz.
    "rplidar_a1": LidarConfig(
        angle_min=-math.pi,
        angle_max=math.pi - math.radians(1.0),
        angle_increment=math.radians(1.0),
        range_min=0.15,
        range_max=12.0,
        rate_hz=5.5,
        range_sigma=0.005,
        range_sigma_rel=0.01,
        dropout_prob=0.01,
    ),
}


def lidar_preset(name: str) -> LidarConfig:
    """The LiDAR preset ``name`` (``ust10lx``, ``rplidar_a1``); ConfigError for an unknown one."""
    try:
        return LIDAR_PRESETS[name]
    except KeyError:
        raise ConfigError(f"unknown LiDAR preset {name!r} (known: {', '.join(sorted(LIDAR_PRESETS))})") from None


@numba.njit(cache=True, nogil=True)
def _cast(ox, oy, angles, segs, circles, max_range, out):
    """Nearest hit along each world angle from (ox, oy): segments (S, 4), circles (C, 3) = x, y, r."""
    for i in range(angles.shape[0]):
        dx = math.cos(angles[i])
        dy = math.sin(angles[i])
        best = max_range
        for j in range(segs.shape[0]):
            ex = segs[j, 2] - segs[j, 0]
            ey = segs[j, 3] - segs[j, 1]
            denom = dx * ey - dy * ex
            if denom == 0.0:
                continue
            wx = segs[j, 0] - ox
            wy = segs[j, 1] - oy
            t = (wx * ey - wy * ex) / denom
            if t <= 0.0 or t >= best:
                continue
            u = (wx * dy - wy * dx) / denom
            if u >= 0.0 and u <= 1.0:
                best = t
        for j in range(circles.shape[0]):
            cx = circles[j, 0] - ox
            cy = circles[j, 1] - oy
            b = cx * dx + cy * dy
            disc = b * b - (cx * cx + cy * cy) + circles[j, 2] * circles[j, 2]
            if disc < 0.0:
                continue
            t = b - math.sqrt(disc)
            if t > 0.0 and t < best:
                best = t
        out[i] = best if best < max_range else math.inf


class Lidar:
    """A LiDAR in a world; :meth:`scan` gives one noisy scan.

    Parameters
    ----------
    config : LidarConfig
    world : World
    """

    def __init__(self, config: LidarConfig, world: World):
        self.config = config
        keep = np.ones(len(world.segments), bool) if not config.see_through_glass else ~world.segment_glass
        self._segments = np.ascontiguousarray(world.segments[keep])
        mid = 0.5 * (self._segments[:, :2] + self._segments[:, 2:])
        self._seg_mid = mid
        self._seg_half = 0.5 * np.hypot(*(self._segments[:, 2:] - self._segments[:, :2]).T)
        self._angles = config.angles

    def true_ranges(self, base_in_world, circles=None) -> np.ndarray:
        """Exact ranges (num_beams,) [m] from the laser at ``base_in_world`` (3,); inf past range_max.

        ``circles`` (C, 3): x, y [m] in the world frame and radius [m] of people.
        """
        cfg = self.config
        x, y, yaw = np.asarray(base_in_world, float)
        c, s = math.cos(yaw), math.sin(yaw)
        lx = x + c * cfg.laser_x - s * cfg.laser_y
        ly = y + s * cfg.laser_x + c * cfg.laser_y
        near = np.hypot(self._seg_mid[:, 0] - lx, self._seg_mid[:, 1] - ly) - self._seg_half <= cfg.range_max
        segs = np.ascontiguousarray(self._segments[near])
        circ = np.zeros((0, 3)) if circles is None else np.ascontiguousarray(circles, dtype=np.float64).reshape(-1, 3)
        out = np.empty(self._angles.shape[0])
        _cast(lx, ly, self._angles + (yaw + cfg.laser_yaw), segs, circ, cfg.range_max, out)
        return out

    def scan(self, base_in_world, rng: np.random.Generator, circles=None) -> np.ndarray:
        """One scan (num_beams,) float32 [m] with noise; ``inf`` for no return (see module doc)."""
        cfg = self.config
        r = self.true_ranges(base_in_world, circles)
        noise = rng.standard_normal(r.shape[0])
        drop = rng.random(r.shape[0]) < cfg.dropout_prob if cfg.dropout_prob > 0 else None
        finite = np.isfinite(r)
        r[finite] += noise[finite] * (cfg.range_sigma + cfg.range_sigma_rel * r[finite])
        r[~finite | (r < cfg.range_min) | (r > cfg.range_max)] = np.inf
        if drop is not None:
            r[drop] = np.inf
        return r.astype(np.float32)
