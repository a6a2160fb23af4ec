"""Pure-pursuit path follower over a waypoint polyline (Coulter 1992, CMU-RI-TR-92-01).

The follower steers toward the point one lookahead distance ahead on the path, with
curvature ``κ = 2 sin(α) / L``. It never looks past a *corner*, a waypoint where the path
turns by more than ``corner_angle``: it slows down to stop there, turns in place toward the
next leg and goes on, as move_base does when it gets the waypoints one by one. The pose it
steers from is whatever the caller passes: ground truth or any estimate (closed loop).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tagloc.config import check_range


@dataclass(frozen=True)
class PurePursuitConfig:
    """Follower parameters.

    Attributes
    ----------
    lookahead : float
        Lookahead distance [m].
    max_vel_x, max_vel_theta : float
        Command limits [m/s], [rad/s].
    acc_lim_x : float
        Deceleration used to stop at corners and at the goal [m/s²].
    max_lateral_acc : float
        Speed on a curve is limited to sqrt(max_lateral_acc / |κ|) [m/s²].
    xy_goal_tolerance : float
        Distance [m] at which the goal and corners count as reached.
    waypoint_tolerance : float
        Distance [m] at which other waypoints count as reached (also reached once passed).
    corner_angle : float
        Turns sharper than this [rad] are corners.
    rotate_threshold : float
        Heading error [rad] above which the robot turns in place.
    rotate_gain : float
        Turn-in-place rate per radian of heading error [1/s].
    controller_frequency : float
        Command rate [Hz].
    """

    lookahead: float = 0.6
    max_vel_x: float = 1.0
    max_vel_theta: float = 1.0
    acc_lim_x: float = 0.8
    max_lateral_acc: float = 0.6
    xy_goal_tolerance: float = 0.15
    waypoint_tolerance: float = 0.5
    corner_angle: float = 1.0
    rotate_threshold: float = 0.6
    rotate_gain: float = 2.0
    controller_frequency: float = 20.0

    def __post_init__(self):
        for name in ("lookahead", "max_vel_x", "max_vel_theta", "acc_lim_x", "max_lateral_acc", "rotate_gain"):
            check_range(name, getattr(self, name), 1e-6)
        check_range("xy_goal_tolerance", self.xy_goal_tolerance, 1e-3)
        check_range("waypoint_tolerance", self.waypoint_tolerance, self.xy_goal_tolerance)
        check_range("corner_angle", self.corner_angle, 0.0, math.pi)
        check_range("rotate_threshold", self.rotate_threshold, 0.0, math.pi)
        check_range("controller_frequency", self.controller_frequency, 1e-3)


class PurePursuit:
    """Follow the polyline through ``waypoints`` (K, 2) [m, map frame].

    Call :meth:`command` at ``controller_frequency`` with the pose to steer from. Waypoint 0
    is the start and counts as reached at once.
    """

    def __init__(self, waypoints, config: PurePursuitConfig = PurePursuitConfig()):
        self.config = config
        self.points = np.asarray(waypoints, float).reshape(-1, 2)
        k = len(self.points)
        self.target = 1
        turn = np.zeros(k)
        legs = np.diff(self.points, axis=0)
        heading = np.arctan2(legs[:, 1], legs[:, 0])
        if k > 2:
            turn[1:-1] = np.abs((np.diff(heading) + np.pi) % (2 * np.pi) - np.pi)
        self.corner = turn > config.corner_angle
        if k:
            self.corner[-1] = True

    @property
    def done(self) -> bool:
        return self.target >= len(self.points)

    def _reached(self, xy: np.ndarray) -> bool:
        i = self.target
        a, b = self.points[i - 1], self.points[i]
        dist = float(np.hypot(*(xy - b)))
        if self.corner[i]:
            return dist <= self.config.xy_goal_tolerance
        ab = b - a
        passed = float(np.dot(xy - a, ab)) >= float(np.dot(ab, ab))
        return dist <= self.config.waypoint_tolerance or passed

    def command(self, base_in_map) -> tuple[float, float, list[int]]:
        """Velocity command for the pose ``base_in_map`` (3,) and the waypoints reached now.

        Returns
        -------
        v, w : float
            Linear [m/s] and angular [rad/s] command (zero once done).
        reached : list of int
            Indices into ``waypoints`` reached at this call, in order.
        """
        cfg = self.config
        pose = np.asarray(base_in_map, float)
        xy = pose[:2]
        reached = []
        while not self.done and self._reached(xy):
            reached.append(self.target)
            self.target += 1
        if self.done:
            return 0.0, 0.0, reached
        i = self.target
        a, b = self.points[i - 1], self.points[i]
        ab = b - a
        t = min(max(float(np.dot(xy - a, ab)) / max(float(np.dot(ab, ab)), 1e-12), 0.0), 1.0)
        proj = a + t * ab
        # Path length to the next corner (where the robot must stop) ...
        corner = i
        stop_dist = float(np.hypot(*(self.points[i] - proj)))
        while not self.corner[corner]:
            stop_dist += float(np.hypot(*(self.points[corner + 1] - self.points[corner])))
            corner += 1
        # ... and the lookahead point, never past that corner.
        point, left, j = proj, cfg.lookahead, i
        while True:
            seg = self.points[j] - point
            seg_len = float(np.hypot(*seg))
            if seg_len >= left:
                look = point + seg * (left / seg_len)
                break
            if j == corner:
                look = self.points[j]
                break
            left -= seg_len
            point = self.points[j]
            j += 1
        c, s = math.cos(pose[2]), math.sin(pose[2])
        dx, dy = look - xy
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        dist = math.hypot(lx, ly)
        if dist < 1e-6:
            return 0.0, 0.0, reached
        alpha = math.atan2(ly, lx)
        if abs(alpha) > cfg.rotate_threshold:
            w = max(-cfg.max_vel_theta, min(cfg.max_vel_theta, cfg.rotate_gain * alpha))
            return 0.0, w, reached
        kappa = 2.0 * math.sin(alpha) / dist
        v = cfg.max_vel_x
        if abs(kappa) > 1e-9:
            v = min(v, math.sqrt(cfg.max_lateral_acc / abs(kappa)))
        v = min(v, math.sqrt(2.0 * cfg.acc_lim_x * max(stop_dist, 0.0)) + 0.05)
        w = kappa * v
        if abs(w) > cfg.max_vel_theta:
            v *= cfg.max_vel_theta / abs(w)
            w = math.copysign(cfg.max_vel_theta, w)
        return v, w, reached
