"""Camera intrinsics from a printed ChArUco board (``tagloc camera board|calibrate``).

A ChArUco board is a chessboard whose white squares hold ArUco markers: the markers name the
chessboard corners, so a view that shows only part of the board still gives labelled corners,
and the corners (saddle points) are located to a fraction of a pixel. Detection is OpenCV's
``cv2.aruco.CharucoDetector``; the intrinsics (K and the distortion) come from
``cv2.calibrateCameraExtended`` on the labelled corners of all views.

Board frame: x along the ``squares_x`` columns, y along the ``squares_y`` rows, z into the board,
origin at the outer corner of the first square (OpenCV's ``CharucoBoard``); units metres. Board
image pixel ``(u, v)`` shows the board point ``((u + 0.5) / ppm, (v + 0.5) / ppm)`` for ``ppm``
pixels per metre.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from tagloc.config import check_range, load_config
from tagloc.errors import ConfigError, InputError
from tagloc.markers.camera import DISTORTION_MODELS, CameraModel
from tagloc.markers.dictionaries import check_dictionary, dictionary_length, get_dictionary


@dataclass(frozen=True)
class BoardConfig:
    """A ChArUco board. The default (224 × 160 mm, 24 inner corners) fits A4 landscape.

    Parameters
    ----------
    squares_x, squares_y : int
        Chessboard squares along x (columns) and y (rows).
    square_length : float
        Side of a chessboard square [m], as printed (measure it on the print).
    marker_length : float
        Side of the black square of each ArUco marker [m]; smaller than ``square_length``.
    dictionary : str
        ArUco dictionary of the markers (it must hold ``squares_x · squares_y / 2`` of them).
    """

    squares_x: int = 7
    squares_y: int = 5
    square_length: float = 0.032
    marker_length: float = 0.024
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self):
        check_range("squares_x", self.squares_x, 3)
        check_range("squares_y", self.squares_y, 3)
        check_range("square_length", self.square_length, 1e-4)
        check_range("marker_length", self.marker_length, 1e-4, 0.95 * self.square_length)
        try:
            check_dictionary(self.dictionary)
        except ConfigError as exc:
            raise ValueError(str(exc)) from None
        need = self.squares_x * self.squares_y // 2
        if dictionary_length(self.dictionary) < need:
            raise ValueError(f"dictionary {self.dictionary} has fewer than the {need} markers the board needs")

    @property
    def size(self) -> tuple[float, float]:
        """Board width and height [m]."""
        return (self.squares_x * self.square_length, self.squares_y * self.square_length)

    @property
    def corners(self) -> int:
        """Number of inner chessboard corners."""
        return (self.squares_x - 1) * (self.squares_y - 1)


def load_board(spec: str | Path | None) -> BoardConfig:
    """The default board (``None``), or a board YAML with :class:`BoardConfig`'s keys."""
    return BoardConfig() if spec is None else load_config(BoardConfig, spec)


def charuco_board(board: BoardConfig) -> cv2.aruco.CharucoBoard:
    """The OpenCV board object."""
    return cv2.aruco.CharucoBoard(
        (board.squares_x, board.squares_y), board.square_length, board.marker_length, get_dictionary(board.dictionary)
    )


def board_image(board: BoardConfig, pixels_per_square: int = 100) -> np.ndarray:
    """The board, (squares_y · p, squares_x · p) uint8, no margin (``p = pixels_per_square``)."""
    if pixels_per_square < 10:
        raise ConfigError(f"pixels_per_square={pixels_per_square} must be at least 10")
    size = (board.squares_x * pixels_per_square, board.squares_y * pixels_per_square)
    try:
        return charuco_board(board).generateImage(size, marginSize=0, borderBits=1)
    except cv2.error:
        raise ConfigError(
            f"OpenCV cannot draw the board at {pixels_per_square} px per square (markers do not fit the pixel "
            "grid); choose another resolution"
        ) from None


def detect_board(image: np.ndarray, board: BoardConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The board corners seen in one grey image.

    Returns
    -------
    ids : ndarray (N,) int
        Chessboard corner ids (row-major over the inner corners).
    object_points : ndarray (N, 3)
        The corners in the board frame [m] (z = 0).
    image_points : ndarray (N, 2)
        Their pixels [px] (N = 0 when the board is not seen).
    """
    if not isinstance(image, np.ndarray) or image.ndim != 2 or image.dtype != np.uint8:
        raise InputError("detect_board: expected a grey (H, W) uint8 image")
    cb = charuco_board(board)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(cb).detectBoard(image)
    if corners is None or ids is None or len(ids) == 0:
        return np.zeros(0, int), np.zeros((0, 3)), np.zeros((0, 2))
    obj, img = cb.matchImagePoints(corners, ids)
    img = _refine_corners(image, np.asarray(img, np.float32).reshape(-1, 2), board)
    return np.asarray(ids, int).ravel(), np.asarray(obj, float).reshape(-1, 3), img.astype(float)


def _refine_corners(image: np.ndarray, corners: np.ndarray, board: BoardConfig) -> np.ndarray:
    """Corners (N, 2) refined by ``cv2.cornerSubPix`` in a window that stays clear of the markers.

    The detector's own refinement window reaches the marker edges next to a corner, which pulls it
    by 0.2-0.4 px on rendered boards. Here the half window is 70 % of the white gap between the
    corner and its markers, from the closest corner spacing in the image (one square, foreshortened).
    """
    if len(corners) < 2:
        return corners
    d = np.linalg.norm(corners[:, None] - corners[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    square_px = float(np.percentile(d.min(axis=1), 10))
    gap = 0.5 * (1.0 - board.marker_length / board.square_length) * square_px
    half = int(np.clip(0.7 * gap, 2, 10))
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
    return cv2.cornerSubPix(image, corners.reshape(-1, 1, 2).copy(), (half, half), (-1, -1), criteria).reshape(-1, 2)


@dataclass(frozen=True)
class Calibration:
    """Result of :func:`calibrate_camera`.

    Attributes
    ----------
    camera : CameraModel
        The fitted intrinsics.
    rms_px : float
        RMS reprojection error over all corners used [px].
    std : dict
        Standard deviation of ``fx, fy, cx, cy`` [px] and of each distortion coefficient
        (``k1, k2, p1, p2, k3`` ...), from OpenCV's estimate.
    views : tuple of str
        Sources of the views used.
    skipped : dict
        Source -> reason, for views not used.
    corners : int
        Corners used.
    """

    camera: CameraModel
    rms_px: float
    std: dict
    views: tuple
    skipped: dict
    corners: int


_COEFFICIENTS = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")


def calibrate_camera(
    images,
    board: BoardConfig,
    distortion_model: str = "plumb_bob",
    name: str = "camera",
    min_corners: int = 8,
    min_views: int = 4,
) -> Calibration:
    """Fit a camera's intrinsics to views of a ChArUco board.

    Parameters
    ----------
    images : iterable of (str, ndarray)
        ``(source, grey image)`` pairs, all of one size; ``source`` names the view in messages.
    board : BoardConfig
    distortion_model : str
        ``plumb_bob`` (k1, k2, p1, p2, k3) or ``rational_polynomial`` (eight coefficients).
    name : str
        ``camera_name`` of the result.
    min_corners : int
        Views with fewer corners, or with all corners on one line, are skipped.
    min_views : int
        Fewer usable views is an InputError.

    Returns
    -------
    Calibration
    """
    if distortion_model not in DISTORTION_MODELS:
        raise ConfigError(f"distortion model {distortion_model!r} is not one of {', '.join(DISTORTION_MODELS)}")
    cb = charuco_board(board)
    objs, imgs, used, skipped, size = [], [], [], {}, None
    for source, image in images:
        if not isinstance(image, np.ndarray) or image.ndim != 2 or image.dtype != np.uint8:
            raise InputError(f"{source}: expected a grey 8-bit image")
        shape = (image.shape[1], image.shape[0])
        if size is None:
            size = shape
        elif shape != size:
            raise InputError(f"{source}: image is {shape[0]}x{shape[1]}, the first view {size[0]}x{size[1]}")
        ids, obj, img = detect_board(image, board)
        if len(obj) < min_corners:
            skipped[source] = f"{len(obj)} board corners (need {min_corners})"
            continue
        if cb.checkCharucoCornersCollinear(ids.astype(np.int32).reshape(-1, 1)):
            skipped[source] = "the board corners seen are on one line"
            continue
        objs.append(obj.astype(np.float32))
        imgs.append(img.astype(np.float32))
        used.append(str(source))
    if len(used) < min_views:
        raise InputError(
            f"only {len(used)} view(s) show the board with at least {min_corners} corners (need {min_views})"
        )
    flags = cv2.CALIB_RATIONAL_MODEL if distortion_model == "rational_polynomial" else 0
    try:
        rms, k, dist, _, _, std_int, _, _ = cv2.calibrateCameraExtended(objs, imgs, size, None, None, flags=flags)
    except cv2.error as exc:
        detail = str(exc).strip().splitlines()[-1][-120:]
        raise InputError(f"OpenCV could not calibrate from these {len(used)} views: {detail}") from None
    n = DISTORTION_MODELS[distortion_model]
    dist = np.asarray(dist, float).ravel()[:n]
    std_int = np.asarray(std_int, float).ravel()
    std = {key: float(std_int[i]) for i, key in enumerate(("fx", "fy", "cx", "cy"))}
    std.update({key: float(std_int[4 + i]) for i, key in enumerate(_COEFFICIENTS[:n])})
    camera = CameraModel(int(size[0]), int(size[1]), np.asarray(k, float), dist, distortion_model, name)
    return Calibration(camera, float(rms), std, tuple(used), skipped, int(sum(len(o) for o in objs)))

