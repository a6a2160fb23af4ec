"""Ceiling camera: renders what an upward-looking camera on the robot sees of the ceiling markers.

Rendering is exact perspective. Each marker image comes from OpenCV's own generator
(``cv2.aruco.generateImageMarker``) with a white quiet zone around the black square; the
homography from that texture to the image follows from the pinhole model, and
``cv2.warpPerspective`` draws only the marker's bounding box. With lens distortion the scene is
drawn for the ideal pinhole camera on a canvas large enough to cover the distorted field of view,
then one ``cv2.remap`` (maps computed once) applies the distortion.

Frames
------
``camera_in_base`` is the pose of the camera *optical* frame in base_link: z along the view,
x to the right of the image, y down the image. All angles zero means looking straight up (optical
z = base +z) with image x (right) along base +x (forward) and image y (down) along base +y (left).
The robot moves on the floor (base_link at z = 0 in the world); markers sit at their database pose.

Realism knobs (all off by default; :meth:`CeilingCameraConfig.realistic` turns them on): sensor
noise, defocus blur, vignetting, uneven lighting, exposure changes, motion blur from the turn rate
(the markers are integrated over the exposure time; the plain ceiling needs no blur) and body tilt
from acceleration.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numpy as np

from tagloc.config import check_range
from tagloc.errors import ConfigError
from tagloc.geometry import invert, matrix_from_rpy, transform, transform_from_se2, transform_from_xyzrpy
from tagloc.markers.camera import DEFAULT_CAMERA_IN_BASE, CameraModel, load_camera
from tagloc.markers.database import MarkerDatabase, square_corners
from tagloc.markers.dictionaries import DEFAULT_DICTIONARY, check_dictionary, get_dictionary, marker_cells

_MIN_DEPTH = 0.05
_TILE_TEXELS = 64
_SUPERSAMPLE = 4


@dataclass(frozen=True)
class CeilingCameraConfig:
    """Ceiling camera parameters.

    Parameters
    ----------
    camera : str
        Camera preset name (``d435i_480``, ``d435i_1080``) or a calibration file path.
    camera_in_base : tuple of 6 float
        Optical frame in base_link: x, y, z [m], roll, pitch, yaw [rad] (see module docstring).
    rate_hz : float
        Frame rate [Hz] at which the simulator renders; bounds ``exposure_time``.
    dictionary : str
        Marker family drawn; every database marker must use it.
    quiet_zone_cells : float
        Width of the white border around the black square, in marker cells.
    black_level, white_level, ceiling_level : int
        Grey levels of the printed black, the paper white and the ceiling.
    ceiling_tile_size : float
        Side [m] of ceiling tiles drawn as a grid on the ceiling plane; 0 = plain ceiling.
    noise_std : float
        Sensor noise, standard deviation in grey levels.
    blur_sigma : float
        Defocus blur, Gaussian sigma [px].
    vignetting : float
        Relative brightness loss at the image corners (0 = none).
    lighting_gradient : float
        Relative brightness change from the image centre to its left/right edge (uneven lighting).
    exposure_std : float
        Standard deviation of the per-frame log gain (auto-exposure changes).
    exposure_time : float
        Exposure [s] over which the turn rate blurs the markers; 0 = no motion blur.
    tilt_per_accel : float
        Body tilt [rad] per m/s² of acceleration (pitch back when accelerating forward).
    """

    camera: str = "d435i_480"
    camera_in_base: tuple = DEFAULT_CAMERA_IN_BASE
    rate_hz: float = 10.0
    dictionary: str = DEFAULT_DICTIONARY
    quiet_zone_cells: float = 1.0
    black_level: int = 30
    white_level: int = 225
    ceiling_level: int = 190
    ceiling_tile_size: float = 0.0
    noise_std: float = 0.0
    blur_sigma: float = 0.0
    vignetting: float = 0.0
    lighting_gradient: float = 0.0
    exposure_std: float = 0.0
    exposure_time: float = 0.0
    tilt_per_accel: float = 0.0

    def __post_init__(self):
        try:
            pose = tuple(float(v) for v in self.camera_in_base)
        except (TypeError, ValueError):
            raise ValueError(f"camera_in_base={self.camera_in_base!r} must be 6 numbers") from None
        if len(pose) != 6:
            raise ValueError(f"camera_in_base={self.camera_in_base!r} must be (x, y, z, roll, pitch, yaw)")
        for i, v in enumerate(pose):
            check_range(f"camera_in_base[{i}]", v)
        object.__setattr__(self, "camera_in_base", pose)
        check_range("rate_hz", self.rate_hz, 1e-6)
        try:
            check_dictionary(self.dictionary)
        except ConfigError as exc:
            raise ValueError(str(exc)) from None
        check_range("quiet_zone_cells", self.quiet_zone_cells, 0.0, 10.0)
        for name in ("black_level", "white_level", "ceiling_level"):
            check_range(name, getattr(self, name), 0, 255)
        if self.black_level >= self.white_level:
            raise ValueError(f"black_level={self.black_level} must be below white_level={self.white_level}")
        check_range("ceiling_tile_size", self.ceiling_tile_size, 0.0)
        check_range("noise_std", self.noise_std, 0.0)
        check_range("blur_sigma", self.blur_sigma, 0.0, 20.0)
        check_range("vignetting", self.vignetting, 0.0, 0.95)
        check_range("lighting_gradient", self.lighting_gradient, 0.0, 0.95)
        check_range("exposure_std", self.exposure_std, 0.0, 1.0)
        check_range("exposure_time", self.exposure_time, 0.0, 1.0 / self.rate_hz)
        check_range("tilt_per_accel", self.tilt_per_accel, 0.0, 0.2)

    @classmethod
    def realistic(cls, **overrides) -> "CeilingCameraConfig":
        """The realistic-noise preset: an indoor webcam-class image, with ``overrides`` applied."""
        values = dict(
            ceiling_tile_size=0.6,
            noise_std=3.0,
            blur_sigma=0.8,
            vignetting=0.3,
            lighting_gradient=0.15,
            exposure_std=0.1,
            exposure_time=0.01,
            tilt_per_accel=0.01,
        )
        values.update(overrides)
        return cls(**values)

    def replace(self, **changes) -> "CeilingCameraConfig":
        """A copy with ``changes`` applied (validated again)."""
        return dataclasses.replace(self, **changes)


class CeilingCamera:
    """Renders grey ceiling images with the markers of ``markers`` in view.

    Parameters
    ----------
    config : CeilingCameraConfig
    markers : MarkerDatabase
        Markers on the ceiling, poses in the world (= map) frame.
    ceiling_height : float
        Height [m] of the ceiling plane (where the tile grid is drawn).
    """

    def __init__(self, config: CeilingCameraConfig, markers: MarkerDatabase, ceiling_height: float = 2.5):
        if not math.isfinite(ceiling_height) or ceiling_height <= 0:
            raise ConfigError(f"ceiling_height={ceiling_height} must be > 0")
        self.config = config
        self.markers = markers
        self.ceiling_height = float(ceiling_height)
        self.camera: CameraModel = load_camera(config.camera)
        self.camera_in_base = transform_from_xyzrpy(*config.camera_in_base)
        for m in markers:
            if m.dictionary != config.dictionary:
                raise ConfigError(
                    f"{markers.source}: marker {m.id} uses {m.dictionary} but the camera renders {config.dictionary}"
                )
        self._cells = marker_cells(config.dictionary)
        total_cells = self._cells + 2.0 * config.quiet_zone_cells
        # Outer quad of each texture (quiet zone included), (N, 4, 3) in the world.
        quads = []
        for m in markers:
            outer = square_corners(m.size * total_cells / self._cells)
            t = m.marker_in_map()
            quads.append(outer @ t[:3, :3].T + t[:3, 3])
        self._quads = np.array(quads, float).reshape(-1, 4, 3)
        self._ids = np.array([m.id for m in markers], int)
        self._textures: dict[tuple[int, int], np.ndarray] = {}
        self._setup_canvas()
        self._gain = self._gain_map()
        self._tile = self._tile_texture() if config.ceiling_tile_size > 0 else None

    # ----------------------------------------------------------------- set-up
    def _setup_canvas(self) -> None:
        cam = self.camera
        self._map = None
        self._canvas_k = cam.K.copy()
        self._canvas_size = (cam.width, cam.height)
        if not cam.has_distortion:
            return
        # For every output (distorted) pixel, the ideal-pinhole pixel it shows.
        u, v = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
        ideal = cam.undistort_pixels(np.c_[u.ravel(), v.ravel()]).reshape(cam.height, cam.width, 2)
        pad = 2
        x0 = int(np.floor(np.clip(ideal[..., 0].min(), -cam.width, 0))) - pad
        y0 = int(np.floor(np.clip(ideal[..., 1].min(), -cam.height, 0))) - pad
        x1 = int(np.ceil(np.clip(ideal[..., 0].max(), cam.width - 1, 2 * cam.width))) + pad
        y1 = int(np.ceil(np.clip(ideal[..., 1].max(), cam.height - 1, 2 * cam.height))) + pad
        self._canvas_k[0, 2] -= x0
        self._canvas_k[1, 2] -= y0
        self._canvas_size = (x1 - x0 + 1, y1 - y0 + 1)
        mx = (ideal[..., 0] - x0).astype(np.float32)
        my = (ideal[..., 1] - y0).astype(np.float32)
        self._map = cv2.convertMaps(mx, my, cv2.CV_16SC2)

    def _gain_map(self) -> np.ndarray | None:
        cfg, cam = self.config, self.camera
        if cfg.vignetting == 0 and cfg.lighting_gradient == 0:
            return None
        u, v = np.meshgrid(np.arange(cam.width, dtype=np.float32), np.arange(cam.height, dtype=np.float32))
        du, dv = (u - cam.cx) / (cam.width / 2.0), (v - cam.cy) / (cam.height / 2.0)
        r2 = (du * du + dv * dv) / 2.0
        return ((1.0 - cfg.vignetting * r2) * (1.0 + cfg.lighting_gradient * du)).astype(np.float32)

    def _tile_texture(self) -> np.ndarray:
        cfg = self.config
        tex = np.full((_TILE_TEXELS, _TILE_TEXELS), cfg.ceiling_level, np.uint8)
        line = max(1, _TILE_TEXELS // 32)
        edge = int(0.75 * cfg.ceiling_level)
        tex[:line, :] = edge
        tex[:, :line] = edge
        return tex

    def texture(self, marker_id: int, pixels_per_cell: int) -> np.ndarray:
        """Grey texture of a marker with its quiet zone, ``pixels_per_cell`` texels per cell (cached)."""
        key = (int(marker_id), int(pixels_per_cell))
        tex = self._textures.get(key)
        if tex is None:
            cfg = self.config
            p = int(pixels_per_cell)
            img = cv2.aruco.generateImageMarker(get_dictionary(cfg.dictionary), int(marker_id), self._cells * p, 1)
            q = int(round(cfg.quiet_zone_cells * p))
            img = cv2.copyMakeBorder(img, q, q, q, q, cv2.BORDER_CONSTANT, value=255)
            lut = np.linspace(cfg.black_level, cfg.white_level, 256).round().astype(np.uint8)
            tex = cv2.LUT(img, lut)
            self._textures[key] = tex
        return tex

    # ----------------------------------------------------------------- geometry
    def camera_in_world(self, base_in_world, accel=(0.0, 0.0)) -> np.ndarray:
        """4×4 optical frame in the world for a base pose ``[x, y, yaw]`` and acceleration (base frame)."""
        k = self.config.tilt_per_accel
        base = transform_from_se2(base_in_world)
        if k > 0:
            base = base @ transform(matrix_from_rpy(k * accel[1], -k * accel[0], 0.0), (0.0, 0.0, 0.0))
        return base @ self.camera_in_base

    def expected_corners(self, base_in_world, accel=(0.0, 0.0)) -> dict[int, np.ndarray]:
        """Analytic image corners (4, 2) [px, with distortion] of every marker fully in view, by id.

        Corner order is OpenCV's detection order (top-left, top-right, bottom-right, bottom-left of
        the printed marker).
        """
        world_in_cam = invert(self.camera_in_world(base_in_world, accel))
        out = {}
        for m in self.markers:
            pts = m.corners_in_map() @ world_in_cam[:3, :3].T + world_in_cam[:3, 3]
            if np.any(pts[:, 2] <= _MIN_DEPTH):
                continue
            uv = self.camera.project(pts)
            if np.all((uv >= -0.5) & (uv <= np.array(self.camera.size) - 0.5)):
                out[m.id] = uv
        return out

    def _visible_quads(self, world_in_cam: np.ndarray):
        """Indices and canvas pixels (K, 4, 2) of textured quads that touch the canvas."""
        if len(self._quads) == 0:
            return np.zeros(0, int), np.zeros((0, 4, 2))
        pts = self._quads @ world_in_cam[:3, :3].T + world_in_cam[:3, 3]
        z = pts[..., 2]
        ok = np.all(z > _MIN_DEPTH, axis=1)
        k = self._canvas_k
        with np.errstate(divide="ignore", invalid="ignore"):
            x, y = pts[..., 0] / z, pts[..., 1] / z
        uv = np.stack([k[0, 0] * x + k[0, 1] * y + k[0, 2], k[1, 1] * y + k[1, 2]], axis=-1)
        w, h = self._canvas_size
        ok &= (uv[..., 0].max(axis=1) >= 0) & (uv[..., 0].min(axis=1) <= w - 1)
        ok &= (uv[..., 1].max(axis=1) >= 0) & (uv[..., 1].min(axis=1) <= h - 1)
        idx = np.flatnonzero(ok)
        return idx, uv[idx]

    # ----------------------------------------------------------------- drawing
    def _background(self, world_in_cam: np.ndarray) -> np.ndarray:
        w, h = self._canvas_size
        if self._tile is None:
            return np.full((h, w), self.config.ceiling_level, np.uint8)
        s = self.config.ceiling_tile_size / _TILE_TEXELS
        r, t = world_in_cam[:3, :3], world_in_cam[:3, 3]
        plane_to_cam = np.column_stack([r[:, 0], r[:, 1], r[:, 2] * self.ceiling_height + t])
        h_tex = self._canvas_k @ plane_to_cam @ np.diag([s, s, 1.0])
        return cv2.warpPerspective(
            self._tile, h_tex, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_FILL_OUTLIERS, borderMode=cv2.BORDER_WRAP
        )

    def _draw_quad(self, canvas: np.ndarray, marker_index: int, quad: np.ndarray) -> None:
        """Warp one marker texture onto ``canvas``, supersampled ``_SUPERSAMPLE``× and area-averaged."""
        w, h = self._canvas_size
        x0, y0 = np.floor(quad.min(axis=0)).astype(int) - 1
        x1, y1 = np.ceil(quad.max(axis=0)).astype(int) + 1
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w - 1), min(y1, h - 1)
        if x1 < x0 or y1 < y0:
            return
        s = _SUPERSAMPLE
        side = max(np.linalg.norm(quad - np.roll(quad, 1, axis=0), axis=1))
        cells = self._cells + 2.0 * self.config.quiet_zone_cells
        ppc = int(2 ** max(1, math.ceil(math.log2(max(s * side / cells, 1.0)))))
        tex = self.texture(int(self._ids[marker_index]), ppc)
        n = tex.shape[0]
        src = np.array([[-0.5, -0.5], [n - 0.5, -0.5], [n - 0.5, n - 0.5], [-0.5, n - 0.5]], np.float32)
        # Supersampled pixel a has its centre at canvas x = (a + 0.5) / s - 0.5 + x0.
        dst = s * (quad - [x0, y0]) + (s - 1) / 2.0
        hom = cv2.getPerspectiveTransform(src, dst.astype(np.float32))
        roi = canvas[y0 : y1 + 1, x0 : x1 + 1]
        big = np.repeat(np.repeat(roi, s, axis=0), s, axis=1)
        cv2.warpPerspective(
            tex, hom, (big.shape[1], big.shape[0]), dst=big, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_TRANSPARENT
        )
        canvas[y0 : y1 + 1, x0 : x1 + 1] = cv2.resize(big, (roi.shape[1], roi.shape[0]), interpolation=cv2.INTER_AREA)

    def _draw_markers(self, canvas: np.ndarray, world_in_cam: np.ndarray) -> None:
        idx, quads = self._visible_quads(world_in_cam)
        for i, quad in zip(idx, quads, strict=True):
            self._draw_quad(canvas, i, quad)

    def _draw_markers_blurred(self, canvas, base_in_world, turn_rate, accel) -> None:
        """Integrate the markers over the exposure while the robot turns at ``turn_rate``."""
        cfg = self.config
        world_in_cam = invert(self.camera_in_world(base_in_world, accel))
        idx, quads = self._visible_quads(world_in_cam)
        if len(idx) == 0:
            return
        w, h = self._canvas_size
        radius = np.max(np.linalg.norm(quads - [w / 2.0, h / 2.0], axis=-1)) + math.hypot(w, h) / 2.0
        steps = int(min(32, max(2, math.ceil(abs(turn_rate) * cfg.exposure_time * radius) + 1)))
        acc = np.zeros(canvas.shape, np.float32)
        base = np.asarray(base_in_world, float)
        for dt in np.linspace(-cfg.exposure_time / 2.0, cfg.exposure_time / 2.0, steps):
            layer = canvas.copy()
            pose = base + [0.0, 0.0, turn_rate * dt]
            self._draw_markers(layer, invert(self.camera_in_world(pose, accel)))
            acc += layer
        canvas[:] = np.clip(acc / steps + 0.5, 0, 255).astype(np.uint8)

    def render(self, base_in_world, rng: np.random.Generator, turn_rate: float = 0.0, accel=(0.0, 0.0)) -> np.ndarray:
        """Render one frame.

        Parameters
        ----------
        base_in_world : array_like, shape (3,)
            base_link pose ``[x, y, yaw]`` [m, m, rad] in the world (= map) frame.
        rng : numpy.random.Generator
            Source of the sensor noise and exposure changes.
        turn_rate : float
            Yaw rate [rad/s] during the exposure (motion blur).
        accel : (float, float)
            Forward and leftward acceleration [m/s²] in base_link (body tilt).

        Returns
        -------
        ndarray, shape (height, width), uint8
            Grey image.
        """
        cfg, cam = self.config, self.camera
        base_in_world = np.asarray(base_in_world, float)
        world_in_cam = invert(self.camera_in_world(base_in_world, accel))
        canvas = self._background(world_in_cam)
        if cfg.exposure_time > 0 and turn_rate != 0:
            self._draw_markers_blurred(canvas, base_in_world, float(turn_rate), accel)
        else:
            self._draw_markers(canvas, world_in_cam)
        image = canvas if self._map is None else cv2.remap(canvas, self._map[0], self._map[1], cv2.INTER_LINEAR)
        gain = math.exp(rng.normal(0.0, cfg.exposure_std)) if cfg.exposure_std > 0 else 1.0
        if self._gain is None and gain == 1.0 and cfg.blur_sigma == 0 and cfg.noise_std == 0:
            return image
        img = image.astype(np.float32)
        if cfg.blur_sigma > 0:
            img = cv2.GaussianBlur(img, (0, 0), cfg.blur_sigma)
        if self._gain is not None:
            img *= self._gain
        if gain != 1.0:
            img *= gain
        if cfg.noise_std > 0:
            img += cfg.noise_std * rng.standard_normal((cam.height, cam.width), dtype=np.float32)
        return np.clip(img + 0.5, 0, 255).astype(np.uint8)
