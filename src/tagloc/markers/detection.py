"""Marker detection: OpenCV's ArUco detector plus our edge-fit corner refinement.

OpenCV finds the quads and decodes the ids. Its corner refiners are biased on the outer corner of
a dark square (``cornerSubPix`` pulls an L-corner inwards by about 0.1 px, more with blur; the
AprilTag refiner reports corners +0.5 px off in OpenCV's pixel convention). The default
refinement here, ``edges``, fits a straight line to each side of the black square instead: along
each side, the 50 % grey crossing of a profile across the edge is an unbiased edge point for any
symmetric blur; the points are undistorted with the camera model (so curved edges become
straight), fitted with a total-least-squares line, and adjacent lines are intersected. Measured
on rendered images it is unbiased (see ``docs/markers.md``).

Pixel coordinates follow OpenCV: origin at the centre of the top-left pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tagloc.config import check_range
from tagloc.errors import ConfigError, InputError
from tagloc.markers.camera import CameraModel
from tagloc.markers.dictionaries import DEFAULT_DICTIONARY, check_dictionary, get_dictionary, marker_cells

CORNER_REFINEMENTS = ("edges", "subpix", "contour", "apriltag", "none")
_OPENCV_REFINE = {
    "edges": cv2.aruco.CORNER_REFINE_NONE,
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
    "none": cv2.aruco.CORNER_REFINE_NONE,
}
# Our field name -> OpenCV DetectorParameters attribute.
_OPENCV_FIELDS = {
    "adaptive_thresh_win_size_min": "adaptiveThreshWinSizeMin",
    "adaptive_thresh_win_size_max": "adaptiveThreshWinSizeMax",
    "adaptive_thresh_win_size_step": "adaptiveThreshWinSizeStep",
    "adaptive_thresh_constant": "adaptiveThreshConstant",
    "min_marker_perimeter_rate": "minMarkerPerimeterRate",
    "max_marker_perimeter_rate": "maxMarkerPerimeterRate",
    "polygonal_approx_accuracy_rate": "polygonalApproxAccuracyRate",
    "min_corner_distance_rate": "minCornerDistanceRate",
    "min_distance_to_border": "minDistanceToBorder",
    "min_marker_distance_rate": "minMarkerDistanceRate",
    "corner_refinement_win_size": "cornerRefinementWinSize",
    "corner_refinement_max_iterations": "cornerRefinementMaxIterations",
    "corner_refinement_min_accuracy": "cornerRefinementMinAccuracy",
    "perspective_remove_pixel_per_cell": "perspectiveRemovePixelPerCell",
    "max_erroneous_bits_in_border_rate": "maxErroneousBitsInBorderRate",
    "error_correction_rate": "errorCorrectionRate",
    "april_tag_quad_decimate": "aprilTagQuadDecimate",
    "detect_inverted_marker": "detectInvertedMarker",
    "use_aruco3_detection": "useAruco3Detection",
}


@dataclass(frozen=True)
class DetectorConfig:
    """Detector parameters.

    The OpenCV ``DetectorParameters`` are exposed under snake_case names with OpenCV's defaults
    (e.g. ``adaptive_thresh_win_size_min`` = ``adaptiveThreshWinSizeMin``).

    Parameters
    ----------
    dictionary : str
        Marker family, e.g. ``DICT_APRILTAG_36h11`` or ``DICT_5X5_1000`` (Ubiquity's fiducials).
    corner_refinement : str
        ``edges`` (ours, default), or OpenCV's ``subpix``, ``contour``, ``apriltag``, ``none``.
    edge_samples : int
        Edge points per side for ``edges``.
    edge_min_contrast : float
        Grey-level step below which an edge profile is ignored.
    """

    dictionary: str = DEFAULT_DICTIONARY
    corner_refinement: str = "edges"
    edge_samples: int = 12
    edge_min_contrast: float = 15.0
    adaptive_thresh_win_size_min: int = 3
    adaptive_thresh_win_size_max: int = 23
    adaptive_thresh_win_size_step: int = 10
    adaptive_thresh_constant: float = 7.0
    min_marker_perimeter_rate: float = 0.03
    max_marker_perimeter_rate: float = 4.0
    polygonal_approx_accuracy_rate: float = 0.03
    min_corner_distance_rate: float = 0.05
    min_distance_to_border: int = 3
    min_marker_distance_rate: float = 0.125
    corner_refinement_win_size: int = 5
    corner_refinement_max_iterations: int = 30
    corner_refinement_min_accuracy: float = 0.1
    perspective_remove_pixel_per_cell: int = 4
    max_erroneous_bits_in_border_rate: float = 0.35
    error_correction_rate: float = 0.6
    april_tag_quad_decimate: float = 0.0
    detect_inverted_marker: bool = False
    use_aruco3_detection: bool = False

    def __post_init__(self):
        try:
            check_dictionary(self.dictionary)
        except ConfigError as exc:
            raise ValueError(str(exc)) from None
        if self.corner_refinement not in CORNER_REFINEMENTS:
            raise ValueError(
                f"corner_refinement={self.corner_refinement!r} is not one of {', '.join(CORNER_REFINEMENTS)}"
            )
        check_range("edge_samples", self.edge_samples, 3, 200)
        check_range("edge_min_contrast", self.edge_min_contrast, 0.0, 255.0)
        check_range("adaptive_thresh_win_size_min", self.adaptive_thresh_win_size_min, 3)
        check_range(
            "adaptive_thresh_win_size_max", self.adaptive_thresh_win_size_max, self.adaptive_thresh_win_size_min
        )
        check_range("adaptive_thresh_win_size_step", self.adaptive_thresh_win_size_step, 1)
        check_range("min_marker_perimeter_rate", self.min_marker_perimeter_rate, 0.0)
        check_range("max_marker_perimeter_rate", self.max_marker_perimeter_rate, self.min_marker_perimeter_rate)
        check_range("error_correction_rate", self.error_correction_rate, 0.0, 1.0)
        check_range("april_tag_quad_decimate", self.april_tag_quad_decimate, 0.0)

    def opencv_parameters(self) -> cv2.aruco.DetectorParameters:
        """The equivalent ``cv2.aruco.DetectorParameters``."""
        params = cv2.aruco.DetectorParameters()
        for ours, theirs in _OPENCV_FIELDS.items():
            setattr(params, theirs, getattr(self, ours))
        params.cornerRefinementMethod = _OPENCV_REFINE[self.corner_refinement]
        return params


@dataclass(frozen=True)
class Detection:
    """One detected marker.

    Attributes
    ----------
    id : int
        Marker id in the dictionary.
    corners : ndarray, shape (4, 2)
        Corners of the black square [px] in the image, OpenCV's order (top-left, top-right,
        bottom-right, bottom-left of the printed marker).
    side_px : float
        Mean side length [px].
    contrast : float
        Median grey step between the black border and the white quiet zone.
    edge_rms : float
        RMS distance [px] of the measured edge points from the straight sides (after
        undistortion); a quality figure: small for a clean, flat, sharp marker. NaN when no edge
        profile had enough contrast.
    """

    id: int
    corners: np.ndarray
    side_px: float
    contrast: float
    edge_rms: float


def as_gray(image, source: str = "image") -> np.ndarray:
    """A uint8 grey image from a grey or BGR(A) uint8 array; InputError otherwise."""
    if not isinstance(image, np.ndarray) or image.size == 0:
        raise InputError(f"{source}: expected a non-empty image array")
    if image.dtype != np.uint8:
        raise InputError(f"{source}: expected an 8-bit image, got dtype {image.dtype}")
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY)
    if image.ndim == 3 and image.shape[2] == 1:
        return image[:, :, 0]
    raise InputError(f"{source}: unsupported image shape {image.shape}")


class MarkerDetector:
    """ArUco/AprilTag detector with configurable dictionary and corner refinement.

    Parameters
    ----------
    config : DetectorConfig
    camera : CameraModel, optional
        Used to undistort edge points (``edges`` refinement) and to check the image size.
    """

    def __init__(self, config: DetectorConfig = DetectorConfig(), camera: CameraModel | None = None):
        self.config = config
        self.camera = camera
        self._cells = marker_cells(config.dictionary)
        self._detector = cv2.aruco.ArucoDetector(get_dictionary(config.dictionary), config.opencv_parameters())

    def detect(self, image, source: str = "image") -> list[Detection]:
        """Detect all markers in ``image`` (grey or BGR uint8)."""
        gray = as_gray(image, source)
        if self.camera is not None:
            self.camera.check_image(gray, source)
        corners, ids, _ = self._detector.detectMarkers(gray)
        if ids is None:
            return []
        return [self._finish(gray, int(i), c.reshape(4, 2)) for i, c in zip(ids.ravel(), corners, strict=True)]

    def detect_in_rois(self, image, rois, source: str = "image") -> list[Detection]:
        """Detect markers inside regions of interest only (the filter's predicted marker positions).

        Parameters
        ----------
        rois : iterable of (x0, y0, x1, y1)
            Pixel boxes (inclusive, clipped to the image). A marker found in several boxes is kept once.
        """
        gray = as_gray(image, source)
        if self.camera is not None:
            self.camera.check_image(gray, source)
        h, w = gray.shape
        found: dict[int, Detection] = {}
        for x0, y0, x1, y1 in rois:
            x0, y0 = max(int(x0), 0), max(int(y0), 0)
            x1, y1 = min(int(x1), w - 1), min(int(y1), h - 1)
            if x1 - x0 < 8 or y1 - y0 < 8:
                continue
            corners, ids, _ = self._detector.detectMarkers(gray[y0 : y1 + 1, x0 : x1 + 1])
            if ids is None:
                continue
            for i, c in zip(ids.ravel(), corners, strict=True):
                if int(i) not in found:
                    found[int(i)] = self._finish(gray, int(i), c.reshape(4, 2) + [x0, y0])
        return list(found.values())

    def _finish(self, gray: np.ndarray, marker_id: int, corners: np.ndarray) -> Detection:
        corners = corners.astype(float)
        if self.config.corner_refinement == "edges":
            corners, contrast, rms = refine_corners_edges(
                gray, corners, self._cells, self.camera, self.config.edge_samples, self.config.edge_min_contrast
            )
        else:
            _, contrast, rms = fit_edges(gray, corners, self._cells, self.camera, self.config.edge_samples, 0.0)
        side = float(np.mean(np.linalg.norm(corners - np.roll(corners, 1, axis=0), axis=1)))
        return Detection(marker_id, corners, side, contrast, rms)


def fit_edges(gray, corners, cells, camera=None, samples=12, min_contrast=15.0):
    """Fit a line to each side of the black square.

    Parameters
    ----------
    gray : ndarray (H, W) uint8
    corners : ndarray (4, 2)
        Current corner estimate [px], clockwise in the image.
    cells : int
        Black-square side in cells (sets how far across the edge the profile reaches).
    camera : CameraModel or None
        Edge points are undistorted with it before fitting.

    Returns
    -------
    lines : ndarray (4, 3) or None
        ``(a, b, c)`` with ``a x + b y = c``, unit normal, in undistorted pixels; None when a side
        has fewer than 3 usable edge points.
    contrast : float
        Median grey step across the edges.
    rms : float
        RMS residual [px] of the edge points from their lines (NaN without lines).
    """
    start = corners
    end = np.roll(corners, -1, axis=0)
    side = np.linalg.norm(end - start, axis=1)
    cell = float(np.mean(side)) / cells
    half = float(np.clip(0.45 * cell, 1.0, 6.0))
    step = 0.25
    offsets = np.arange(-half, half + 1e-9, step)
    t = np.linspace(0.2, 0.8, int(samples))
    direction = (end - start) / side[:, None]
    normal = np.c_[direction[:, 1], -direction[:, 0]]  # outward for a clockwise quad (y down)
    base = start[:, None, :] + t[None, :, None] * (end - start)[:, None, :]  # (4, S, 2)
    pts = base[:, :, None, :] + offsets[None, None, :, None] * normal[:, None, None, :]  # (4, S, L, 2)
    flat = pts.reshape(-1, len(offsets), 2).astype(np.float32)
    prof = cv2.remap(gray, flat[..., 0], flat[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    prof = prof.astype(float)
    if np.mean(prof[:, -3:]) < np.mean(prof[:, :3]):
        prof = prof[:, ::-1]  # counter-clockwise quad: profiles run bright to dark
        offsets_used = offsets[::-1]
    else:
        offsets_used = offsets
    lo, hi = prof[:, :3].mean(axis=1), prof[:, -3:].mean(axis=1)
    step_size = hi - lo
    contrast = float(np.median(step_size))
    ok = step_size >= max(min_contrast, 1e-6)
    # Area under the normalised profile: for a step at e it is (end - e), whatever the blur
    # (if symmetric) and the pixel phase, unlike a threshold crossing on interpolated pixels.
    norm = np.clip((prof - lo[:, None]) / np.where(ok, step_size, 1.0)[:, None], -0.5, 1.5)
    area = step * (norm.sum(axis=1) - 0.5 * (norm[:, 0] + norm[:, -1]))
    s = offsets_used[-1] - np.sign(offsets_used[-1] - offsets_used[0]) * area
    ok &= np.abs(s) < half
    edge = base.reshape(-1, 2) + s[:, None] * np.repeat(normal, len(t), axis=0)
    if camera is not None and camera.has_distortion:
        edge = camera.undistort_pixels(edge)
    ok = ok.reshape(4, -1)
    edge = edge.reshape(4, -1, 2)
    lines = np.zeros((4, 3))
    residuals = []
    for i in range(4):
        e = edge[i][ok[i]]
        if len(e) < 3:
            return None, contrast, float("nan")
        mean = e.mean(axis=0)
        _, _, vt = np.linalg.svd(e - mean, full_matrices=False)
        n = vt[1]
        lines[i] = [n[0], n[1], n @ mean]
        residuals.append((e - mean) @ n)
    r = np.concatenate(residuals)
    return lines, contrast, float(np.sqrt(np.mean(r * r)))


def _intersect(lines: np.ndarray) -> np.ndarray | None:
    """Corner i = intersection of side i-1 and side i; None when two adjacent sides are parallel."""
    out = np.zeros((4, 2))
    for i in range(4):
        a = np.array([lines[i - 1, :2], lines[i, :2]])
        if abs(np.linalg.det(a)) < 1e-6:
            return None
        out[i] = np.linalg.solve(a, [lines[i - 1, 2], lines[i, 2]])
    return out


def refine_corners_edges(gray, corners, cells, camera=None, samples=12, min_contrast=15.0, iterations=2):
    """Refine quad corners by intersecting edge-fitted lines (see module docstring).

    Returns ``(corners (4, 2) [px, distorted image], contrast, edge_rms)``. Falls back to the input
    corners when the fit fails or moves a corner by more than half a cell.
    """
    initial = np.asarray(corners, float)
    current = initial
    cell = float(np.mean(np.linalg.norm(initial - np.roll(initial, 1, axis=0), axis=1))) / cells
    contrast, rms = float("nan"), float("nan")
    for _ in range(iterations):
        lines, contrast, rms = fit_edges(gray, current, cells, camera, samples, min_contrast)
        if lines is None:
            return initial, contrast, rms
        ideal = _intersect(lines)
        if ideal is None:
            return initial, contrast, rms
        if camera is not None and camera.has_distortion:
            xy = (ideal - [camera.cx, camera.cy]) / [camera.fx, camera.fy]
            xy[:, 0] -= camera.K[0, 1] * xy[:, 1] / camera.fx
            ideal = camera.project(np.c_[xy, np.ones(4)])
        if np.max(np.linalg.norm(ideal - initial, axis=1)) > 0.5 * cell:
            return initial, contrast, rms
        current = ideal
    return current, contrast, rms
