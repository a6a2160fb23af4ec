"""Pinhole camera model with lens distortion; ROS ``camera_info`` YAML and OpenCV calibration files.

Pixel coordinates are ``(u, v)`` with u to the right and v down, origin at the centre of the top-left
pixel (OpenCV's convention). Points in the camera frame use the optical frame: z along the view,
x right, y down (REP-103 ``*_optical_frame``).

Distortion follows OpenCV: ``plumb_bob`` (k1, k2, p1, p2, k3) or ``rational_polynomial``
(k1, k2, p1, p2, k3, k4, k5, k6), the two models of ROS ``camera_info``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import yaml

from tagloc.errors import ConfigError, FormatError, InputError
from tagloc.yamlio import read_yaml

DISTORTION_MODELS = {"plumb_bob": 5, "rational_polynomial": 8}
#: Default mount of the camera's optical frame in base_link, looking straight up 0.30 m above it:
#: x, y, z [m], roll, pitch, yaw [rad]. Shared by the simulated camera and the marker localizer.
DEFAULT_CAMERA_IN_BASE = (0.0, 0.0, 0.30, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics of one camera at one resolution.

    Parameters
    ----------
    width, height : int
        Image size [px].
    K : ndarray, shape (3, 3)
        Camera matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` [px].
    dist : ndarray, shape (5,) or (8,)
        Distortion coefficients of ``distortion_model``; all zero for a rectified image.
    distortion_model : str
        ``plumb_bob`` or ``rational_polynomial``.
    name : str
        Camera name (ROS ``camera_name``).
    """

    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    distortion_model: str = "plumb_bob"
    name: str = "camera"

    def __post_init__(self):
        k = np.array(self.K, dtype=float)
        d = np.array(self.dist, dtype=float).ravel()
        if k.shape != (3, 3):
            raise ValueError(f"camera {self.name}: K must be 3x3, got shape {k.shape}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
                raise ValueError(f"camera {self.name}: {name}={value!r} must be a positive integer")
        if not np.all(np.isfinite(k)) or not np.all(np.isfinite(d)):
            raise ValueError(f"camera {self.name}: K and dist must be finite")
        if k[0, 0] <= 0 or k[1, 1] <= 0:
            raise ValueError(f"camera {self.name}: focal length fx={k[0, 0]}, fy={k[1, 1]} must be > 0")
        if abs(k[2, 2] - 1.0) > 1e-9 or np.any(k[1:, 0] != 0) or k[2, 1] != 0:
            raise ValueError(f"camera {self.name}: K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]]")
        if self.distortion_model not in DISTORTION_MODELS:
            raise ValueError(
                f"camera {self.name}: distortion_model={self.distortion_model!r} is not one of "
                f"{', '.join(DISTORTION_MODELS)}"
            )
        n = DISTORTION_MODELS[self.distortion_model]
        if d.size == 0:
            d = np.zeros(n)
        if d.size not in (4, 5, 8) or d.size > n:
            raise ValueError(f"camera {self.name}: {d.size} distortion coefficients for {self.distortion_model}")
        k.setflags(write=False)
        d.setflags(write=False)
        object.__setattr__(self, "K", k)
        object.__setattr__(self, "dist", d)

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.dist != 0.0))

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` [px]."""
        return (self.width, self.height)

    def project(self, points_in_camera) -> np.ndarray:
        """Pixels (N, 2) of points (N, 3) [m] in the optical frame, with distortion. z must be > 0."""
        p = np.asarray(points_in_camera, float).reshape(-1, 3)
        if not self.has_distortion:
            xy = p[:, :2] / p[:, 2:3]
            return np.c_[self.fx * xy[:, 0] + self.K[0, 1] * xy[:, 1] + self.cx, self.fy * xy[:, 1] + self.cy]
        uv, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), self.K, self.dist)
        return uv.reshape(-1, 2)

    def normalize(self, pixels) -> np.ndarray:
        """Undistorted normalised coordinates (N, 2) ``(x/z, y/z)`` of pixels (N, 2)."""
        px = np.asarray(pixels, float).reshape(-1, 1, 2)
        if len(px) == 0:
            return np.zeros((0, 2))
        if not self.has_distortion:
            y = (px[:, 0, 1] - self.cy) / self.fy
            x = (px[:, 0, 0] - self.cx - self.K[0, 1] * y) / self.fx
            return np.c_[x, y]
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
        return cv2.undistortPoints(px, self.K, self.dist, R=None, P=None, criteria=criteria).reshape(-1, 2)

    def undistort_pixels(self, pixels) -> np.ndarray:
        """Ideal pinhole pixels (N, 2) (same K, no distortion) of measured pixels (N, 2)."""
        xy = self.normalize(pixels)
        return np.c_[self.fx * xy[:, 0] + self.K[0, 1] * xy[:, 1] + self.cx, self.fy * xy[:, 1] + self.cy]

    def undistort_image(self, image: np.ndarray) -> np.ndarray:
        """The image as seen by the ideal pinhole camera with the same K."""
        self.check_image(image)
        if not self.has_distortion:
            return image.copy()
        return cv2.undistort(image, self.K, self.dist)

    def check_image(self, image, source: str = "image") -> None:
        """Raise InputError unless ``image`` is a (height, width[, channels]) array of this camera."""
        if not isinstance(image, np.ndarray) or image.ndim not in (2, 3):
            raise InputError(f"{source}: expected an image array, got {type(image).__name__}")
        h, w = image.shape[:2]
        if (w, h) != (self.width, self.height):
            raise InputError(
                f"{source}: image is {w}x{h} but camera {self.name} is calibrated for {self.width}x{self.height}"
            )


def _preset(name: str, width: int, height: int, fx: float, fy: float, cx: float, cy: float) -> CameraModel:
    return CameraModel(width, height, np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]), np.zeros(5), name=name)


#: Intel RealSense D435i colour camera. The factory calibration of a D435i reports zero distortion
#: for the colour stream; the focal lengths are typical values (about 69° × 42° field of view at
#: 1920×1080, and 55° × 43° in the 640×480 mode), not one unit's calibration.
CAMERA_PRESETS = {
    "d435i_1080": (1920, 1080, 1380.0, 1380.0, 959.5, 539.5),
    "d435i_480": (640, 480, 615.0, 615.0, 319.5, 239.5),
}


def camera_preset(name: str) -> CameraModel:
    """A built-in camera: ``d435i_1080`` (1920×1080) or ``d435i_480`` (640×480)."""
    if name not in CAMERA_PRESETS:
        raise ConfigError(f"unknown camera preset {name!r} (valid: {', '.join(CAMERA_PRESETS)})")
    return _preset(name, *CAMERA_PRESETS[name])


def load_camera(spec: str | Path) -> CameraModel:
    """A camera preset name, a ROS ``camera_info`` YAML, or an OpenCV calibration (YAML/XML)."""
    if isinstance(spec, str) and spec in CAMERA_PRESETS and not Path(spec).exists():
        return camera_preset(spec)
    path = Path(spec)
    try:
        head = path.read_text(errors="replace")[:400]
    except OSError as exc:
        raise FormatError(f"{path}: cannot read camera calibration: {exc.strerror}") from None
    if "opencv-matrix" in head or head.lstrip().startswith(("%YAML:1", "<?xml", "<opencv_storage")):
        return load_opencv_calibration(path)
    return load_camera_info(path)


def _matrix(data, key: str, rows: int, cols: int | None, source: str) -> np.ndarray:
    entry = data.get(key)
    if not isinstance(entry, dict) or "data" not in entry:
        raise FormatError(f"{source}: field {key} must be a mapping with rows, cols and data")
    try:
        values = np.array(entry["data"], dtype=float).ravel()
    except (TypeError, ValueError):
        raise FormatError(f"{source}: field {key}.data is not a list of numbers") from None
    if cols is not None and values.size != rows * cols:
        raise FormatError(f"{source}: field {key} has {values.size} values, expected {rows * cols}")
    return values.reshape(rows, -1) if cols is not None else values


def load_camera_info(path: str | Path) -> CameraModel:
    """Load a ROS ``camera_info`` YAML (as written by ``camera_calibration``)."""
    path = Path(path)
    source = str(path)
    data = read_yaml(path, "camera_info")
    if not isinstance(data, dict):
        raise FormatError(f"{source}: expected a camera_info mapping")
    for key in ("image_width", "image_height", "camera_matrix"):
        if key not in data:
            raise FormatError(f"{source}: missing field {key}")
    k = _matrix(data, "camera_matrix", 3, 3, source)
    dist = _matrix(data, "distortion_coefficients", 1, None, source) if "distortion_coefficients" in data else []
    model = data.get("distortion_model", "plumb_bob")
    try:
        return CameraModel(
            data["image_width"], data["image_height"], k, dist, model, str(data.get("camera_name", path.stem))
        )
    except ValueError as exc:
        raise FormatError(f"{source}: {exc}") from None


def save_camera_info(camera: CameraModel, path: str | Path) -> None:
    """Write a ROS ``camera_info`` YAML (identity rectification, projection = [K | 0])."""
    p = np.hstack([camera.K, np.zeros((3, 1))])

    def mat(m):
        m = np.atleast_2d(m)
        return {"rows": int(m.shape[0]), "cols": int(m.shape[1]), "data": [float(v) for v in m.ravel()]}

    data = {
        "image_width": int(camera.width),
        "image_height": int(camera.height),
        "camera_name": camera.name,
        "camera_matrix": mat(camera.K),
        "distortion_model": camera.distortion_model,
        "distortion_coefficients": mat(camera.dist),
        "rectification_matrix": mat(np.eye(3)),
        "projection_matrix": mat(p),
    }
    Path(path).write_text(yaml.safe_dump(data, sort_keys=False))


def load_opencv_calibration(path: str | Path) -> CameraModel:
    """Load an OpenCV ``FileStorage`` calibration (YAML or XML).

    Reads ``camera_matrix`` and ``distortion_coefficients`` (also accepted: ``K``/``D``,
    ``cameraMatrix``/``distCoeffs``) and ``image_width``/``image_height``.
    """
    path = Path(path)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        if not fs.isOpened():
            raise FormatError(f"{path}: cannot open as an OpenCV calibration file")

        def first(*names):
            for n in names:
                node = fs.getNode(n)
                if not node.empty():
                    return node
            return None

        k_node = first("camera_matrix", "cameraMatrix", "K")
        if k_node is None:
            raise FormatError(f"{path}: missing camera_matrix")
        k = k_node.mat()
        d_node = first("distortion_coefficients", "distCoeffs", "D")
        dist = d_node.mat().ravel() if d_node is not None else np.zeros(5)
        w_node, h_node = first("image_width"), first("image_height")
        if w_node is None or h_node is None:
            raise FormatError(f"{path}: missing image_width/image_height")
        width, height = w_node.real(), h_node.real()
    finally:
        fs.release()
    if k is None or k.shape != (3, 3):
        raise FormatError(f"{path}: camera_matrix must be a 3x3 matrix")
    model = "rational_polynomial" if dist.size == 8 else "plumb_bob"
    if not (math.isfinite(width) and math.isfinite(height) and width.is_integer() and height.is_integer()):
        raise FormatError(f"{path}: image_width/image_height must be integers")
    try:
        return CameraModel(int(width), int(height), k, dist, model, path.stem)
    except ValueError as exc:
        raise FormatError(f"{path}: {exc}") from None


def save_opencv_calibration(camera: CameraModel, path: str | Path) -> None:
    """Write an OpenCV ``FileStorage`` calibration (YAML, or XML when ``path`` ends in .xml)."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", int(camera.width))
    fs.write("image_height", int(camera.height))
    fs.write("camera_matrix", np.asarray(camera.K, float))
    fs.write("distortion_coefficients", np.asarray(camera.dist, float).reshape(1, -1))
    fs.release()
