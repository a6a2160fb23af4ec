"""Marker survey: every marker's pose in the map, and the camera's tilt, from a drive.

Inputs are robot poses (``base_in_map``, planar: the robot drives on the floor) and the image
corners of the markers each camera frame saw. One marker in view at a time is enough: the robot
poses carry the map frame from one marker to the next.

The unknowns are each marker's 6-DoF pose (database parameters ``x, y, z, roll, pitch, yaw``,
see :mod:`tagloc.markers.database`) and, with ``calibrate_tilt``, the camera's roll and pitch in
base_link. They are fitted jointly by robust (Huber) least squares on the pixel residuals of all
corners of all sightings::

    r = project(camera_in_base⁻¹ · base_in_map_k⁻¹ · marker_in_map_j · corner_c) − pixel

A tilt of the camera moves every marker's apparent position by ``h · tilt`` along a direction
fixed in base_link (``h`` the height of the marker above the camera). One fix cannot tell that
from the robot's position; markers passed at different headings can, because the displacement
turns with the robot while the markers stay put. The fit therefore needs markers seen from
several headings (a drive there and back is enough). The camera's offset and height stay as
configured: a horizontal offset looks like a tilt to markers at one height, and the height trades
with the markers' heights.

Covariance: ``s² (JᵀJ)⁻¹`` of the (robustly weighted) Jacobian at the solution, with ``s²`` the
residual variance per degree of freedom; plus the robot poses' share, from the spread of the
single sightings (:func:`_pose_uncertainty`); carried into the output frame together with the
uncertainty of the markers that fix it (:func:`_output_cov`).

With a known database, :func:`estimate_tilt` fits the tilt alone; then any heading will do, as the
markers' known poses tell the shift from the robot's position (poses from a localizer that does not
use the camera, e.g. AMCL on the LiDAR).

Frame: the fit is made in the frame of the robot poses. The result is then moved rigidly in the
plane (x, y, yaw about the vertical) so that

- the anchors (markers with a given pose) come out at their given poses (one anchor: its pose;
  several: the least-squares fit of their positions), or else
- ``origin="first"``: the first marker seen is at x = y = 0 with yaw 0 (its height is kept), as
  the dissertation's marker 0, or
- ``origin="poses"``: the poses' own frame is kept (robot poses already in the map frame).

Without robot poses, :func:`chain_markers` places markers seen together in one frame outward
from the anchors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tagloc.config import check_range
from tagloc.errors import InputError
from tagloc.geometry import invert, matrix_from_rpy, rot_x, rot_z, rpy_from_matrix, transform_from_se2, wrap_angle
from tagloc.markers.camera import CameraModel
from tagloc.markers.database import Marker, MarkerDatabase, marker_rotation, square_corners
from tagloc.markers.pose import solve_ippe

ORIGINS = ("first", "poses")
#: Marker parameters in the order of the covariance rows.
POSE_KEYS = ("x", "y", "z", "roll", "pitch", "yaw")
_FACE_DOWN = rot_x(math.pi)


@dataclass(frozen=True)
class SurveyConfig:
    """Parameters of :func:`survey`.

    Parameters
    ----------
    calibrate_tilt : bool
        Fit the camera's roll and pitch in base_link with the markers.
    huber_px : float
        Pixel residual [px] beyond which the loss grows linearly (robust to bad corners).
    min_sightings : int
        Markers seen in fewer frames are left out of the result.
    edge_margin : float
        Sightings with a corner closer than this to the image border [px] are not used.
    max_tilt_std : float
        The fitted tilt must be known better than this [rad] (standard deviation), else the drive
        cannot tell it (an InputError says so).
    """

    calibrate_tilt: bool = True
    huber_px: float = 1.0
    min_sightings: int = 3
    edge_margin: float = 4.0
    max_tilt_std: float = math.radians(0.05)

    def __post_init__(self):
        check_range("huber_px", self.huber_px, 1e-6)
        check_range("min_sightings", self.min_sightings, 1)
        check_range("edge_margin", self.edge_margin, 0.0)
        check_range("max_tilt_std", self.max_tilt_std, 0.0)


@dataclass(frozen=True)
class Sighting:
    """One marker seen in one frame: the index of the robot pose, the id, corners (4, 2) [px]."""

    frame: int
    marker_id: int
    corners: np.ndarray


@dataclass(frozen=True)
class SurveyedMarker:
    """A surveyed marker: its database entry, 6×6 covariance over :data:`POSE_KEYS` [m, rad],
    the number of sightings, the RMS pixel residual of its corners [px], and whether it was an anchor."""

    marker: Marker
    cov: np.ndarray
    sightings: int
    rms_px: float
    anchor: bool = False


@dataclass(frozen=True)
class SurveyResult:
    """The survey: markers in id order, the camera, and fit statistics.

    Attributes
    ----------
    markers : tuple of SurveyedMarker
    camera_in_base : ndarray (6,)
        Optical frame in base_link, x, y, z [m], roll, pitch, yaw [rad] (tilt fitted or as given).
    tilt_cov : ndarray (2, 2)
        Covariance of the fitted roll and pitch [rad²] (zeros without ``calibrate_tilt``).
    rms_px : float
        RMS pixel residual over all corners used.
    sightings : int
        Sightings used.
    left_out : dict
        Marker id -> number of sightings, for markers seen fewer than ``min_sightings`` times.
    """

    markers: tuple[SurveyedMarker, ...]
    camera_in_base: np.ndarray
    tilt_cov: np.ndarray
    rms_px: float
    sightings: int
    left_out: dict

    def database(self, source: str = "survey") -> MarkerDatabase:
        """The surveyed markers as a :class:`MarkerDatabase`."""
        return MarkerDatabase([s.marker for s in self.markers], source=source)

    def __getitem__(self, marker_id: int) -> SurveyedMarker:
        for s in self.markers:
            if s.marker.id == marker_id:
                return s
        raise InputError(f"marker {marker_id} is not in the survey")


def _marker_rotations(params: np.ndarray) -> np.ndarray:
    """Rotations (J, 3, 3) of markers from their parameters (J, 6)."""
    return np.array([marker_rotation(*p[3:]) for p in params]).reshape(-1, 3, 3)


class _Problem:
    """The least-squares problem over ``[markers (J×6), camera roll, pitch]``."""

    def __init__(self, camera, camera_in_base, base_in_map, sightings, sizes, calibrate_tilt):
        self.camera = camera
        self.cam6 = np.asarray(camera_in_base, float)
        self.calibrate = calibrate_tilt
        self.ids = sorted({s.marker_id for s in sightings})
        index = {m: j for j, m in enumerate(self.ids)}
        self.marker_of = np.array([index[s.marker_id] for s in sightings])
        self.pixels = np.array([s.corners for s in sightings], float)  # (S, 4, 2)
        self.corners = np.array([square_corners(sizes[m]) for m in self.ids])  # (J, 4, 3)
        poses = np.asarray(base_in_map, float)[[s.frame for s in sightings]]
        self.map_in_base = np.array([invert(transform_from_se2(p)) for p in poses])  # (S, 4, 4)
        self.n_markers = len(self.ids)
        self.n_params = 6 * self.n_markers + (2 if calibrate_tilt else 0)

    def camera_matrix(self, x) -> np.ndarray:
        c = self.cam6.copy()
        if self.calibrate:
            c[3:5] = x[6 * self.n_markers :]
        return np.asarray(_xyzrpy(c))

    def project(self, x) -> np.ndarray:
        """Predicted pixels (S, 4, 2); NaN where a corner is behind the camera."""
        params = x[: 6 * self.n_markers].reshape(-1, 6)
        rot = _marker_rotations(params)
        pts = np.einsum("jci,jki->jck", self.corners, rot) + params[:, None, :3]  # (J, 4, 3) in map
        base_in_cam = invert(self.camera_matrix(x))
        world_in_cam = np.einsum("ij,sjk->sik", base_in_cam, self.map_in_base)
        p = pts[self.marker_of]
        p = np.einsum("sik,sck->sci", world_in_cam[:, :3, :3], p) + world_in_cam[:, None, :3, 3]
        z = p[..., 2:3]
        uv = self.camera.project(np.where(z > 1e-3, p, np.nan).reshape(-1, 3)).reshape(-1, 4, 2)
        return uv

    def residuals(self, x) -> np.ndarray:
        r = (self.project(x) - self.pixels).ravel()
        return np.nan_to_num(r, nan=1e3)

    def jacobian(self, x, r0, step=1e-6) -> np.ndarray:
        """Forward-difference Jacobian (R, P) of :meth:`residuals`.

        A sighting depends on one marker only, so one perturbation of the same parameter of every
        marker at once gives six columns per evaluation: 6 + 2 evaluations in all.
        """
        jac = np.zeros((len(r0), self.n_params))
        rows = np.repeat(self.marker_of, 8)
        for c in range(6):
            dx = np.zeros_like(x)
            dx[c : 6 * self.n_markers : 6] = step
            jac[np.arange(len(r0)), 6 * rows + c] = (self.residuals(x + dx) - r0) / step
        for c in range(6 * self.n_markers, self.n_params):
            dx = np.zeros_like(x)
            dx[c] = step
            jac[:, c] = (self.residuals(x + dx) - r0) / step
        return jac


def _huber_weights(r: np.ndarray, k: float) -> np.ndarray:
    """IRLS weights (R,) of the Huber loss per corner: 1 within ``k`` [px] of the corner, ``k/|e|`` beyond."""
    e = np.hypot(r[0::2], r[1::2])
    w = np.where(e <= k, 1.0, k / np.maximum(e, 1e-12))
    return np.repeat(w, 2)


def _huber_cost(r: np.ndarray, k: float) -> float:
    e = np.hypot(r[0::2], r[1::2])
    return float(np.sum(np.where(e <= k, e * e, 2.0 * k * e - k * k)))


def _levenberg_marquardt(problem, x, k, free=None, iterations=100):
    """Minimise the Huber cost of ``problem`` from ``x`` (IRLS with Levenberg-Marquardt damping).

    ``free`` (indices) are the parameters fitted, by default all. Returns the solution, the
    Jacobian (R, F) of the free parameters and the IRLS weights (R,) there.
    """
    free = np.arange(len(x)) if free is None else np.asarray(free)
    lam = 1e-4
    r = problem.residuals(x)
    cost = _huber_cost(r, k)
    for _ in range(iterations):
        w = _huber_weights(r, k)
        jac = problem.jacobian(x, r)[:, free]
        jw = jac * w[:, None]
        h = jac.T @ jw
        g = jw.T @ r
        damp = np.diag(np.maximum(np.diag(h), 1e-12))
        while True:
            try:
                dx = -np.linalg.solve(h + lam * damp, g)
            except np.linalg.LinAlgError:
                dx = None
            if dx is not None and np.all(np.isfinite(dx)):
                step = np.zeros_like(x)
                step[free] = dx
                r_new = problem.residuals(x + step)
                cost_new = _huber_cost(r_new, k)
                if cost_new <= cost:
                    break
            lam *= 10.0
            if lam > 1e12:
                return x, jac, w
        x, r, done = x + step, r_new, cost - cost_new <= 1e-12 * max(cost, 1e-12)
        cost = cost_new
        lam = max(lam / 10.0, 1e-9)
        if done or np.abs(dx).max() < 1e-10:
            break
    w = _huber_weights(r, k)
    return x, problem.jacobian(x, r)[:, free], w


def _xyzrpy(c) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = matrix_from_rpy(*c[3:])
    t[:3, 3] = c[:3]
    return t


def _inside(camera, corners, margin: float) -> bool:
    """True when all corners (4, 2) [px] are finite and at least ``margin`` [px] inside the image."""
    c = np.asarray(corners, float)
    lo, hi = margin - 0.5, np.array([camera.width - 0.5 - margin, camera.height - 0.5 - margin])
    return bool(np.all(np.isfinite(c)) and np.all(c >= lo) and np.all(c <= hi))


def initial_marker_pose(camera, camera_in_base, base_in_map, corners, size) -> np.ndarray | None:
    """One sighting's marker pose ``[x, y, z, roll, pitch, yaw]`` in map by IPPE, or None.

    Of IPPE's two solutions the one whose face looks down is taken.
    """
    try:
        pose = solve_ippe(camera, corners, size)
    except InputError:
        return None
    cam_in_map = transform_from_se2(base_in_map) @ _xyzrpy(np.asarray(camera_in_base, float))
    best = None
    for m_in_cam in (pose.marker_in_camera, pose.alternative):
        m_in_map = cam_in_map @ m_in_cam
        if best is None or m_in_map[2, 2] < best[2, 2]:
            best = m_in_map
    if not np.all(np.isfinite(best)) or best[2, 2] > 0:
        return None
    rpy = rpy_from_matrix(best[:3, :3] @ _FACE_DOWN)
    return np.concatenate([best[:3, 3], rpy])


def _planar_frame(result_params: dict, ids_first: list[int], anchors: dict, origin: str) -> np.ndarray:
    """The planar pose ``[x, y, yaw]`` of the poses' frame in the output frame."""
    if anchors:
        shared = [i for i in anchors if i in result_params]
        if not shared:
            raise InputError(f"none of the anchors {sorted(anchors)} was seen in the run")
        src = np.array([result_params[i][:2] for i in shared])
        dst = np.array([[anchors[i].x, anchors[i].y] for i in shared])
        if len(shared) == 1:
            i = shared[0]
            yaw = float(wrap_angle(anchors[i].yaw - result_params[i][5]))
        else:
            a, b = src - src.mean(axis=0), dst - dst.mean(axis=0)
            yaw = math.atan2(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a * b))
        c, s = math.cos(yaw), math.sin(yaw)
        t = dst.mean(axis=0) - src.mean(axis=0) @ np.array([[c, s], [-s, c]])
        return np.array([t[0], t[1], yaw])
    if origin == "poses":
        return np.zeros(3)
    first = result_params[ids_first[0]]
    c, s = math.cos(first[5]), math.sin(first[5])
    return np.array([-(c * first[0] + s * first[1]), s * first[0] - c * first[1], -first[5]])


def _move(params6: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Marker parameters (6,) moved by the planar ``frame`` ``[x, y, yaw]`` (poses frame in output)."""
    rz = rot_z(frame[2])
    pos = rz @ params6[:3] + [frame[0], frame[1], 0.0]
    rpy = rpy_from_matrix(rz @ matrix_from_rpy(*params6[3:]))
    return np.concatenate([pos, rpy])


_PLANAR = [0, 1, 5]  # x, y, yaw among POSE_KEYS


def _pose_uncertainty(problem: _Problem, jac: np.ndarray, r: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The robot poses' share (6, 6) of every marker's covariance, over (x, y, yaw).

    Each sighting's own marker shift ``δ = −(JₖᵀWJₖ)⁻¹JₖᵀWrₖ`` over (x, y, yaw) is what its robot
    pose error (and pixel noise) moved it by. A marker is passed once or twice (there and back),
    and a SLAM trajectory's error drifts slowly, so its sightings share a pass's error: the spread of
    the shifts about the marker's mean is half the pose error variance when the two passes are
    independent. Twice that spread, pooled over the markers (their mean), is the variance added to
    every marker, undivided (as if a marker's sightings all had one error). Errors common to all
    passes (a distorted trajectory) do not show in the data and are not in it. Checked against the
    truth in the tests and the docs (the squared Mahalanobis error over markers and drives).
    """
    sw = np.sqrt(w)
    covs = []
    for j in range(problem.n_markers):
        rows = np.flatnonzero(problem.marker_of == j)
        if len(rows) < 2:
            continue
        shifts = []
        for k in rows:
            sl = slice(8 * k, 8 * k + 8)
            a = jac[sl][:, 6 * j + np.array(_PLANAR)] * sw[sl, None]
            shifts.append(-np.linalg.lstsq(a, sw[sl] * r[sl], rcond=None)[0])
        covs.append(np.cov(np.array(shifts).T, ddof=1))
    out = np.zeros((6, 6))
    if covs:
        out[np.ix_(_PLANAR, _PLANAR)] = 2.0 * np.mean(covs, axis=0)
    return out


def _output_cov(params: dict, cov: np.ndarray, ids: list, order: list, anchors: dict, origin: str, mid: int):
    """Covariance (6, 6) of marker ``mid`` in the output frame, from the covariance ``cov`` of all
    marker parameters in the poses' frame (rows ``6·ids.index(i)`` ...): the marker's own
    uncertainty and that of the markers that fix the frame (anchors, or the first marker), by a
    numerical Jacobian of :func:`_move` ∘ :func:`_planar_frame`."""
    if anchors:
        deps = [i for i in anchors if i in params]
    else:
        deps = [] if origin == "poses" else [order[0]]
    deps = [mid] + [i for i in deps if i != mid]
    cols = np.concatenate([6 * ids.index(i) + np.arange(6) for i in deps])

    def out(values):
        p = dict(params)
        for n, i in enumerate(deps):
            p[i] = values[6 * n : 6 * n + 6]
        return _move(p[mid], _planar_frame(p, order, anchors, origin))

    base_vals = np.concatenate([params[i] for i in deps])
    base = out(base_vals)
    jac = np.empty((6, len(base_vals)))
    for c in range(len(base_vals)):
        d = np.zeros_like(base_vals)
        d[c] = 1e-7
        diff = out(base_vals + d) - base
        diff[3:] = wrap_angle(diff[3:])
        jac[:, c] = diff / 1e-7
    return jac @ cov[np.ix_(cols, cols)] @ jac.T


def survey(
    camera: CameraModel,
    camera_in_base,
    base_in_map,
    sightings,
    sizes: dict,
    dictionary: str,
    config: SurveyConfig = SurveyConfig(),
    anchors: dict | None = None,
    origin: str = "first",
    pose_covariances: dict | None = None,
) -> SurveyResult:
    """Survey the markers of a drive (module docstring).

    Parameters
    ----------
    camera : CameraModel
    camera_in_base : array_like (6,)
        Optical frame in base_link as configured: x, y, z [m], roll, pitch, yaw [rad]. Its roll
        and pitch are the starting point of the tilt fit.
    base_in_map : array_like (F, 3)
        Robot pose of each frame, base_link in the poses' frame: x, y [m], yaw [rad].
    sightings : iterable of Sighting
        ``frame`` indexes ``base_in_map``; in time order (the first one gives ``origin="first"``).
    sizes : dict
        Marker id -> side of its black square [m]; an id not in it is an InputError.
    dictionary : str
        Marker family written into the result.
    config : SurveyConfig
    anchors : dict, optional
        Marker id -> Marker with the given pose; fixes the frame (module docstring).
    origin : str
        ``first`` or ``poses``, used without anchors.
    pose_covariances : dict, optional
        Marker id -> (3, 3) covariance over (x, y, yaw) [m², rad²] of the robot poses' share, known
        from elsewhere: the marginals of a SLAM graph that held the markers. Used instead of the
        estimate from the sightings' spread (:func:`_pose_uncertainty`), which sees no error the graph
        made common to every pass.

    Returns
    -------
    SurveyResult
    """
    if origin not in ORIGINS:
        raise InputError(f"origin={origin!r} is not one of {', '.join(ORIGINS)}")
    anchors = dict(anchors or {})
    base_in_map = np.asarray(base_in_map, float).reshape(-1, 3)
    if not np.all(np.isfinite(base_in_map)):
        raise InputError("robot poses must be finite")
    cam6 = np.asarray(camera_in_base, float).reshape(6)
    kept, order = [], []
    for s in sightings:
        if s.marker_id not in sizes:
            raise InputError(f"marker {s.marker_id}: no size known (give a database or --size)")
        if not 0 <= s.frame < len(base_in_map):
            raise InputError(f"sighting of marker {s.marker_id}: frame {s.frame} has no robot pose")
        c = np.asarray(s.corners, float).reshape(4, 2)
        if _inside(camera, c, config.edge_margin):
            kept.append(Sighting(int(s.frame), int(s.marker_id), c))
            if s.marker_id not in order:
                order.append(s.marker_id)
    counts = {i: sum(1 for s in kept if s.marker_id == i) for i in order}
    left_out = {i: n for i, n in counts.items() if n < config.min_sightings}
    kept = [s for s in kept if s.marker_id not in left_out]
    order = [i for i in order if i not in left_out]
    if not kept:
        raise InputError("no marker was seen often enough to survey (no usable sightings)")

    problem = _Problem(camera, cam6, base_in_map, kept, sizes, config.calibrate_tilt)
    x0 = np.zeros(problem.n_params)
    for j, mid in enumerate(problem.ids):
        guesses = [
            g
            for s in kept
            if s.marker_id == mid
            and (g := initial_marker_pose(camera, cam6, base_in_map[s.frame], s.corners, sizes[mid])) is not None
        ]
        if not guesses:
            raise InputError(f"marker {mid}: no sighting gives a pose (is the camera looking up?)")
        g = np.array(guesses)
        yaw = math.atan2(np.sin(g[:, 5]).mean(), np.cos(g[:, 5]).mean())
        x0[6 * j : 6 * j + 6] = [*np.median(g[:, :3], axis=0), 0.0, 0.0, yaw]
    if config.calibrate_tilt:
        x0[6 * problem.n_markers :] = cam6[3:5]
    x, jac, w = _levenberg_marquardt(problem, x0, config.huber_px)
    r = problem.residuals(x)
    dof = max(len(r) - problem.n_params, 1)
    s2 = float(np.sum(w * r * r)) / dof
    cov = s2 * np.linalg.pinv(jac.T @ (jac * w[:, None]))
    raw = problem.project(x) - problem.pixels
    rms = float(np.sqrt(np.nanmean(np.sum(raw**2, axis=-1))))

    if not np.all(np.isfinite(cov)) or not np.all(np.isfinite(x)):
        raise InputError("the survey did not converge (are the robot poses in the frame of the drive?)")
    if config.calibrate_tilt:
        tilt_std = np.sqrt(np.diag(cov)[6 * problem.n_markers :])
        if np.any(tilt_std > config.max_tilt_std):
            raise InputError(
                f"the camera tilt is not observable from this drive (std {np.degrees(tilt_std.max()):.2f} deg): "
                "markers must be seen from several headings (drive there and back), or keep the tilt fixed (--no-tilt)"
            )
    params = {mid: x[6 * j : 6 * j + 6] for j, mid in enumerate(problem.ids)}
    frame = _planar_frame(params, order, anchors, origin)
    total = cov.copy()
    pose_cov = _pose_uncertainty(problem, jac, r, w)
    for j, mid in enumerate(problem.ids):
        share = pose_cov
        if pose_covariances is not None and mid in pose_covariances:
            share = np.zeros((6, 6))
            share[np.ix_(_PLANAR, _PLANAR)] = pose_covariances[mid]
        total[6 * j : 6 * j + 6, 6 * j : 6 * j + 6] += share
    out = []
    for j, mid in enumerate(problem.ids):
        sel = problem.marker_of == j
        p = _move(params[mid], frame)
        c = _output_cov(params, total, problem.ids, order, anchors, origin, mid)
        anchor = anchors.get(mid)
        if anchor is not None:
            p = np.array([getattr(anchor, k) for k in POSE_KEYS], float)
        marker = Marker(int(mid), *(float(v) for v in p), size=float(sizes[mid]), dictionary=dictionary)
        rms_j = float(np.sqrt(np.nanmean(np.sum(raw[sel] ** 2, axis=-1))))
        out.append(SurveyedMarker(marker, c, int(sel.sum()), rms_j, anchor is not None))
    cam_fit = cam6.copy()
    if config.calibrate_tilt:
        cam_fit[3:5] = x[6 * problem.n_markers :]
    tilt_cov = cov[6 * problem.n_markers :, 6 * problem.n_markers :] if config.calibrate_tilt else np.zeros((2, 2))
    return SurveyResult(tuple(out), cam_fit, tilt_cov, rms, len(kept), left_out)


def estimate_tilt(
    camera: CameraModel,
    camera_in_base,
    base_in_map,
    sightings,
    markers: MarkerDatabase,
    config: SurveyConfig = SurveyConfig(),
) -> tuple[np.ndarray, np.ndarray, float]:
    """The camera's roll and pitch from sightings of markers whose poses are known.

    The markers stay at their database poses; only the tilt is fitted, on the same pixel residuals
    as :func:`survey`. The robot poses (for instance a localizer's estimates, independent of the
    camera through the LiDAR) must come from several headings under the markers.

    Parameters
    ----------
    camera : CameraModel
    camera_in_base : array_like (6,)
        Configured optical frame in base_link [m, rad]; its roll and pitch are the start.
    base_in_map : array_like (F, 3)
        Robot pose of each frame [m, m, rad].
    sightings : iterable of Sighting
        Sightings of markers not in ``markers`` are ignored.
    markers : MarkerDatabase
    config : SurveyConfig
        ``huber_px``, ``edge_margin`` and ``max_tilt_std`` apply.

    Returns
    -------
    camera_in_base : ndarray (6,)
        With the fitted roll and pitch.
    tilt_cov : ndarray (2, 2)
        Their covariance [rad²].
    rms_px : float
        RMS corner residual [px].
    """
    base_in_map = np.asarray(base_in_map, float).reshape(-1, 3)
    cam6 = np.asarray(camera_in_base, float).reshape(6)
    kept = [
        s
        for s in sightings
        if s.marker_id in markers and 0 <= s.frame < len(base_in_map) and _inside(camera, s.corners, config.edge_margin)
    ]
    if not kept:
        raise InputError("no sighting of a known marker to estimate the camera tilt from")
    sizes = {i: markers[i].size for i in {s.marker_id for s in kept}}
    problem = _Problem(camera, cam6, base_in_map, kept, sizes, calibrate_tilt=True)
    x0 = np.concatenate([[getattr(markers[i], k) for k in POSE_KEYS] for i in problem.ids] + [cam6[3:5]])
    free = np.arange(6 * problem.n_markers, problem.n_params)
    x, jac, w = _levenberg_marquardt(problem, x0, config.huber_px, free)
    r = problem.residuals(x)
    s2 = float(np.sum(w * r * r)) / max(len(r) - 2, 1)
    cov = s2 * np.linalg.pinv(jac.T @ (jac * w[:, None]))
    if np.any(np.sqrt(np.diag(cov)) > config.max_tilt_std):
        raise InputError(
            f"the camera tilt is not observable from these sightings (std {np.degrees(np.sqrt(cov.max())):.2f} deg)"
        )
    raw = problem.project(x) - problem.pixels
    out = cam6.copy()
    out[3:5] = x[free]
    return out, cov, float(np.sqrt(np.nanmean(np.sum(raw**2, axis=-1))))


def _mean_transform(ts) -> np.ndarray:
    """Mean (4, 4) of rigid transforms (K, 4, 4): mean translation, rotation projected back onto SO(3)."""
    ts = np.asarray(ts, float)
    u, _, vt = np.linalg.svd(ts[:, :3, :3].mean(axis=0))
    r = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    out = np.eye(4)
    out[:3, :3] = r
    out[:3, 3] = ts[:, :3, 3].mean(axis=0)
    return out


def _pose_params(t) -> np.ndarray:
    """Database parameters ``x, y, z, roll, pitch, yaw`` (6,) of a marker frame (4, 4) in map."""
    return np.concatenate([t[:3, 3], rpy_from_matrix(t[:3, :3] @ _FACE_DOWN)])


def chain_markers(camera: CameraModel, sightings, sizes: dict, dictionary: str, anchors: dict) -> SurveyResult:
    """Markers from detections alone, without robot poses: chained outward from the anchors.

    Every frame that sees two markers gives the pose of one in the other (IPPE, the solution with
    the lower reprojection error). Starting from the anchors, a marker seen together with a placed
    one is placed by the mean of those relative poses, breadth first, as Ubiquity's fiducial_slam
    grows its map. Markers never seen together with a placed one are left out. The covariance is
    the scatter of the per-frame estimates over their number, plus the covariance of the marker
    it was placed from. The camera mount plays no part: ``camera_in_base`` and ``tilt_cov`` of the
    result are NaN.
    """
    from collections import defaultdict

    if not anchors:
        raise InputError("chaining markers without robot poses needs at least one anchor")
    in_camera: dict = defaultdict(dict)
    errors = []
    for s in sightings:
        if s.marker_id not in sizes:
            raise InputError(f"marker {s.marker_id}: no size known (give a database or --size)")
        try:
            pose = solve_ippe(camera, s.corners, sizes[s.marker_id])
        except InputError:
            continue
        if np.all(np.isfinite(pose.marker_in_camera)):
            in_camera[s.frame][s.marker_id] = pose.marker_in_camera
            errors.append(pose.error)
    links: dict = defaultdict(list)
    counts: dict = defaultdict(int)
    for seen in in_camera.values():
        for a, ta in seen.items():
            counts[a] += 1
            for b, tb in seen.items():
                if a != b:
                    links[(a, b)].append(invert(ta) @ tb)
    placed = {i: (m.marker_in_map(), np.zeros((6, 6))) for i, m in anchors.items()}
    frontier = list(placed)
    while frontier:
        a = frontier.pop(0)
        ta, cov_a = placed[a]
        for (p, b), rel in sorted(links.items()):
            if p != a or b in placed:
                continue
            ests = np.array([_pose_params(ta @ r) for r in rel])
            mean = _pose_params(ta @ _mean_transform(rel))
            d = ests - mean
            d[:, 3:] = wrap_angle(d[:, 3:])
            scatter = d.T @ d / max(len(d) - 1, 1) / len(d) if len(d) > 1 else np.diag([1e-4] * 3 + [1e-3] * 3)
            placed[b] = (ta @ _mean_transform(rel), scatter + cov_a)
            frontier.append(b)
    out = []
    for i in sorted(placed):
        if i not in counts:
            continue
        t, cov = placed[i]
        p = _pose_params(t) if i not in anchors else np.array([getattr(anchors[i], k) for k in POSE_KEYS])
        marker = Marker(int(i), *(float(v) for v in p), size=float(sizes[i]), dictionary=dictionary)
        out.append(SurveyedMarker(marker, cov, int(counts.get(i, 0)), float("nan"), i in anchors))
    left_out = {i: n for i, n in counts.items() if i not in placed}
    rms = float(np.sqrt(np.mean(np.square(errors)))) if errors else float("nan")
    return SurveyResult(tuple(out), np.full(6, np.nan), np.full((2, 2), np.nan), rms, len(errors), left_out)
