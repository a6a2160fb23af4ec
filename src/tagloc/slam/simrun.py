"""SLAM on simulator run logs (``tagloc simulate --out RUN``): scans, marker sightings, ground-truth checks.

A run directory gives the LiDAR scans with their odometry (``scans.npz``), and with a camera the
ceiling-camera frames (``camera.npz`` + PNGs). Markers are detected in every frame with
``tagloc.markers`` (the run's camera model, mount and marker dictionary). Each accepted marker
yields its position in base_link. Chained with the SLAM pose at the frame time (the nearest earlier
scan plus the odometry increment), that is a sighting in the SLAM frame for
:func:`tagloc.slam.align.align_to_markers`. The run's ground truth (``base_in_map`` of the scans,
the world's walls) is used only to report errors, never by SLAM.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tagloc.geometry import compose, relative
from tagloc.maps import OccupancyGrid


@dataclass(frozen=True, eq=False)
class SimScans:
    """Scans of a run, ready for :func:`tagloc.slam.run_slam` (arrays as its parameters)."""

    times: np.ndarray
    ranges: np.ndarray
    angles: np.ndarray
    valid: np.ndarray
    odom_poses: np.ndarray
    laser_in_base: np.ndarray
    truth: np.ndarray
    duration: float


def is_sim_run(path: str | Path) -> bool:
    """True for a directory holding a simulator ``meta.json``."""
    return (Path(path) / "meta.json").is_file()


def sim_scans(run) -> SimScans:
    """The LiDAR stream of a :class:`tagloc.sim.log.RunLog`; no-return beams (inf) are invalid."""
    from tagloc.errors import FormatError

    s = run.scans
    if s is None or len(s["stamp"]) < 2:
        raise FormatError(f"{run.path}: the run has no LiDAR scans to map")
    ranges = np.asarray(s["ranges"], float)
    n = ranges.shape[1]
    angles = float(s["angle_min"]) + float(s["angle_increment"]) * np.arange(n)
    valid = np.isfinite(ranges) & (ranges >= float(s["range_min"])) & (ranges <= float(s["range_max"]))
    times = np.asarray(s["stamp"], float)
    return SimScans(times=times, ranges=np.where(np.isfinite(ranges), ranges, 0.0), angles=angles, valid=valid,
                    odom_poses=np.asarray(s["base_in_odom"], float),
                    laser_in_base=np.asarray(s["laser_in_base"], float),
                    truth=np.asarray(s["base_in_map"], float), duration=float(times[-1] - times[0]))


def marker_database(meta: dict):
    """The run's marker table as a :class:`tagloc.markers.database.MarkerDatabase`."""
    from tagloc.markers.database import Marker, MarkerDatabase

    return MarkerDatabase(
        [Marker(id=int(m["id"]), x=m["x"], y=m["y"], z=m["z"], yaw=m["yaw"], size=m["size"],
                dictionary=meta["marker_dictionary"]) for m in meta["markers"]],
        source=f"markers of run {meta.get('world')}",
    )


def marker_sightings(run, scan_times, scan_poses, scan_odom, progress: bool = False):
    """Detect markers in every camera frame and place them in the SLAM frame.

    Parameters
    ----------
    run : RunLog
    scan_times : ndarray, shape (N,)
    scan_poses : ndarray, shape (N, 3)
        base_link in the SLAM frame at each scan.
    scan_odom : ndarray, shape (N, 3)
        base_link in odom at each scan.

    Returns
    -------
    ids : ndarray of int, shape (K,)
    xy_in_slam : ndarray, shape (K, 2)
    summary : dict
        Frames, frames with an accepted marker, accepted/rejected counts.
    """
    from tagloc.markers.camera import load_camera
    from tagloc.markers.detection import DetectorConfig, MarkerDetector
    from tagloc.markers.localize import MarkerLocalizer, MarkerLocalizerConfig

    if run.camera is None or not run.meta.get("camera"):
        return np.zeros(0, int), np.zeros((0, 2)), {"frames": 0}
    cam_cfg = run.meta["camera"]
    camera = load_camera(cam_cfg["camera"])
    db = marker_database(run.meta)
    detector = MarkerDetector(DetectorConfig(dictionary=run.meta["marker_dictionary"]), camera)
    loc = MarkerLocalizer(MarkerLocalizerConfig(), camera, cam_cfg["camera_in_base"], db, detector)
    stamps = np.asarray(run.camera["stamp"], float)
    frame_odom = np.asarray(run.camera["base_in_odom"], float)
    frames = range(len(stamps))
    if progress:
        from tqdm import tqdm

        frames = tqdm(frames, desc="markers", unit="frame", mininterval=1.0)
    ids, xy, seen = [], [], 0
    for k in frames:
        obs, _ = loc.locate(run.camera_frame(k), f"frame {k}")
        accepted = [o for o in obs if o.accepted]
        if not accepted:
            continue
        seen += 1
        j = int(np.clip(np.searchsorted(scan_times, stamps[k], side="right") - 1, 0, len(scan_times) - 1))
        base_in_slam = compose(scan_poses[j], relative(scan_odom[j], frame_odom[k]))
        for o in accepted:
            m = o.marker
            marker_in_base = relative(o.base_in_map, np.array([m.x, m.y, m.yaw]))
            ids.append(m.id)
            xy.append(compose(base_in_slam, marker_in_base)[:2])
    summary = {"frames": len(stamps), "frames_with_markers": seen, **loc.rejection_summary()}
    return np.array(ids, int), np.array(xy, float).reshape(-1, 2), summary


def wall_errors(grid: OccupancyGrid, segments: np.ndarray, max_dist: float = 1.0) -> dict:
    """Distances [m] from the centre of each occupied cell of ``grid`` to the nearest true wall segment.

    ``segments`` (S, 4) are every edge the LiDAR can hit (walls, doors, obstacles, rooms behind
    doors), in the grid's frame. A perfect map scores about ``resolution / sqrt(12)`` (the spread
    of cell centres around a wall).
    Distances are capped at ``max_dist``; ``wall_far_fraction`` is the share of cells at the cap.
    """
    from tagloc.sim.world import point_segment_distance

    rows, cols = np.nonzero(grid.occupied)
    xy = grid.cell_to_world(rows, cols)
    d = np.empty(len(xy))
    for k in range(0, len(xy), 2048):
        d[k:k + 2048] = point_segment_distance(xy[k:k + 2048], segments).min(axis=-1)
    d = np.minimum(d, max_dist)
    return {
        "wall_rms_m": float(np.sqrt(np.mean(d**2))),
        "wall_median_m": float(np.median(d)),
        "wall_p95_m": float(np.percentile(d, 95)),
        "wall_far_fraction": float(np.mean(d >= max_dist)),
        "wall_cells": int(len(d)),
    }
