"""Robot pose from ceiling markers (the dissertation's Algorithm 1, with gating and a covariance).

For each detected marker: look it up in the database, solve its pose, gate it, and turn it into
``base_in_map`` in SE(2) with a covariance. Two solvers:

- ``ippe``: IPPE_SQUARE gives ``marker_in_camera``; Algorithm 1 gives
  ``base_in_map = marker_in_map ∘ marker_in_camera⁻¹ ∘ camera_in_base⁻¹``, projected to SE(2).
  Of IPPE's two solutions the one whose marker normal agrees with the known camera tilt is used
  when the marker is horizontal (ceiling), else the one with the lower reprojection error.
- ``planar``: the robot's 3 DoF fitted directly to the corners (:func:`~tagloc.markers.pose.solve_planar`).

With several markers accepted, ``closest`` keeps the nearest one (the dissertation's rule) and
``fused`` combines all (a joint planar fit, or the information-weighted mean for ``ippe``).

Covariance model (diagonal in map; ``d`` camera–marker distance [m], ``h`` its vertical part,
``theta`` viewing angle, ``e`` RMS reprojection error [px], ``f`` focal length [px], ``s`` marker
side [px], ``sigma_eff² = sigma_px² + e²``)::

    var_xy  = sigma_xy_min² + (d · sigma_eff / (2 f cos theta))² + (h · sigma_tilt)²
              [+ for ippe: (d · k · sigma_eff · f / s²)²]
    var_yaw = sigma_yaw_min² + (sigma_eff / (s cos theta))²

The ``ippe`` term models its noisy marker tilt, which moves the camera sideways by ``d`` times the
tilt error; ``k = ippe_rotation_gain``.

A surveyed database carries each marker's pose covariance ``Σ_m`` (6×6 over x, y, z, roll, pitch,
yaw, :meth:`MarkerDatabase.pose_cov <tagloc.markers.database.MarkerDatabase.pose_cov>`); the fix
``base_in_map = marker_in_map ∘ base_in_marker`` then gets ``J Σ_m Jᵀ`` added
(:func:`marker_pose_jacobian`). Where that share goes is ``survey_covariance``: ``screen`` (the
default) gives it to the consistency check only (``MarkerObservation.marker_cov``, added to ``cov``
there: a marker is judged against what the survey knows of it), ``fuse`` adds it to ``cov`` too (the
fix is weighed with it; measured in docs/markers.md, *A surveyed marker's covariance in its fixes*:
no gain), ``off`` ignores it. With ``planar`` the fit moves with a rigid motion of the marker in
the plane: x and y pass through, its yaw turns the fix about the marker centre (the lever arm), and
its height slides the camera along its ray to the marker; with ``ippe`` the marker's tilt turns the
camera about the marker too and ``J`` is the full 3×6 Jacobian of the composition. A marker without
a covariance adds nothing, so a hand-measured database gives the fixes it gave before.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from tagloc.config import check_range
from tagloc.errors import InputError
from tagloc.geometry import (
    invert,
    se2_from_transform,
    transform,
    transform_from_se2,
    transform_from_xyzrpy,
    wrap_angle,
)
from tagloc.markers.camera import CameraModel
from tagloc.markers.database import Marker, MarkerDatabase, marker_rotation
from tagloc.markers.detection import Detection, MarkerDetector
from tagloc.markers.pose import MarkerPose, base_from_marker, solve_ippe, solve_planar

SOLVERS = ("planar", "ippe")
COMBINE = ("fused", "closest")
#: Where a surveyed marker's covariance goes (module docstring).
SURVEY_COVARIANCE = ("screen", "fuse", "off")
#: Rejection reasons, in the order they are checked (``off_map``: by :class:`tagloc.localizer.Localizer`,
#: a fix outside the map).
REASONS = ("unknown_id", "image_edge", "solver_failed", "reprojection", "ambiguity", "viewing_angle", "off_map")


@dataclass(frozen=True)
class MarkerLocalizerConfig:
    """Gating thresholds and covariance model of marker fixes.

    Parameters
    ----------
    solver : str
        ``planar`` or ``ippe``.
    combine : str
        ``fused`` or ``closest``.
    max_viewing_angle : float
        Reject a marker seen more obliquely than this [rad] (angle between its normal and the line of sight).
    edge_margin : float
        Reject a marker with a corner closer than this to the image border [px].
    max_reprojection_error : float
        Reject a fit whose RMS reprojection error exceeds this [px].
    max_ambiguity_ratio : float
        ``ippe``: reject when the two IPPE solutions fit about equally well (ratio above this) and
        differ by more than ``ambiguity_min_angle``.
    ambiguity_min_angle : float
        [rad]; see above.
    sigma_px, sigma_xy_min, sigma_yaw_min, sigma_tilt, ippe_rotation_gain : float
        Covariance model (module docstring): corner noise [px], floors [m], [rad], unmodelled
        camera tilt [rad], and the IPPE rotation-noise gain.
    survey_covariance : str
        A surveyed marker's own covariance: ``screen`` (the consistency check only), ``fuse``
        (the fix covariance too) or ``off`` (module docstring).
    """

    solver: str = "planar"
    combine: str = "fused"
    max_viewing_angle: float = math.radians(40.0)
    edge_margin: float = 4.0
    max_reprojection_error: float = 2.0
    max_ambiguity_ratio: float = 0.9
    ambiguity_min_angle: float = math.radians(5.0)
    sigma_px: float = 0.1
    sigma_xy_min: float = 0.005
    sigma_yaw_min: float = 0.003
    sigma_tilt: float = math.radians(0.5)
    ippe_rotation_gain: float = 1.0
    survey_covariance: str = "screen"

    def __post_init__(self):
        if self.solver not in SOLVERS:
            raise ValueError(f"solver={self.solver!r} is not one of {', '.join(SOLVERS)}")
        if self.combine not in COMBINE:
            raise ValueError(f"combine={self.combine!r} is not one of {', '.join(COMBINE)}")
        if self.survey_covariance not in SURVEY_COVARIANCE:
            raise ValueError(
                f"survey_covariance={self.survey_covariance!r} is not one of {', '.join(SURVEY_COVARIANCE)}")
        check_range("max_viewing_angle", self.max_viewing_angle, 0.0, math.pi / 2)
        check_range("edge_margin", self.edge_margin, 0.0)
        check_range("max_reprojection_error", self.max_reprojection_error, 0.0)
        check_range("max_ambiguity_ratio", self.max_ambiguity_ratio, 0.0, 1.0)
        check_range("ambiguity_min_angle", self.ambiguity_min_angle, 0.0, math.pi)
        for name in ("sigma_px", "sigma_xy_min", "sigma_yaw_min", "sigma_tilt", "ippe_rotation_gain"):
            check_range(name, getattr(self, name), 0.0)


@dataclass(frozen=True)
class MarkerObservation:
    """One detected marker after solving and gating.

    ``detection`` is None for a pose solved elsewhere (:meth:`MarkerLocalizer.observe_pose`).
    ``base_in_map`` (3,) and ``cov`` (3, 3) are set for an accepted marker; ``marker_in_camera``
    (4, 4) whenever a pose could be solved; ``ippe`` (both IPPE solutions) with the ``ippe``
    solver. ``reason`` is "" for an accepted marker, else one of
    :data:`REASONS`. ``distance`` [m], ``viewing_angle`` [rad] and ``reprojection_error`` [px] are
    NaN when not computed. ``marker_cov`` (3, 3): a surveyed marker's share of the fix covariance
    that is not in ``cov`` and that the consistency check adds to it (``survey_covariance``
    ``screen``), else None.
    """

    detection: Detection | None
    marker: Marker | None
    accepted: bool
    reason: str
    marker_in_camera: np.ndarray | None = None
    ippe: MarkerPose | None = None
    base_in_map: np.ndarray | None = None
    cov: np.ndarray | None = None
    distance: float = float("nan")
    viewing_angle: float = float("nan")
    reprojection_error: float = float("nan")
    marker_cov: np.ndarray | None = None

    @property
    def screen_cov(self) -> np.ndarray:
        """The covariance the consistency check judges the fix with: ``cov`` plus ``marker_cov``."""
        return self.cov if self.marker_cov is None else self.cov + self.marker_cov


@dataclass(frozen=True)
class MarkerFix:
    """The robot pose from the accepted markers of one image.

    Attributes
    ----------
    base_in_map : ndarray (3,)
        ``[x, y, yaw]`` [m, m, rad].
    cov : ndarray (3, 3)
        Covariance [m², rad²].
    marker_ids : tuple of int
        Markers used.
    """

    base_in_map: np.ndarray
    cov: np.ndarray
    marker_ids: tuple[int, ...]


def _as_transform(camera_in_base) -> np.ndarray:
    a = np.asarray(camera_in_base, float)
    if a.shape == (4, 4):
        return a
    if a.shape == (6,):
        return transform_from_xyzrpy(*a)
    raise ValueError(f"camera_in_base must be a 4x4 transform or (x, y, z, roll, pitch, yaw), got shape {a.shape}")


def marker_pose_jacobian(marker: Marker, base_in_map, camera_in_map=None, base_in_marker=None) -> np.ndarray:
    """Jacobian (3, 6) of the fix ``[x, y, yaw]`` with respect to the marker's database pose.

    Columns: the marker's x, y, z, roll, pitch, yaw (:class:`~tagloc.markers.database.Marker`).

    - ``planar`` (give ``camera_in_map``, the camera's position (3,) in map): the fit moves with a
      rigid motion of the marker in the plane, so x and y pass through and yaw turns the fix about
      the marker centre (the lever arm ``[-(y_b - y_m), x_b - x_m]``); a marker higher by ``δz``
      keeps the camera on the same ray, moving the fix by ``(camera - marker)_xy · δz / h`` (``h``
      the marker's height above the camera). Its roll and pitch tilt the corners by a marker's
      half side at most and are left out.
    - ``ippe`` (give ``base_in_marker`` (4, 4), base_link in the marker frame): all six columns of
      ``se2(marker_in_map(p) · base_in_marker)`` by central differences (step 1e-6 m or rad).
    """
    b = np.asarray(base_in_map, float)
    if base_in_marker is None:
        c = np.asarray(camera_in_map, float)
        j = np.zeros((3, 6))
        j[0, 0] = j[1, 1] = j[2, 5] = 1.0
        j[:2, 2] = (c[:2] - (marker.x, marker.y)) / max(marker.z - c[2], 1e-3)
        j[0, 5] = -(b[1] - marker.y)
        j[1, 5] = b[0] - marker.x
        return j
    step = 1e-6
    pose = np.array([marker.x, marker.y, marker.z, marker.roll, marker.pitch, marker.yaw])
    j = np.empty((3, 6))
    for k in range(6):
        ends = []
        for sign in (1.0, -1.0):
            p = pose.copy()
            p[k] += sign * step
            marker_in_map = transform(marker_rotation(*p[3:]), p[:3])  # as Marker.marker_in_map
            ends.append(se2_from_transform(marker_in_map @ base_in_marker))
        d = ends[0] - ends[1]
        d[2] = wrap_angle(d[2])
        j[:, k] = d / (2.0 * step)
    return j


def viewing_geometry(marker_in_camera) -> tuple[float, float]:
    """Distance [m] from the camera to the marker centre and viewing angle [rad] (0 = head-on)."""
    t = np.asarray(marker_in_camera, float)
    pos = t[:3, 3]
    d = float(np.linalg.norm(pos))
    cos_a = float(np.clip(-(t[:3, 2] @ pos) / max(d, 1e-12), -1.0, 1.0))
    return d, math.acos(cos_a)


class MarkerLocalizer:
    """Turns detections into gated robot-pose fixes, counting the reasons for every rejection.

    Parameters
    ----------
    config : MarkerLocalizerConfig
    camera : CameraModel
    camera_in_base : ndarray (4, 4) or (6,)
        Optical frame in base_link (4×4, or x, y, z [m], roll, pitch, yaw [rad]).
    markers : MarkerDatabase
    detector : MarkerDetector, optional
        Used by :meth:`locate`.
    """

    def __init__(
        self,
        config: MarkerLocalizerConfig,
        camera: CameraModel,
        camera_in_base,
        markers: MarkerDatabase,
        detector: MarkerDetector | None = None,
    ):
        self.config = config
        self.camera = camera
        self.camera_in_base = _as_transform(camera_in_base)
        self.markers = markers
        self.detector = detector
        self.rejections: Counter[str] = Counter()
        self.accepted = 0
        self._corners_in_map: np.ndarray | None = None

    # ------------------------------------------------------------ covariance
    def covariance(self, distance, height, viewing_angle, reprojection_error, side_px) -> np.ndarray:
        """Covariance (3, 3) of a one-marker fix (module docstring)."""
        cfg = self.config
        f = (self.camera.fx + self.camera.fy) / 2.0
        cos_t = max(math.cos(viewing_angle), 0.05)
        sig2 = cfg.sigma_px**2 + reprojection_error**2
        var_xy = cfg.sigma_xy_min**2 + sig2 * (distance / (2.0 * f * cos_t)) ** 2 + (height * cfg.sigma_tilt) ** 2
        if cfg.solver == "ippe":
            var_xy += sig2 * (distance * cfg.ippe_rotation_gain * f / max(side_px, 1.0) ** 2) ** 2
        var_yaw = cfg.sigma_yaw_min**2 + sig2 / (max(side_px, 1.0) * cos_t) ** 2
        return np.diag([var_xy, var_xy, var_yaw])

    def _with_marker_share(self, cov, marker: Marker, base_in_map, marker_in_camera, solver=None):
        """``(cov, marker_cov)`` of a fix with the marker's own pose uncertainty (module docstring)."""
        mode = self.config.survey_covariance
        pose_cov = self.markers.pose_cov(marker.id)
        if pose_cov is None or mode == "off":
            return cov, None
        if (solver or self.config.solver) == "planar":
            camera = transform_from_se2(base_in_map) @ self.camera_in_base
            j = marker_pose_jacobian(marker, base_in_map, camera_in_map=camera[:3, 3])
        else:
            j = marker_pose_jacobian(marker, base_in_map, base_in_marker=invert(self.camera_in_base @ marker_in_camera))
        share = j @ pose_cov @ j.T
        share = 0.5 * (share + share.T)
        return (cov + share, None) if mode == "fuse" else (cov, share)

    # ------------------------------------------------------------ one marker
    def _choose_ippe(self, pose: MarkerPose, marker: Marker) -> np.ndarray:
        normal_in_map = marker.marker_in_map()[:3, 2]
        if np.hypot(normal_in_map[0], normal_in_map[1]) > 1e-6:
            return pose.marker_in_camera
        # Horizontal marker: its normal in the camera frame does not depend on the robot pose.
        expected = self.camera_in_base[:3, :3].T @ normal_in_map
        a = pose.marker_in_camera[:3, 2] @ expected
        b = pose.alternative[:3, 2] @ expected
        return pose.marker_in_camera if a >= b else pose.alternative

    def observe_one(self, det: Detection) -> MarkerObservation:
        """Solve and gate one detection (does not update the counters)."""
        cfg, cam = self.config, self.camera
        marker = self.markers.get(det.id)
        if marker is None:
            return MarkerObservation(det, None, False, "unknown_id")
        c = det.corners
        m = cfg.edge_margin
        if (
            np.any(c[:, 0] < m - 0.5)
            or np.any(c[:, 1] < m - 0.5)
            or np.any(c[:, 0] > cam.width - 0.5 - m)
            or np.any(c[:, 1] > cam.height - 0.5 - m)
        ):
            return MarkerObservation(det, marker, False, "image_edge")
        marker_in_map = marker.marker_in_map()
        ippe = None
        if cfg.solver == "ippe":
            try:
                ippe = solve_ippe(cam, c, marker.size)
            except ValueError:
                return MarkerObservation(det, marker, False, "solver_failed")
            marker_in_camera = self._choose_ippe(ippe, marker)
            base_in_map = se2_from_transform(base_from_marker(marker_in_map, marker_in_camera, self.camera_in_base))
            error = ippe.error if marker_in_camera is ippe.marker_in_camera else ippe.alternative_error
        else:
            sol = solve_planar(cam, self.camera_in_base, marker.corners_in_map(), c)
            if sol is None:
                return MarkerObservation(det, marker, False, "solver_failed")
            base_in_map, error = sol.base_in_map, sol.error
            marker_in_camera = invert(transform_from_se2(base_in_map) @ self.camera_in_base) @ marker_in_map
        distance, angle = viewing_geometry(marker_in_camera)
        common = dict(
            marker_in_camera=marker_in_camera,
            ippe=ippe,
            distance=distance,
            viewing_angle=angle,
            reprojection_error=error,
        )
        if not error <= cfg.max_reprojection_error:
            return MarkerObservation(det, marker, False, "reprojection", **common)
        if (
            cfg.solver == "ippe"
            and ippe.ambiguity_ratio > cfg.max_ambiguity_ratio
            and ippe.flip_angle > cfg.ambiguity_min_angle
        ):
            return MarkerObservation(det, marker, False, "ambiguity", **common)
        if angle > cfg.max_viewing_angle:
            return MarkerObservation(det, marker, False, "viewing_angle", **common)
        height = abs(marker_in_camera[2, 3])
        cov = self.covariance(distance, height, angle, error, det.side_px)
        cov, extra = self._with_marker_share(cov, marker, base_in_map, marker_in_camera)
        return MarkerObservation(det, marker, True, "", base_in_map=base_in_map, cov=cov, marker_cov=extra, **common)

    def observe_pose(self, marker_id: int, marker_in_camera) -> MarkerObservation:
        """Gate one marker pose solved elsewhere (aruco_detect, ar_track_alvar); no counters.

        ``marker_in_camera`` (4, 4) is the marker in the optical frame. With no corners, the
        reprojection error counts as 0 and the marker's side in pixels is taken as
        ``f · size / distance``; only the unknown-id and viewing-angle gates apply.
        """
        t = np.asarray(marker_in_camera, float)
        if t.shape != (4, 4) or not np.isfinite(t).all():
            raise InputError(f"marker {marker_id}: marker_in_camera must be a finite 4x4 transform")
        r = t[:3, :3]
        if not (np.allclose(r.T @ r, np.eye(3), atol=1e-3) and np.linalg.det(r) > 0
                and np.array_equal(t[3], [0.0, 0.0, 0.0, 1.0])):
            raise InputError(f"marker {marker_id}: marker_in_camera is not a rigid transform")
        marker = self.markers.get(int(marker_id))
        if marker is None:
            return MarkerObservation(None, None, False, "unknown_id", marker_in_camera=t)
        distance, angle = viewing_geometry(t)
        common = dict(marker_in_camera=t, distance=distance, viewing_angle=angle, reprojection_error=0.0)
        if angle > self.config.max_viewing_angle:
            return MarkerObservation(None, marker, False, "viewing_angle", **common)
        base_in_map = se2_from_transform(base_from_marker(marker.marker_in_map(), t, self.camera_in_base))
        side_px = 0.5 * (self.camera.fx + self.camera.fy) * marker.size / max(distance, 1e-6)
        cov = self.covariance(distance, abs(t[2, 3]), angle, 0.0, side_px)
        cov, extra = self._with_marker_share(cov, marker, base_in_map, t, solver="ippe")
        return MarkerObservation(None, marker, True, "", base_in_map=base_in_map, cov=cov, marker_cov=extra, **common)

    def count(self, observations) -> None:
        """Add ``observations`` to the accepted and rejection counters."""
        for o in observations:
            if o.accepted:
                self.accepted += 1
            else:
                self.rejections[o.reason] += 1

    # ------------------------------------------------------------ several
    def observe(self, detections) -> tuple[list[MarkerObservation], MarkerFix | None]:
        """Gate all detections of one image and combine the accepted ones; updates the counters."""
        obs = [self.observe_one(d) for d in detections]
        self.count(obs)
        return obs, self.combine([o for o in obs if o.accepted])

    def combine(self, accepted: list[MarkerObservation]) -> MarkerFix | None:
        """One fix from accepted observations (``closest`` or ``fused``)."""
        if not accepted:
            return None
        closest = min(accepted, key=lambda o: o.distance)
        if self.config.combine == "closest" or len(accepted) == 1:
            return MarkerFix(closest.base_in_map, closest.cov, (closest.marker.id,))
        ids = tuple(o.marker.id for o in accepted)
        # The unmodelled tilt is common to all markers of one image: it does not average out.
        tilt = [np.diag([1.0, 1.0, 0.0]) * (o.marker_in_camera[2, 3] * self.config.sigma_tilt) ** 2 for o in accepted]
        weights = [np.linalg.inv(o.cov - t) for o, t in zip(accepted, tilt, strict=True)]
        info = sum(weights)
        cov = np.linalg.inv(info) + sum(tilt) / len(tilt)
        if self.config.solver == "planar" and all(o.detection is not None for o in accepted):
            corners = np.concatenate([o.marker.corners_in_map() for o in accepted])
            pixels = np.concatenate([o.detection.corners for o in accepted])
            sol = solve_planar(self.camera, self.camera_in_base, corners, pixels, initial=closest.base_in_map)
            if sol is not None and sol.error <= self.config.max_reprojection_error:
                return MarkerFix(sol.base_in_map, cov, ids)
            return MarkerFix(closest.base_in_map, closest.cov, (closest.marker.id,))
        xy = np.linalg.solve(
            info[:2, :2], sum(w[:2, :2] @ o.base_in_map[:2] for w, o in zip(weights, accepted, strict=True))
        )
        wy = np.array([w[2, 2] for w in weights])
        yaws = np.array([o.base_in_map[2] for o in accepted])
        yaw = math.atan2(np.sum(wy * np.sin(yaws)), np.sum(wy * np.cos(yaws)))
        return MarkerFix(np.array([xy[0], xy[1], wrap_angle(yaw)]), cov, ids)

    def predict_rois(
        self,
        base_in_map,
        position_std: float = 0.0,
        yaw_std: float = 0.0,
        pad_fraction: float = 0.25,
        pad_px: float = 8.0,
    ) -> list[tuple]:
        """Pixel boxes ``(x0, y0, x1, y1)`` around the database markers expected in view.

        Parameters
        ----------
        base_in_map : array_like (3,)
            Predicted robot pose (e.g. the filter estimate) [m, m, rad].
        position_std, yaw_std : float
            Standard deviations [m], [rad] of that prediction; each box grows by the 3-sigma image
            shift of its marker (position error plus yaw error times the marker's horizontal
            distance from base_link).
        pad_fraction, pad_px : float
            Further growth by ``pad_fraction`` × the marker's larger side [px] plus ``pad_px``, which
            keeps the white quiet zone (1/8 of the side for a 36h11 tag) inside the box.
        """
        if self._corners_in_map is None:
            self._corners_in_map = np.array([m.corners_in_map() for m in self.markers]).reshape(-1, 4, 3)
        base = np.asarray(base_in_map, float)
        world_in_cam = invert(transform_from_se2(base) @ self.camera_in_base)
        pts = self._corners_in_map @ world_in_cam[:3, :3].T + world_in_cam[:3, 3]
        front = np.all(pts[..., 2] > 0.05, axis=1)
        if not np.any(front):
            return []
        uv = self.camera.project(pts[front].reshape(-1, 3)).reshape(-1, 4, 2)
        lo, hi = uv.min(axis=1), uv.max(axis=1)
        centres = self._corners_in_map[front].mean(axis=1)
        lever = np.hypot(centres[:, 0] - base[0], centres[:, 1] - base[1])
        shift_m = 3.0 * (position_std + yaw_std * lever)
        f = max(self.camera.fx, self.camera.fy)
        pad = pad_fraction * np.max(hi - lo, axis=1) + pad_px + shift_m * f / pts[front][:, :, 2].mean(axis=1)
        w, h = self.camera.width, self.camera.height
        inside = (hi[:, 0] >= 0) & (lo[:, 0] <= w - 1) & (hi[:, 1] >= 0) & (lo[:, 1] <= h - 1)
        return [(*(lo[i] - pad[i]), *(hi[i] + pad[i])) for i in np.flatnonzero(inside)]

    def locate(self, image, source: str = "image") -> tuple[list[MarkerObservation], MarkerFix | None]:
        """Detect, gate and combine in one image (needs ``detector``)."""
        if self.detector is None:
            raise ValueError("MarkerLocalizer.locate needs a detector")
        return self.observe(self.detector.detect(image, source))

    def rejection_summary(self) -> dict[str, int]:
        """Counts of accepted markers and of each rejection reason so far."""
        return {"accepted": self.accepted, **{r: self.rejections.get(r, 0) for r in REASONS}}
