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
import numba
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
# A corner moving less than this [px] in an edge-fit iteration needs no further iteration.
_SETTLED_PX = 0.15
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
    corners = np.ascontiguousarray(corners, dtype=np.float64)
    side = np.sqrt(np.sum((np.roll(corners, -1, axis=0) - corners) ** 2, axis=1))
    half = float(np.clip(0.45 * float(np.mean(side)) / cells, 1.0, 6.0))
    edge, ok, steps = _edge_points(np.ascontiguousarray(gray), corners, half, 0.25, int(samples), float(min_contrast))
    contrast = float(np.median(steps))
    if camera is not None and camera.has_distortion:
        edge = camera.undistort_pixels(edge)
    lines, rms = _fit_lines(edge.reshape(4, -1, 2), ok.reshape(4, -1))
    if lines is None:
        return None, contrast, float("nan")
    return lines, contrast, rms


@numba.njit(cache=True)
def _bilinear(gray, x, y):
    h, w = gray.shape
    x = min(max(x, 0.0), w - 1.0)
    y = min(max(y, 0.0), h - 1.0)
    x0, y0 = min(int(x), w - 2), min(int(y), h - 2)
    fx, fy = x - x0, y - y0
    top = (1.0 - fx) * gray[y0, x0] + fx * gray[y0, x0 + 1]
    bottom = (1.0 - fx) * gray[y0 + 1, x0] + fx * gray[y0 + 1, x0 + 1]
    return (1.0 - fy) * top + fy * bottom


@numba.njit(cache=True)
def _edge_points(gray, corners, half, step, samples, min_contrast):
    """Edge points (4·S, 2) along the 4 sides, their validity (4·S,) and grey steps (4·S,).

    For each of ``samples`` points along a side (20 % to 80 % of its length), a profile across the
    edge from inside (dark) to outside (bright) is sampled bilinearly every ``step`` px over
    ``±half`` px. The area under the normalised profile, ``∫ (I - lo) / (hi - lo)``, equals
    ``end - e`` for a step at ``e``, whatever the blur (if symmetric) and the pixel phase — unlike a
    threshold crossing on interpolated pixels, which is biased by up to 0.1 px on a sharp edge.
    """
    n_prof = int(np.floor(2.0 * half / step + 1e-9)) + 1
    last = -half + (n_prof - 1) * step
    area2 = 0.0
    for k in range(4):
        j = (k + 1) % 4
        area2 += corners[k, 0] * corners[j, 1] - corners[j, 0] * corners[k, 1]
    sign = 1.0 if area2 > 0 else -1.0  # clockwise in the image (y down): (dy, -dx) points outwards
    edge = np.empty((4 * samples, 2))
    ok = np.zeros(4 * samples, np.bool_)
    steps = np.empty(4 * samples)
    prof = np.empty(n_prof)
    for k in range(4):
        x0, y0 = corners[k, 0], corners[k, 1]
        dx, dy = corners[(k + 1) % 4, 0] - x0, corners[(k + 1) % 4, 1] - y0
        length = np.sqrt(dx * dx + dy * dy)
        nx, ny = sign * dy / length, -sign * dx / length
        for m in range(samples):
            t = 0.2 + 0.6 * m / (samples - 1)
            bx, by = x0 + t * dx, y0 + t * dy
            for i in range(n_prof):
                o = -half + i * step
                prof[i] = _bilinear(gray, bx + o * nx, by + o * ny)
            lo = (prof[0] + prof[1] + prof[2]) / 3.0
            hi = (prof[n_prof - 3] + prof[n_prof - 2] + prof[n_prof - 1]) / 3.0
            idx = k * samples + m
            steps[idx] = hi - lo
            edge[idx, 0], edge[idx, 1] = bx, by
            if hi - lo < max(min_contrast, 1e-6):
                continue
            area = 0.0
            for i in range(n_prof):
                v = min(max((prof[i] - lo) / (hi - lo), -0.5), 1.5)
                area += v if 0 < i < n_prof - 1 else 0.5 * v
            s = last - step * area
            if abs(s) < half:
                ok[idx] = True
                edge[idx, 0], edge[idx, 1] = bx + s * nx, by + s * ny
    return edge, ok, steps


@numba.njit(cache=True)
def _fit_lines_kernel(edge, ok):
    lines = np.zeros((4, 3))
    total, count_all = 0.0, 0
    for k in range(4):
        n, mx, my = 0, 0.0, 0.0
        for m in range(edge.shape[1]):
            if ok[k, m]:
                n += 1
                mx += edge[k, m, 0]
                my += edge[k, m, 1]
        if n < 3:
            return lines, -1.0
        mx, my = mx / n, my / n
        sxx, syy, sxy = 0.0, 0.0, 0.0
        for m in range(edge.shape[1]):
            if ok[k, m]:
                ex, ey = edge[k, m, 0] - mx, edge[k, m, 1] - my
                sxx += ex * ex
                syy += ey * ey
                sxy += ex * ey
        theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # direction of the major axis
        a, b = -np.sin(theta), np.cos(theta)
        lines[k, 0], lines[k, 1], lines[k, 2] = a, b, a * mx + b * my
        for m in range(edge.shape[1]):
            if ok[k, m]:
                r = a * (edge[k, m, 0] - mx) + b * (edge[k, m, 1] - my)
                total += r * r
                count_all += 1
    return lines, np.sqrt(total / count_all)


def _fit_lines(edge, ok):
    """Total-least-squares line per side: ``(lines (4, 3), rms)`` or ``(None, nan)`` if a side has < 3 points."""
    lines, rms = _fit_lines_kernel(np.ascontiguousarray(edge, dtype=np.float64), np.ascontiguousarray(ok))
    return (None, float("nan")) if rms < 0 else (lines, float(rms))


@numba.njit(cache=True)
def _intersect_kernel(lines):
    out = np.empty((4, 2))
    for i in range(4):
        a0, b0, c0 = lines[i - 1, 0], lines[i - 1, 1], lines[i - 1, 2]
        a1, b1, c1 = lines[i, 0], lines[i, 1], lines[i, 2]
        det = a0 * b1 - b0 * a1
        if abs(det) < 1e-6:
            return out, False
        out[i, 0] = (c0 * b1 - b0 * c1) / det
        out[i, 1] = (a0 * c1 - c0 * a1) / det
    return out, True


def _intersect(lines: np.ndarray) -> np.ndarray | None:
    """Corner i = intersection of side i-1 and side i; None when two adjacent sides are parallel."""
    out, ok = _intersect_kernel(lines)
    return out if ok else None


def refine_corners_edges(gray, corners, cells, camera=None, samples=12, min_contrast=15.0, iterations=2):
    """Refine quad corners by intersecting edge-fitted lines (see module docstring).

    The edge profiles are centred on the current sides, so a fit is repeated (up to
    ``iterations`` times) while it moves a corner by ``_SETTLED_PX`` or more.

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
        moved = np.max(np.abs(ideal - current))
        current = ideal
        if moved < _SETTLED_PX:
            break
    return current, contrast, rms
