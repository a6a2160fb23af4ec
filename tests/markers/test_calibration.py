"""ChArUco intrinsics calibration on boards rendered through a camera with known K and distortion."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from tagloc.cli import main
from tagloc.errors import ConfigError, InputError
from tagloc.geometry import matrix_from_rpy
from tagloc.markers.calibration import BoardConfig, board_image, calibrate_camera, detect_board
from tagloc.markers.camera import CameraModel, camera_preset, load_camera_info

_SUPERSAMPLE = 2
_MARGIN = 0.02  # white paper around the board [m]


class BoardRenderer:
    """Render a printed board (white margin) through ``camera``: each (supersampled) pixel's ray,
    undistorted with the camera's own model, meets the board plane; the texture is sampled there and
    the supersamples are area-averaged. The ground truth is the camera."""

    def __init__(self, camera: CameraModel, board: BoardConfig, pixels_per_square: int = 60):
        self.camera, self.board = camera, board
        tex = board_image(board, pixels_per_square)
        self.ppm = pixels_per_square / board.square_length
        pad = int(round(_MARGIN * self.ppm))
        self.margin = pad / self.ppm
        self.texture = cv2.copyMakeBorder(tex, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)
        s = _SUPERSAMPLE
        u, v = np.meshgrid(
            (np.arange(camera.width * s) + 0.5) / s - 0.5, (np.arange(camera.height * s) + 0.5) / s - 0.5
        )
        xy = camera.normalize(np.c_[u.ravel(), v.ravel()])
        self.rays = np.c_[xy, np.ones(len(xy))].astype(np.float32)  # (P, 3) normalised, z = 1

    def render(self, board_in_camera: np.ndarray, rng: np.random.Generator, noise: float = 2.0) -> np.ndarray:
        r, t = board_in_camera[:3, :3], board_in_camera[:3, 3]
        plane = np.linalg.inv(np.column_stack([r[:, 0], r[:, 1], t]))  # normalised image -> board (X, Y, 1)
        q = self.rays @ plane.T.astype(np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            bx, by = q[:, 0] / q[:, 2], q[:, 1] / q[:, 2]
        behind = q[:, 2] <= 0
        mx = ((bx + self.margin) * self.ppm - 0.5).astype(np.float32)
        my = ((by + self.margin) * self.ppm - 0.5).astype(np.float32)
        mx[behind] = -1e6
        cam, s = self.camera, _SUPERSAMPLE
        shape = (cam.height * s, cam.width * s)
        big = cv2.remap(
            self.texture, mx.reshape(shape), my.reshape(shape), cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
            borderValue=180,
        )
        img = cv2.resize(big, (cam.width, cam.height), interpolation=cv2.INTER_AREA).astype(np.float32)
        img = 30.0 + img * (200.0 / 255.0) + noise * rng.standard_normal(img.shape, dtype=np.float32)
        return np.clip(img + 0.5, 0, 255).astype(np.uint8)


def board_poses(board: BoardConfig, rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """Board poses in the optical frame: 0.3-0.45 m away, tilted up to 40 deg, spread over the view."""
    w, h = board.size
    out = []
    for k in range(n):
        roll, pitch = rng.uniform(-0.7, 0.7, 2) if k else (0.0, 0.0)
        rot = matrix_from_rpy(roll, pitch, rng.uniform(-0.4, 0.4))
        centre = [rng.uniform(-0.1, 0.1), rng.uniform(-0.07, 0.07), rng.uniform(0.3, 0.45)] if k else [0, 0, 0.45]
        t = np.eye(4)
        t[:3, :3] = rot
        t[:3, 3] = np.asarray(centre) - rot @ [w / 2, h / 2, 0.0]
        out.append(t)
    return out


def distorted_camera() -> CameraModel:
    base = camera_preset("d435i_480")
    k = base.K.copy()
    k[0, 0], k[1, 1], k[0, 2], k[1, 2] = 608.0, 612.0, 324.0, 236.0
    return CameraModel(640, 480, k, [-0.12, 0.08, 0.0008, -0.0005, 0.0], name="truth")


@pytest.fixture(scope="module")
def calibrated():
    camera, board = distorted_camera(), BoardConfig()
    renderer = BoardRenderer(camera, board)
    rng = np.random.default_rng(7)
    views = [(f"view {k}", renderer.render(p, rng)) for k, p in enumerate(board_poses(board, rng, 14))]
    return camera, board, views, calibrate_camera(views, board, name="fitted")


def test_detect_board_finds_every_corner_of_a_frontal_view():
    camera, board = distorted_camera(), BoardConfig()
    pose = board_poses(board, np.random.default_rng(0), 1)[0]
    image = BoardRenderer(camera, board).render(pose, np.random.default_rng(1))
    ids, obj, img = detect_board(image, board)
    assert len(ids) == board.corners == 24
    expected = camera.project(obj @ pose[:3, :3].T + pose[:3, 3])
    assert np.max(np.linalg.norm(img - expected, axis=1)) < 0.3


def test_calibration_recovers_k_and_distortion(calibrated):
    camera, _, views, cal = calibrated
    fit = cal.camera
    for name in ("fx", "fy", "cx", "cy"):
        true, got = getattr(camera, name), getattr(fit, name)
        assert abs(got - true) / true < 0.005, (name, got, true)  # the bar: 0.5 %
        assert abs(got - true) < 4.0 * cal.std[name] + 0.5, (name, got, true, cal.std[name])
    assert len(cal.views) == len(views) and not cal.skipped
    assert cal.rms_px < 0.3
    # The distortion field (pixel minus its undistorted pixel, each model with its own K), over
    # the part of the image the views covered: within 10 % of the true field's largest shift.
    seen = np.vstack([detect_board(image, BoardConfig())[2] for _, image in views])
    lo, hi = seen.min(axis=0), seen.max(axis=0)
    u, v = np.meshgrid(np.linspace(lo[0], hi[0], 9), np.linspace(lo[1], hi[1], 7))
    p = np.c_[u.ravel(), v.ravel()]
    true_shift, fit_shift = p - camera.undistort_pixels(p), p - fit.undistort_pixels(p)
    assert np.abs(true_shift).max() > 5.0
    assert np.max(np.linalg.norm(fit_shift - true_shift, axis=1)) < 0.1 * np.abs(true_shift).max()
    assert fit.distortion_model == "plumb_bob" and fit.name == "fitted"


def test_calibration_needs_views_of_the_board():
    board = BoardConfig()
    blank = [(f"blank {k}", np.full((480, 640), 128, np.uint8)) for k in range(5)]
    with pytest.raises(InputError, match="only 0 view"):
        calibrate_camera(blank, board)
    with pytest.raises(InputError, match="expected a grey"):
        calibrate_camera([("colour", np.zeros((4, 4, 3), np.uint8))], board)


def test_board_config_is_checked():
    with pytest.raises(ValueError, match="marker_length"):
        BoardConfig(marker_length=0.04)
    with pytest.raises(ValueError, match="fewer than"):
        BoardConfig(squares_x=12, squares_y=10, dictionary="DICT_4X4_50")
    with pytest.raises(ConfigError):
        board_image(BoardConfig(), 2)
    assert math.isclose(BoardConfig().size[0], 0.224)


def test_camera_calibrate_command_writes_camera_info(calibrated, tmp_path, capsys):
    camera, _, views, _ = calibrated
    for source, image in views:
        cv2.imwrite(str(tmp_path / f"{source.replace(' ', '_')}.png"), image)
    (tmp_path / "notes.txt").write_text("not an image, not read")
    out = tmp_path / "cam.yaml"
    assert main(["camera", "calibrate", str(tmp_path), "--out", str(out), "--name", "cal"]) == 0
    fit = load_camera_info(out)
    for name in ("fx", "fy", "cx", "cy"):
        assert abs(getattr(fit, name) - getattr(camera, name)) / getattr(camera, name) < 0.005
    text = capsys.readouterr().out
    assert f"{len(views)} view(s)" in text and "reprojection RMS" in text
    assert main(["camera", "calibrate", str(tmp_path), "--out", str(out)]) == 1  # exists
    assert "exists" in capsys.readouterr().err
    assert main(["camera", "calibrate", str(tmp_path / "absent.png"), "--out", str(tmp_path / "x.yaml")]) == 1
    assert "cannot read image" in capsys.readouterr().err


def test_camera_board_is_drawn_at_true_size(tmp_path):
    out = tmp_path / "board.png"
    assert main(["camera", "board", "--out", str(out), "--dpi", "150"]) == 0
    page = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    assert abs(page.shape[1] - 297 / 25.4 * 150) <= 1 and abs(page.shape[0] - 210 / 25.4 * 150) <= 1  # A4
    board = BoardConfig()
    ids, obj, img = detect_board(page, board)
    assert len(ids) == board.corners
    # Corner spacing on the page: square_length at 150 dpi (a printer at 100 % keeps it).
    scale = np.linalg.lstsq(obj[:, :2] - obj[:, :2].mean(0), img - img.mean(0), rcond=None)[0]
    assert np.allclose(np.abs(np.diag(scale)), 150 / 0.0254, rtol=2e-3)
    assert main(["camera", "board", "--out", str(out)]) == 1  # exists
    bad = tmp_path / "bad.yaml"
    bad.write_text("squares_x: 7\nsquare_size: 0.03\n")
    assert main(["camera", "board", "--out", str(tmp_path / "b.pdf"), "--board", str(bad)]) == 1
    assert main(["camera", "board", "--out", str(tmp_path / "b.pdf")]) == 0
    assert (tmp_path / "b.pdf").read_bytes()[:4] == b"%PDF"
