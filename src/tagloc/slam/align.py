"""Align a SLAM map to the marker frame from markers sighted during the mapping run.

SLAM maps live in an arbitrary frame (the first odometry pose). When the mapping run sights ceiling
markers whose positions are known (the marker database, where marker 0 is the origin), the rigid
2-D transform ``slam_in_markers`` that best maps the sighted marker positions onto the database
positions moves the map and the trajectory into the marker frame. This removes the rotation
error between map and world that the dissertation observed.

The fit is the weighted least-squares rigid transform (Kabsch / Umeyama without scale) between
the mean SLAM-frame position of each sighted marker and its database position, each weighted by
its number of sightings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from tagloc.errors import InputError
from tagloc.geometry import compose, inverse
from tagloc.maps import UNKNOWN, OccupancyGrid


@dataclass(frozen=True)
class MarkerAlignment:
    """Result of :func:`align_to_markers`.

    Attributes
    ----------
    slam_in_markers : ndarray, shape (3,)
        Pose of the SLAM frame in the marker frame (x [m], y [m], yaw [rad]); it maps SLAM-frame
        points to marker-frame points.
    marker_ids : tuple of int
        Markers used, sorted.
    sightings : ndarray of int, shape (M,)
        Sightings per marker in ``marker_ids``.
    residuals : ndarray, shape (M,)
        Distance [m] between each aligned mean sighting and its database position.
    """

    slam_in_markers: np.ndarray
    marker_ids: tuple[int, ...]
    sightings: np.ndarray
    residuals: np.ndarray

    @property
    def rms_residual(self) -> float:
        """Sighting-weighted RMS of the residuals [m]."""
        return float(np.sqrt(np.average(self.residuals**2, weights=self.sightings)))


def _database_xy(database) -> dict[int, np.ndarray]:
    if isinstance(database, Mapping):
        return {int(k): np.asarray(v, float)[:2] for k, v in database.items()}
    ids, pos = database.ids(), np.asarray(database.positions(), float)
    return {int(i): pos[k, :2] for k, i in enumerate(ids)}


def align_to_markers(marker_ids, marker_xy_in_slam, database) -> MarkerAlignment:
    """Fit the rigid transform from the SLAM frame to the marker frame.

    Parameters
    ----------
    marker_ids : array_like of int, shape (K,)
        Marker id of each sighting.
    marker_xy_in_slam : array_like, shape (K, 2)
        Sighted marker position in the SLAM map frame [m], e.g. ``base_in_slam ⊕ marker_in_base``.
    database : mapping id -> (x, y, ...) or object with ``ids()`` and ``positions()``
        Known marker positions in the marker frame [m].

    Raises
    ------
    InputError
        Fewer than two distinct known markers, shapes that disagree, or non-finite positions.
    """
    ids = np.asarray(marker_ids).astype(np.int64).ravel()
    xy = np.asarray(marker_xy_in_slam, float)
    if xy.shape != (len(ids), 2):
        raise InputError(f"align_to_markers: need ids (K,) and positions (K, 2), got {ids.shape} and {xy.shape}")
    if not np.all(np.isfinite(xy)):
        raise InputError("align_to_markers: sighted marker positions must be finite")
    known = _database_xy(database)
    used = sorted(int(i) for i in set(ids.tolist()) if int(i) in known)
    if len(used) < 2:
        raise InputError(f"align_to_markers: need sightings of at least 2 known markers, got {used or 'none'}")
    counts = np.array([np.count_nonzero(ids == i) for i in used], float)
    src = np.array([xy[ids == i].mean(axis=0) for i in used])
    dst = np.array([known[i] for i in used])
    w = counts / counts.sum()
    src_c = w @ src
    dst_c = w @ dst
    a, b = src - src_c, dst - dst_c
    sxx = np.sum(w * (a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
    sxy = np.sum(w * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    yaw = math.atan2(sxy, sxx)
    c, s = math.cos(yaw), math.sin(yaw)
    t = dst_c - np.array([c * src_c[0] - s * src_c[1], s * src_c[0] + c * src_c[1]])
    aligned = src @ np.array([[c, s], [-s, c]]) + t
    return MarkerAlignment(
        slam_in_markers=np.array([t[0], t[1], yaw]),
        marker_ids=tuple(used),
        sightings=counts.astype(np.int64),
        residuals=np.linalg.norm(aligned - dst, axis=1),
    )


def transform_grid(grid: OccupancyGrid, old_in_new) -> OccupancyGrid:
    """Resample ``grid`` into a frame where its old frame has pose ``old_in_new`` (3,).

    The result is axis-aligned (origin yaw 0) with the same resolution, covers the whole
    transformed grid, takes each cell from the nearest source cell and is unknown elsewhere.
    """
    old_in_new = np.asarray(old_in_new, float)
    res = grid.resolution
    h, w = grid.data.shape
    corners_grid = np.array([[0, 0], [w, 0], [0, h], [w, h]], float) * res
    origin = np.asarray(grid.origin, float)
    corners_old = compose(origin, np.column_stack([corners_grid, np.zeros(4)]))
    corners_new = compose(old_in_new, corners_old)[:, :2]
    lo = np.floor(corners_new.min(axis=0) / res) * res
    hi = corners_new.max(axis=0)
    nw, nh = (int(math.ceil(v)) for v in (hi - lo) / res)
    cols, rows = np.meshgrid(np.arange(nw), np.arange(nh))
    centres = np.stack([lo[0] + (cols + 0.5) * res, lo[1] + (rows + 0.5) * res, np.zeros(cols.shape)], axis=-1)
    in_old = compose(inverse(old_in_new), centres)
    r, c = grid.world_to_cell(in_old[..., :2])
    inside = grid.in_bounds(r, c)
    data = np.full((nh, nw), UNKNOWN, np.int8)
    data[inside] = grid.data[r[inside], c[inside]]
    return OccupancyGrid(data, res, (float(lo[0]), float(lo[1]), 0.0))
