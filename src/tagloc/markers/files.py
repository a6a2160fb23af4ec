"""Marker detection on image files (or frames from a recording): detections, marker poses and the robot pose
per image."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from tagloc.errors import InputError
from tagloc.geometry import rpy_from_matrix
from tagloc.markers.camera import DEFAULT_CAMERA_IN_BASE, CameraModel
from tagloc.markers.database import MarkerDatabase
from tagloc.markers.detection import DetectorConfig, MarkerDetector
from tagloc.markers.localize import MarkerLocalizer, MarkerLocalizerConfig
from tagloc.markers.pose import solve_ippe


def read_gray(path: str | Path) -> np.ndarray:
    """Read an image file as 8-bit grey; InputError naming the file when it cannot be read."""
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InputError(f"{path}: cannot read image (missing file or unknown format)")
    return img


def _pose_dict(t: np.ndarray) -> dict:
    return {"xyz": [float(v) for v in t[:3, 3]], "rpy": [float(v) for v in rpy_from_matrix(t[:3, :3])]}


def detect_files(
    paths,
    camera: CameraModel,
    markers: MarkerDatabase | None = None,
    dictionary: str | None = None,
    size: float = 0.20,
    camera_in_base=DEFAULT_CAMERA_IN_BASE,
    localizer_config: MarkerLocalizerConfig | None = None,
) -> list[dict]:
    """Detect markers in image files.

    Parameters
    ----------
    paths : iterable of path
    camera : CameraModel
        Every image must have its size.
    markers : MarkerDatabase, optional
        With it, markers are gated and the robot pose ``base_in_map`` is computed.
    dictionary : str, optional
        Marker family; default the database's (first) dictionary, else ``DICT_APRILTAG_36h11``.
    size : float
        Marker side [m] for markers not in the database.
    camera_in_base : (6,) or (4, 4)
        Optical frame in base_link.
    localizer_config : MarkerLocalizerConfig, optional
        Gating and solver (default: ``MarkerLocalizerConfig()``).

    Returns
    -------
    list of dict
        One per image: ``{"image", "markers": [{"id", "corners", "marker_in_camera": {"xyz", "rpy"},
        "accepted", "reason", "quality": {...}}], "base_in_map": [x, y, yaw] or None}``, plus
        ``"error"`` (one line) when the image could not be used. Units: m, rad, px.
    """
    frames = ((str(path), {}, lambda path=path: read_gray(path)) for path in paths)
    return detect_frames(frames, camera, markers, dictionary, size, camera_in_base, localizer_config)


def detect_frames(
    frames,
    camera: CameraModel,
    markers: MarkerDatabase | None = None,
    dictionary: str | None = None,
    size: float = 0.20,
    camera_in_base=DEFAULT_CAMERA_IN_BASE,
    localizer_config: MarkerLocalizerConfig | None = None,
) -> list[dict]:
    """:func:`detect_files` on ``frames``: ``(name, extra, load)`` triples, ``load()`` giving the image.

    ``extra`` (a dict, e.g. ``{"stamp": t}`` for a frame from a recording) is merged into the frame's
    record; an InputError from ``load`` or the detector becomes the record's ``"error"``.
    """
    if dictionary is None:
        dictionary = markers.dictionaries[0] if markers is not None and len(markers) else DetectorConfig().dictionary
    detector = MarkerDetector(DetectorConfig(dictionary=dictionary), camera)
    localizer = None
    if markers is not None:
        config = localizer_config if localizer_config is not None else MarkerLocalizerConfig()
        localizer = MarkerLocalizer(config, camera, camera_in_base, markers, detector)
    results = []
    for name, extra, load in frames:
        entry = {"image": name, **extra, "markers": [], "base_in_map": None}
        try:
            detections = detector.detect(load(), name)
        except InputError as exc:
            entry["error"] = str(exc)
            results.append(entry)
            continue
        if localizer is not None:
            observations, fix = localizer.observe(detections)
        else:
            observations, fix = [None] * len(detections), None
        for det, obs in zip(detections, observations, strict=True):
            if obs is not None and obs.marker_in_camera is not None:
                marker_in_camera = obs.marker_in_camera
            else:
                side = obs.marker.size if obs is not None and obs.marker is not None else size
                marker_in_camera = solve_ippe(camera, det.corners, side).marker_in_camera
            entry["markers"].append(
                {
                    "id": det.id,
                    "corners": [[float(u), float(v)] for u, v in det.corners],
                    "marker_in_camera": _pose_dict(marker_in_camera),
                    "accepted": bool(obs.accepted) if obs is not None else False,
                    "reason": obs.reason if obs is not None else "no_database",
                    "quality": {"side_px": det.side_px, "contrast": det.contrast, "edge_rms": det.edge_rms},
                }
            )
        if fix is not None:
            entry["base_in_map"] = [float(v) for v in fix.base_in_map]
            entry["marker_ids"] = list(fix.marker_ids)
        results.append(entry)
    return results
