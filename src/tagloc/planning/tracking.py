"""Moving obstacles (people) tracked from the laser, for the local planner to predict.

move_base's costmaps treat everything the laser sees as standing still, so a person walking at
the robot closes at twice its speed while DWA believes the way ahead is clear. This module gives the
local planner the people's velocities (as ``spencer_people_tracking`` or Nav2's dynamic obstacle
layers do, much simplified):

1. **Detect**: the scan's returns up to ``max_range`` (farther than the costmap's
   ``obstacle_range``, so that people are tracked, with their velocities, before they are near)
   farther than ``static_clearance`` from every lethal cell of the static map are foreground.
   Consecutive foreground beams whose end points lie within
   ``cluster_tolerance`` of each other form a cluster; a cluster no wider than ``max_width`` is a
   detection. The laser sees the near side of a round body of radius ``r`` (half the cluster's
   width, at least ``min_radius``): its centre lies along the bearing of the points' mean, ``r``
   beyond the nearest return.
2. **Track**: each detection updates the nearest track whose prediction lies within ``gate``
   (greedy, nearest pairs first) by an alpha-beta filter (constant velocity): with the residual
   ``e = z − (x + v·dt)``, ``x ← x + v·dt + alpha·e`` and ``v ← v + beta·e/dt``, the speed capped at
   ``max_speed``. Unmatched detections start tracks at rest; a track not seen for
   ``track_timeout`` is dropped.

Positions are in the map frame (through the pose the robot steers from), so localization error
moves the people with the robot's own picture of the map, as it moves the costmap's marks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tagloc.config import check_range


@dataclass(frozen=True)
class TrackerConfig:
    """Detection and tracking parameters (ours; there is no move_base counterpart).

    Attributes
    ----------
    max_range : float
        Returns up to this range are searched for people [m].
    static_clearance : float
        Returns nearer than this to the static map's obstacles are the map [m].
    cluster_tolerance : float
        Largest gap between consecutive end points of one cluster [m].
    max_width : float
        Widest cluster that is a person [m].
    min_radius : float
        Least radius given to a detection [m].
    gate : float
        Farthest a detection may lie from a track's prediction to update it [m].
    alpha, beta : float
        Position and velocity gains of the alpha-beta filter, in (0, 1].
    max_speed : float
        Velocities are capped at this [m/s].
    track_timeout : float
        A track not seen for this long is dropped [s].
    """

    max_range: float = 6.0
    static_clearance: float = 0.15
    cluster_tolerance: float = 0.2
    max_width: float = 1.0
    min_radius: float = 0.15
    gate: float = 0.6
    alpha: float = 0.5
    beta: float = 0.1
    max_speed: float = 2.5
    track_timeout: float = 0.5

    def __post_init__(self):
        for name in ("max_range", "static_clearance", "cluster_tolerance", "max_width", "min_radius", "gate",
                     "max_speed", "track_timeout"):
            check_range(name, getattr(self, name), 0.0)
        check_range("alpha", self.alpha, 1e-3, 1.0)
        check_range("beta", self.beta, 1e-3, 1.0)


def detect(laser_xy, ends, foreground, config: TrackerConfig) -> np.ndarray:
    """People (D, 3) x, y [m, map frame] and radius [m] from one scan.

    Parameters
    ----------
    laser_xy : array_like, shape (2,)
        The laser's position [m, map frame].
    ends : ndarray, shape (B, 2)
        The beams' end points in scan order [m, map frame].
    foreground : ndarray, shape (B,)
        True for returns that are not the static map (and are real returns).
    """
    laser_xy = np.asarray(laser_xy, float)
    idx = np.flatnonzero(foreground)
    if not len(idx):
        return np.zeros((0, 3))
    pts = ends[idx]
    gap = np.hypot(*(np.diff(pts, axis=0)).T)
    breaks = np.flatnonzero((np.diff(idx) > 1) | (gap > config.cluster_tolerance)) + 1
    out = []
    for group in np.split(np.arange(len(idx)), breaks):
        p = pts[group]
        width = float(np.hypot(*(p[-1] - p[0]))) if len(p) > 1 else 0.0
        if width > config.max_width:
            continue
        r = max(0.5 * width, config.min_radius)
        away = p.mean(axis=0) - laser_xy
        away /= max(float(np.hypot(*away)), 1e-9)
        near = float(np.min(np.hypot(*(p - laser_xy).T)))
        out.append([*(laser_xy + away * (near + r)), r])
    return np.asarray(out, float).reshape(-1, 3)


class PeopleTracker:
    """Tracks (N, 5) x, y [m], vx, vy [m/s], radius [m] from successive detections."""

    def __init__(self, config: TrackerConfig = TrackerConfig()):
        self.config = config
        self.state = np.zeros((0, 5))
        self.seen = np.zeros(0)

    def reset(self) -> None:
        self.state, self.seen = np.zeros((0, 5)), np.zeros(0)

    def update(self, stamp: float, detections) -> None:
        """Associate ``detections`` (D, 3) taken at ``stamp`` [s] and update the tracks."""
        cfg = self.config
        det = np.asarray(detections, float).reshape(-1, 3)
        keep = stamp - self.seen <= cfg.track_timeout
        state, seen = self.state[keep], self.seen[keep]
        dt = stamp - seen
        pred = state[:, :2] + state[:, 2:4] * dt[:, None]
        used_t, used_d = np.zeros(len(state), bool), np.zeros(len(det), bool)
        if len(state) and len(det):
            dist = np.hypot(pred[:, None, 0] - det[None, :, 0], pred[:, None, 1] - det[None, :, 1])
            for flat in np.argsort(dist, axis=None):
                i, j = divmod(int(flat), len(det))
                if dist[i, j] > cfg.gate:
                    break
                if used_t[i] or used_d[j]:
                    continue
                used_t[i] = used_d[j] = True
                err = det[j, :2] - pred[i]
                state[i, :2] = pred[i] + cfg.alpha * err
                if dt[i] > 0:
                    vel = state[i, 2:4] + cfg.beta * err / dt[i]
                    speed = float(np.hypot(*vel))
                    state[i, 2:4] = vel * min(1.0, cfg.max_speed / max(speed, 1e-12))
                state[i, 4] = det[j, 2]
                seen[i] = stamp
        new = det[~used_d]
        self.state = np.concatenate([state, np.column_stack([new[:, :2], np.zeros((len(new), 2)), new[:, 2]])])
        self.seen = np.concatenate([seen, np.full(len(new), float(stamp))])

    def predict(self, stamp: float) -> np.ndarray:
        """The live tracks (N, 5) carried forward to ``stamp`` [s] at their velocities."""
        keep = stamp - self.seen <= self.config.track_timeout
        out = self.state[keep].copy()
        out[:, :2] += out[:, 2:4] * (stamp - self.seen[keep])[:, None]
        return out
