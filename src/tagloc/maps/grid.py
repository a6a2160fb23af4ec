"""Occupancy grid and the ROS map_server YAML + PGM format.

Layout follows nav_msgs/OccupancyGrid: ``data[row, col]`` with row = y index and col = x
index, row 0 at the origin; values 0 (free) … 100 (occupied), -1 unknown. ``origin`` is the
pose (x, y, yaw) of the lower-left *corner* of cell (0, 0) in the world, so cell (r, c) spans
x ∈ [c·res, (c+1)·res), y ∈ [r·res, (r+1)·res) in the origin frame (the ROS corner
convention; its centre is at ((c + ½)·res, (r + ½)·res)).

Loading honours every map_server field (ROS 1 ``map_server/src/image_loader.cpp``):

* ``v`` is the mean of the pixel's channels; in ``trinary`` mode an alpha channel is averaged in
  too, in the other modes it is left out. ``negate: 1`` makes it ``255 − v``;
* ``p = (255 − v)/255``;
* ``trinary`` (default): p > occupied_thresh → 100, p < free_thresh → 0, else -1;
* ``scale``: as trinary at the two ends, and in between ``1 + 98·(p − free)/(occ − free)``, or -1
  where the pixel's alpha is 0;
* ``raw``: ``v`` itself, truncated to a byte and stored as int8 as map_server stores it, so 255
  becomes -1 (unknown) and 128…254 become -128…-2.

One deliberate deviation: map_server reads the last channel of *every* multi-channel image as
alpha in ``scale`` mode, so a pure-blue-free RGB pixel (blue = 0) turns unknown. Here only images
with an alpha channel (grey + alpha, RGBA) have one.

The image's top row is the map's highest y. Saving writes what ``map_saver`` writes: free
(0…25) as 254, occupied (≥ 65) as 0, the rest as 205, with ``occupied_thresh: 0.65`` and
``free_thresh: 0.196``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from tagloc.atomic import atomic_path
from tagloc.errors import FormatError
from tagloc.yamlio import finite_number, key_names, read_yaml

FREE = 0
OCCUPIED = 100
UNKNOWN = -1

_MODES = ("trinary", "scale", "raw")


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """An occupancy grid.

    Parameters
    ----------
    data : ndarray, shape (H, W), int8
        Occupancy per cell: 0 free … 100 occupied, -1 unknown. ``data[row, col]``, row = y.
    resolution : float
        Cell size [m].
    origin : tuple of float
        (x [m], y [m], yaw [rad]) of the lower-left corner of cell (0, 0) in the world frame.

    Cells with a value ≥ 65 are obstacles, 0 … 25 are free and the rest unknown: the bands
    of ROS ``map_saver``, which agree with amcl's reading of trinary maps.
    """

    data: np.ndarray
    resolution: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self):
        data = np.asarray(self.data)
        if data.ndim != 2 or data.size == 0:
            raise FormatError(f"occupancy grid must be a non-empty 2-D array, got shape {data.shape}")
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise FormatError(f"resolution={self.resolution} must be a positive number")
        if len(self.origin) != 3 or not all(math.isfinite(float(v)) for v in self.origin):
            raise FormatError(f"origin={self.origin} must be three finite numbers (x, y, yaw)")
        object.__setattr__(self, "data", data.astype(np.int8, copy=False))
        object.__setattr__(self, "origin", tuple(float(v) for v in self.origin))

    @property
    def height(self) -> int:
        return self.data.shape[0]

    @property
    def width(self) -> int:
        return self.data.shape[1]

    @property
    def occupied(self) -> np.ndarray:
        """Boolean (H, W): obstacle cells (value ≥ 65)."""
        return self.data >= 65

    @property
    def free(self) -> np.ndarray:
        """Boolean (H, W): cells known to be free (value 0 … 25)."""
        return (self.data >= 0) & (self.data <= 25)

    @property
    def unknown(self) -> np.ndarray:
        """Boolean (H, W): cells neither free nor obstacle."""
        return ~(self.free | self.occupied)

    def world_to_grid(self, xy):
        """Continuous grid coordinates (col, row) in cells of world points ``(..., 2)`` [m]."""
        xy = np.asarray(xy, float)
        ox, oy, oyaw = self.origin
        dx, dy = xy[..., 0] - ox, xy[..., 1] - oy
        if oyaw != 0.0:
            c, s = math.cos(oyaw), math.sin(oyaw)
            dx, dy = c * dx + s * dy, -s * dx + c * dy
        return np.stack([dx / self.resolution, dy / self.resolution], axis=-1)

    def world_to_cell(self, xy):
        """Integer cell indices (row, col) of world points ``(..., 2)``; may be out of bounds."""
        g = np.floor(self.world_to_grid(xy)).astype(np.int64)
        return g[..., 1], g[..., 0]

    def cell_to_world(self, rows, cols):
        """World (x, y) of the centres of cells (rows, cols), shape (..., 2) [m]."""
        gx = (np.asarray(cols, float) + 0.5) * self.resolution
        gy = (np.asarray(rows, float) + 0.5) * self.resolution
        ox, oy, oyaw = self.origin
        c, s = math.cos(oyaw), math.sin(oyaw)
        return np.stack([ox + c * gx - s * gy, oy + s * gx + c * gy], axis=-1)

    def in_bounds(self, rows, cols):
        rows, cols = np.asarray(rows), np.asarray(cols)
        return (rows >= 0) & (rows < self.height) & (cols >= 0) & (cols < self.width)

    def to_grid_pose(self, pose):
        """Poses ``(..., 3)`` in the world → (col, row, yaw) in the grid frame, in cells and rad."""
        pose = np.asarray(pose, float)
        g = self.world_to_grid(pose[..., :2])
        return np.concatenate([g, (pose[..., 2:3] - self.origin[2])], axis=-1)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) [m] of the grid when its origin yaw is 0 (for plots)."""
        ox, oy, _ = self.origin
        return (ox, ox + self.width * self.resolution, oy, oy + self.height * self.resolution)


def _field(meta: dict, key: str, path: Path, kind, default=None):
    if key not in meta:
        if default is None:
            raise FormatError(f"{path}: missing field '{key}'")
        return default
    value = meta[key]
    try:
        if kind is float:
            if isinstance(value, bool):
                raise TypeError
            out = float(value)
            if not math.isfinite(out):
                raise ValueError
            return out
        if kind is int:
            if isinstance(value, bool) or int(value) != value:
                raise TypeError
            return int(value)
        return kind(value)
    except (TypeError, ValueError, OverflowError):
        raise FormatError(f"{path}: field '{key}' has invalid value {value!r}") from None


def load_map(yaml_path: str | Path) -> OccupancyGrid:
    """Load a ROS map_server map (YAML + image); see the module docstring for the rules."""
    yaml_path = Path(yaml_path)
    meta = read_yaml(yaml_path, "map YAML")
    if not isinstance(meta, dict):
        raise FormatError(f"{yaml_path}: map YAML must be a mapping of fields")
    known = {"image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode"}
    unknown = set(meta) - known
    if unknown:
        raise FormatError(f"{yaml_path}: unknown map field(s) {key_names(unknown)}")
    if "image" not in meta or not isinstance(meta["image"], str):
        raise FormatError(f"{yaml_path}: missing field 'image' (the PGM/PNG file name)")
    resolution = _field(meta, "resolution", yaml_path, float)
    if resolution <= 0:
        raise FormatError(f"{yaml_path}: field 'resolution' must be > 0, got {resolution}")
    origin = meta.get("origin")
    if (
        not isinstance(origin, (list, tuple))
        or len(origin) != 3
        or not all(isinstance(v, (int, float)) and finite_number(v) for v in origin)
    ):
        raise FormatError(f"{yaml_path}: field 'origin' must be [x, y, yaw], got {origin!r}")
    negate = _field(meta, "negate", yaml_path, int, 0)
    if negate not in (0, 1):
        raise FormatError(f"{yaml_path}: field 'negate' must be 0 or 1, got {negate}")
    occ_th = _field(meta, "occupied_thresh", yaml_path, float, 0.65)
    free_th = _field(meta, "free_thresh", yaml_path, float, 0.196)
    if not (0.0 <= free_th < occ_th <= 1.0):
        raise FormatError(
            f"{yaml_path}: need 0 <= free_thresh < occupied_thresh <= 1, got {free_th} and {occ_th}"
        )
    mode = meta.get("mode", "trinary")
    if mode not in _MODES:
        raise FormatError(f"{yaml_path}: field 'mode' must be one of {', '.join(_MODES)}, got {mode!r}")
    image_path = Path(meta["image"])
    if not image_path.is_absolute():
        image_path = yaml_path.parent / image_path
    pixels = read_image(image_path)
    data = pixels_to_occupancy(pixels, negate=bool(negate), occupied_thresh=occ_th, free_thresh=free_th, mode=mode)
    return OccupancyGrid(data, resolution, tuple(float(v) for v in origin))


def pixels_to_occupancy(pixels, *, negate: bool, occupied_thresh: float, free_thresh: float, mode: str):
    """Convert an image (H, W) or (H, W, C) uint8, top row = max y, to occupancy data (row 0 = min y).

    C is 1 (grey), 2 (grey + alpha), 3 (RGB) or 4 (RGBA); the rules are map_server's (module doc).
    """
    pixels = np.asarray(pixels)
    if pixels.ndim == 2 and pixels.dtype == np.uint8:
        # The same rule on each of the 256 grey levels, then one lookup per pixel (a building-sized map
        # would need several float64 copies of the image otherwise).
        levels = np.arange(256, dtype=np.int16).reshape(1, 256)
        lut = pixels_to_occupancy(levels, negate=negate, occupied_thresh=occupied_thresh,
                                  free_thresh=free_thresh, mode=mode)[0]
        return lut[pixels[::-1]]
    alpha = None
    if pixels.ndim == 3:
        has_alpha = pixels.shape[2] in (2, 4)
        averaged = pixels.shape[2] - 1 if has_alpha and mode != "trinary" else pixels.shape[2]
        value = pixels[..., :averaged].astype(np.float64).mean(axis=2)[::-1]
        if has_alpha:
            alpha = pixels[..., -1][::-1]
    else:
        value = pixels.astype(np.float64)[::-1]
    if negate:
        value = 255.0 - value
    if mode == "raw":
        return np.clip(value, 0, 255).astype(np.uint8).view(np.int8)
    p = (255.0 - value) / 255.0
    out = np.full(p.shape, UNKNOWN, dtype=np.int8)
    if mode == "scale":
        ratio = (p - free_thresh) / (occupied_thresh - free_thresh)
        out = (1.0 + 98.0 * ratio).astype(np.int8)
        if alpha is not None:
            out[alpha == 0] = UNKNOWN
    out[p > occupied_thresh] = OCCUPIED
    out[p < free_thresh] = FREE
    return out


def read_image(path: Path) -> np.ndarray:
    """Read a PGM (P2/P5, 8-bit) natively, or any other image through OpenCV."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise FormatError(f"{path}: cannot read map image: {exc.strerror}") from None
    if raw[:2] in (b"P5", b"P2"):
        return _parse_pgm(raw, path)
    import cv2

    try:
        img = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED) if raw else None
    except cv2.error:
        img = None
    if img is None:
        raise FormatError(f"{path}: not a readable image")
    if img.dtype != np.uint8:
        raise FormatError(f"{path}: map images must be 8-bit, got {img.dtype}")
    if img.ndim == 3:
        img = img[..., [2, 1, 0] + list(range(3, img.shape[2]))] if img.shape[2] >= 3 else img
    return img


def _parse_pgm(raw: bytes, path: Path) -> np.ndarray:
    tokens = []
    pos = 0
    while len(tokens) < 4:
        while pos < len(raw) and raw[pos : pos + 1].isspace():
            pos += 1
        if pos < len(raw) and raw[pos : pos + 1] == b"#":
            while pos < len(raw) and raw[pos : pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < len(raw) and not raw[pos : pos + 1].isspace() and raw[pos : pos + 1] != b"#":
            pos += 1
        if start == pos:
            raise FormatError(f"{path}: truncated PGM header")
        tokens.append(raw[start:pos])
    magic = tokens[0]
    try:
        width, height, maxval = (int(t) for t in tokens[1:])
    except ValueError:
        raise FormatError(f"{path}: malformed PGM header {b' '.join(tokens)!r}") from None
    if width <= 0 or height <= 0 or not 0 < maxval < 256:
        raise FormatError(f"{path}: unsupported PGM size {width}x{height} or maxval {maxval} (need 8-bit)")
    if magic == b"P5":
        body = raw[pos + 1 : pos + 1 + width * height]
        if len(body) != width * height:
            raise FormatError(f"{path}: PGM data truncated: {len(body)} of {width * height} bytes")
        img = np.frombuffer(body, np.uint8).reshape(height, width)
    else:
        try:
            values = np.array(raw[pos:].split(), dtype=np.int64)
        except (ValueError, OverflowError):
            raise FormatError(f"{path}: non-numeric PGM data") from None
        if values.size != width * height:
            raise FormatError(f"{path}: PGM data has {values.size} of {width * height} values")
        if values.size and values.min() < 0:
            raise FormatError(f"{path}: PGM value {values.min()} is negative")
        img = values.reshape(height, width)
    if img.max() > maxval:
        raise FormatError(f"{path}: PGM value {img.max()} exceeds maxval {maxval}")
    if maxval != 255:
        return np.rint(img.astype(np.float64) * 255.0 / maxval).astype(np.uint8)
    return img.astype(np.uint8, copy=False)


def save_map(grid: OccupancyGrid, yaml_path: str | Path) -> Path:
    """Write ``grid`` as map_server YAML + binary PGM beside it (same stem), each atomically. Returns the YAML path."""
    yaml_path = Path(yaml_path)
    pgm_path = yaml_path.with_suffix(".pgm")
    d = grid.data.astype(np.int16)
    img = np.full(d.shape, 205, dtype=np.uint8)
    img[(d >= 0) & (d <= 25)] = 254
    img[d >= 65] = 0
    img = img[::-1]
    yaml_path.parent.mkdir(parents=True, exist_ok=True)
    header = f"P5\n# tagloc map, resolution {grid.resolution} m\n{grid.width} {grid.height}\n255\n".encode()
    meta = {
        "image": pgm_path.name,
        "resolution": float(grid.resolution),
        "origin": [float(v) for v in grid.origin],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
        "mode": "trinary",
    }
    # Both files are complete before either replaces its old version.
    with atomic_path(pgm_path) as pgm_tmp, atomic_path(yaml_path) as yaml_tmp:
        pgm_tmp.write_bytes(header + np.ascontiguousarray(img).tobytes())
        yaml_tmp.write_text(yaml.safe_dump(meta, sort_keys=False))
    return yaml_path
