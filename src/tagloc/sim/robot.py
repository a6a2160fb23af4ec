"""Differential-drive robot with ``cmd_vel`` semantics and wheel odometry with realistic error.

The base follows a commanded (v, ω), clipped to the velocity limits and reached within the
acceleration limits, and moves on exact arcs each physics step. Odometry integrates what
the wheel encoders report: the true wheel travel scaled by the radius miscalibration, plus
slip noise whose variance grows with the travel (std ``slip_sigma``·sqrt(|d|), so independent of
the step rate), through the nominal wheel separation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tagloc.config import check_range
from tagloc.errors import ConfigError


@dataclass(frozen=True)
class RobotConfig:
    """Kinematic limits (ROS base_local_planner names) and odometry error model.

    Attributes
    ----------
    max_vel_x, max_vel_theta : float
        Speed limits [m/s], [rad/s].
    acc_lim_x, acc_lim_theta : float
        Acceleration limits [m/s²], [rad/s²].
    footprint_radius : float
        Radius [m] of the circle used for collision checks.
    wheel_radius, wheel_separation : float
        Nominal wheel radius and track [m] that odometry assumes.
    left_radius_error, right_radius_error, wheel_separation_error : float
        True value = nominal × (1 + error), relative.
    slip_sigma : float
        Slip noise of each wheel's travel, std per sqrt(metre) [m/√m].
    odom_rate_hz : float
        Odometry message rate [Hz].
    """

    max_vel_x: float = 1.0
    max_vel_theta: float = 1.0
    acc_lim_x: float = 1.0
    acc_lim_theta: float = 2.0
    footprint_radius: float = 0.25
    wheel_radius: float = 0.1
    wheel_separation: float = 0.33
    left_radius_error: float = 0.0
    right_radius_error: float = 0.0
    wheel_separation_error: float = 0.0
    slip_sigma: float = 0.0
    odom_rate_hz: float = 50.0

    def __post_init__(self):
        for name in ("max_vel_x", "max_vel_theta", "acc_lim_x", "acc_lim_theta", "footprint_radius"):
            check_range(name, getattr(self, name), 1e-6)
        check_range("wheel_radius", self.wheel_radius, 1e-4)
        check_range("wheel_separation", self.wheel_separation, 1e-3)
        for name in ("left_radius_error", "right_radius_error", "wheel_separation_error"):
            check_range(name, getattr(self, name), -0.5, 0.5)
        check_range("slip_sigma", self.slip_sigma, 0.0)
        check_range("odom_rate_hz", self.odom_rate_hz, 1e-3)


ROBOT_PRESETS = {
    # Ubiquity Magni: Hall-sensor odometry, about 2 mm of error per metre.
    "magni": RobotConfig(
        left_radius_error=0.0005,
        right_radius_error=-0.0005,
        wheel_separation_error=0.002,
        slip_sigma=0.002,
    ),
    # A cheap base: 1 % radius mismatch, 3 % track error, 2 cm/√m slip.
    "cheap": RobotConfig(
        max_vel_theta=1.5,
        left_radius_error=0.01,
        right_radius_error=-0.008,
        wheel_separation_error=0.03,
        slip_sigma=0.02,
    ),
}


def robot_preset(name: str) -> RobotConfig:
    """The robot preset ``name`` (``magni``, ``cheap``); ConfigError for an unknown one."""
    try:
        return ROBOT_PRESETS[name]
    except KeyError:
        raise ConfigError(f"unknown robot preset {name!r} (known: {', '.join(sorted(ROBOT_PRESETS))})") from None


def _arc(x: float, y: float, yaw: float, d: float, dtheta: float) -> tuple[float, float, float]:
    """Move by travel ``d`` [m] along an arc turning ``dtheta`` [rad] (exact for constant curvature)."""
    if abs(dtheta) < 1e-9:
        mid = yaw + 0.5 * dtheta
        return x + d * math.cos(mid), y + d * math.sin(mid), yaw + dtheta
    r = d / dtheta
    return (
        x + r * (math.sin(yaw + dtheta) - math.sin(yaw)),
        y - r * (math.cos(yaw + dtheta) - math.cos(yaw)),
        yaw + dtheta,
    )


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class DiffDriveRobot:
    """True base motion and odometry of a differential drive.

    Parameters
    ----------
    config : RobotConfig
    base_in_world : array_like, shape (3,)
        Start pose in the world (map) frame; odometry starts at zero (base_in_odom = 0).
    """

    def __init__(self, config: RobotConfig, base_in_world):
        self.config = config
        self.x, self.y, self.yaw = (float(v) for v in base_in_world)
        self.v = 0.0
        self.w = 0.0
        self.accel = 0.0
        self.odom = [0.0, 0.0, 0.0]
        self.odom_twist = (0.0, 0.0)

    @property
    def base_in_world(self) -> np.ndarray:
        return np.array([self.x, self.y, self.yaw])

    @property
    def base_in_odom(self) -> np.ndarray:
        return np.array(self.odom)

    def step(self, v_cmd: float, w_cmd: float, dt: float, rng: np.random.Generator) -> None:
        """Advance ``dt`` [s] under the command (v_cmd [m/s], w_cmd [rad/s]); update odometry."""
        cfg = self.config
        v_cmd = min(max(v_cmd, -cfg.max_vel_x), cfg.max_vel_x)
        w_cmd = min(max(w_cmd, -cfg.max_vel_theta), cfg.max_vel_theta)
        dv = min(max(v_cmd - self.v, -cfg.acc_lim_x * dt), cfg.acc_lim_x * dt)
        dw = min(max(w_cmd - self.w, -cfg.acc_lim_theta * dt), cfg.acc_lim_theta * dt)
        v0, w0 = self.v, self.w
        self.v, self.w = v0 + dv, w0 + dw
        self.accel = dv / dt
        d = 0.5 * (v0 + self.v) * dt
        dtheta = 0.5 * (w0 + self.w) * dt
        self.x, self.y, yaw = _arc(self.x, self.y, self.yaw, d, dtheta)
        self.yaw = _wrap(yaw)

        track = cfg.wheel_separation * (1.0 + cfg.wheel_separation_error)
        dl = (d - 0.5 * dtheta * track) / (1.0 + cfg.left_radius_error)
        dr = (d + 0.5 * dtheta * track) / (1.0 + cfg.right_radius_error)
        if cfg.slip_sigma > 0.0:
            n = rng.standard_normal(2)
            dl += cfg.slip_sigma * math.sqrt(abs(dl)) * n[0]
            dr += cfg.slip_sigma * math.sqrt(abs(dr)) * n[1]
        od = 0.5 * (dl + dr)
        odt = (dr - dl) / cfg.wheel_separation
        ox, oy, oyaw = _arc(*self.odom, od, odt)
        self.odom = [ox, oy, _wrap(oyaw)]
        self.odom_twist = (od / dt, odt / dt)
