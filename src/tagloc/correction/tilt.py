"""Online estimate of the camera's roll and pitch from marker fixes and wheel odometry.

A camera tilt τ = (roll, pitch) that the configured extrinsic ``c`` does not have moves every
marker fix by a small pose ``δ = B (τ − c)`` in the robot's own frame (for a ceiling at h above
the camera, about ``h·tan`` of the tilt error). From one fix that cannot be told from the robot
standing elsewhere, and a localizer that uses the fixes follows them (the trajectory takes the
bias). Wheel odometry does not: over a few metres it is accurate, and it knows nothing of the
camera. Between fixes the odometry says how the robot moved, the fixes say the same plus the
difference of their biases, and once the heading has changed the bias turns with the robot while
the odometry does not (docs/localizer.md, "Camera tilt").

A *segment* is a run of fixes within ``window`` metres of odometry. With ``F_k`` the fix k of
the segment (base_link in map), ``U_k`` the odometry from fix 0 to fix k, and the unknown true
pose of fix 0 written ``F_0 ∘ ξ``, to first order (SE(2), ``⊖`` the pose of b in a)::

    e_k = (F_0 ∘ U_k) ⊖ F_k = Ad(U_k⁻¹) ξ + B_k (τ − c_k) + n_k          (3,) per fix

``Ad(U⁻¹) = [[R(−φ), J R(−φ) t], [0 0 1]]`` for ``U = (t, φ)``, ``J`` the 90° rotation; ``B_k``
(3×2) is the fix's sensitivity to the tilt in its own frame, by finite differences of the
localizer's own solver; ``c_k`` the tilt that fix was solved with; ``n_k`` the fix's noise
(its covariance without the unmodelled-tilt share) and the odometry's (``odom_error`` of the path
and of the turn). Wheel odometry's own calibration errors (a wheel radius, the track: a
0.2 % track error turns a 90° turn by 0.18°, which after 1.5 m is 5 mm, a tenth of a degree of
tilt) are two more unknowns common to all segments, ``κ_s`` and ``κ_t``, the relative errors of
the path length and of the turn, entering as ``−E_k κ`` with ``E_k`` the change of ``e_k`` when
the odometry steps are rescaled. The segment's ξ is eliminated (Schur complement) and its
information on (τ, κ) is added to the estimate: least squares over all segments. The covariance
is scaled by the residual variance per degree of freedom, or by the scatter of the segments' own
fits about the estimate when that is larger (errors that last over a pass, such as a detection
bias along it, leave the residuals within a segment small). A segment counts only when its heading turns by
``min_heading_change``: on a straight pass ``B_k`` is nearly constant and ξ takes it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from tagloc.config import check_range
from tagloc.geometry import compose, relative, wrap_angle

#: Unknowns common to all segments: roll, pitch [rad], and the odometry's relative scale and turn errors.
N_GLOBAL = 4
#: Step of the odometry scale and turn errors by which their effect is differenced.
ODOM_PROBE = 1e-3
#: The scatter between segments is taken over the last this many (each costs a 2×2 solve per estimate).
SCATTER_SEGMENTS = 1000
#: A segment closes at this many fixes even short of ``window`` metres: a robot parked under a marker
#: would otherwise grow it without bound (10 minutes at 10 Hz; a drive fills ``window`` long before).
MAX_SEGMENT_FIXES = 6000
#: Segments before the estimate may be flagged or applied (their scatter enters the covariance from 3).
MIN_SEGMENTS = 3
#: χ²₂ at 99.9 %: a departure from the configured tilt this significant (and over the threshold) is flagged.
FLAG_CHI2 = 13.82


@dataclass(frozen=True)
class TiltConfig:
    """The ``tilt_estimation`` section of the localizer config (module docstring).

    Parameters
    ----------
    enabled : bool
        Estimate the tilt online.
    window : float
        Odometry path length [m] of one segment.
    min_heading_change : float
        Heading change [rad] a segment must span to count.
    odom_error : float
        Relative error of wheel odometry, per metre of path and per radian turned.
    max_accel : float
        Skip frames taken while base_link accelerates more than this [m/s²] (forward and
        centripetal, from odometry): the body tilts on its suspension then.
    flag_threshold : float
        Flag when the estimate departs from the configured roll and pitch by more than this [rad],
        significantly (χ²₂ 99.9 %), with its standard deviations below a third of it and at least
        :data:`MIN_SEGMENTS` segments.
    apply : bool
        Solve the fixes with the estimated roll and pitch once both standard deviations are
        below ``apply_std`` (and :data:`MIN_SEGMENTS` segments count).
    apply_std : float
        [rad]; see ``apply``.
    """

    enabled: bool = False
    window: float = 3.0
    min_heading_change: float = math.radians(30.0)
    odom_error: float = 0.01
    max_accel: float = 0.05
    flag_threshold: float = math.radians(0.3)
    apply: bool = False
    apply_std: float = math.radians(0.03)

    def __post_init__(self):
        check_range("window", self.window, 1e-3)
        check_range("min_heading_change", self.min_heading_change, 0.0, math.pi)
        check_range("odom_error", self.odom_error, 1e-6)
        check_range("max_accel", self.max_accel, 0.0)
        check_range("flag_threshold", self.flag_threshold, 0.0)
        check_range("apply_std", self.apply_std, 0.0)


def _integrate(steps, scale: float, turn: float) -> np.ndarray:
    """Poses (K + 1, 3) from the origin along odometry steps (K, 3), their lengths scaled by
    ``1 + scale`` and their turns by ``1 + turn``."""
    out = [np.zeros(3)]
    for step in steps:
        out.append(compose(out[-1], step * [1.0 + scale, 1.0 + scale, 1.0 + turn]))
    return np.array(out)


def adjoint_inverse(u) -> np.ndarray:
    """``Ad(U⁻¹)`` (3, 3): a perturbation ξ of a pose carried through the motion U (3,) to its end frame."""
    t, phi = np.asarray(u[:2], float), float(u[2])
    c, s = math.cos(phi), math.sin(phi)
    rt = np.array([[c, s], [-s, c]])
    out = np.eye(3)
    out[:2, :2] = rt
    out[:2, 2] = np.array([[0.0, -1.0], [1.0, 0.0]]) @ rt @ t
    return out


class TiltEstimator:
    """Least-squares roll and pitch of the camera from segments of fixes tied by odometry.

    Parameters
    ----------
    config : TiltConfig
    configured : array_like (2,)
        The configured roll and pitch [rad] (what the flag compares with; the fixes' first ``c``).
    """

    def __init__(self, config: TiltConfig, configured):
        self.config = config
        self.configured = np.asarray(configured, float).reshape(2)
        self._info = np.zeros((N_GLOBAL, N_GLOBAL))  # over roll, pitch, odometry scale and turn errors
        self._vec = np.zeros(N_GLOBAL)
        self._rss = 0.0
        self._dof = 0
        self._parts: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=SCATTER_SEGMENTS)  # segments' (Λₛ, ηₛ)
        self._estimate: tuple | None = None
        self.segments = 0
        self.fixes = 0
        self._segment: list[tuple] = []
        self._path = 0.0
        self._turn = 0.0

    def add(self, base_in_odom, fix, cov, sensitivity, solved_with) -> None:
        """One fix.

        Parameters
        ----------
        base_in_odom : array_like (3,)
            Odometry at the fix's instant [m, m, rad].
        fix : array_like (3,)
            base_link in map from the markers [m, m, rad].
        cov : array_like (3, 3)
            The fix's noise covariance in map [m², rad²] (without the unmodelled-tilt share).
        sensitivity : array_like (3, 2)
            Change of the fix in map per radian of true-minus-configured roll and pitch.
        solved_with : array_like (2,)
            Roll and pitch [rad] the fix was solved with.
        """
        odom = np.asarray(base_in_odom, float)
        if self._segment:
            last = self._segment[-1][0]
            self._path += float(np.hypot(*(odom[:2] - last[:2])))
            self._turn += abs(float(wrap_angle(odom[2] - last[2])))
            if self._path > self.config.window or len(self._segment) >= MAX_SEGMENT_FIXES:
                self.close_segment()
        c, s = math.cos(fix[2]), math.sin(fix[2])
        rot = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # map -> the fix's own frame
        body_cov = rot @ np.asarray(cov, float) @ rot.T
        q = self.config.odom_error
        body_cov = body_cov + np.diag([(q * self._path) ** 2, (q * self._path) ** 2, (q * self._turn) ** 2])
        self._segment.append((odom, np.asarray(fix, float), body_cov, rot @ np.asarray(sensitivity, float),
                              np.asarray(solved_with, float)))

    def close_segment(self) -> bool:
        """End the current segment (also on a gap in the odometry); True when it counted."""
        seg, self._segment = self._segment, []
        self._path = self._turn = 0.0
        if len(seg) < 2:
            return False
        odom0, fix0 = seg[0][0], seg[0][1]
        turns = [abs(float(wrap_angle(o[2] - odom0[2]))) for o, *_ in seg]
        if max(turns) < self.config.min_heading_change:
            return False
        odoms = np.array([o for o, *_ in seg])
        steps = relative(odoms[:-1], odoms[1:])
        motion = _integrate(steps, 0.0, 0.0)
        probes = (_integrate(steps, ODOM_PROBE, 0.0), _integrate(steps, 0.0, ODOM_PROBE))
        n = 3 + N_GLOBAL
        normal = np.zeros((n, n))
        rhs = np.zeros(n)
        yy = 0.0
        for k, (_, fix, cov, sens, used) in enumerate(seg):
            u = motion[k]
            e = relative(compose(fix0, u), fix)
            # The odometry's scale and turn errors: e with the corrected motion is the model's.
            odom_errors = [(relative(compose(fix0, g[k]), fix) - e) / ODOM_PROBE for g in probes]
            y = e + sens @ used
            a = np.hstack([adjoint_inverse(u), sens, -np.column_stack(odom_errors)])
            w = np.linalg.inv(cov)
            normal += a.T @ w @ a
            rhs += a.T @ w @ y
            yy += float(y @ w @ y)
        nxx, nxt, ntt = normal[:3, :3], normal[:3, 3:], normal[3:, 3:]
        try:
            gain = np.linalg.solve(nxx, np.hstack([nxt, rhs[:3, None]]))
        except np.linalg.LinAlgError:
            return False
        info = ntt - nxt.T @ gain[:, :-1]
        vec = rhs[3:] - nxt.T @ gain[:, -1]
        self._info += info
        self._vec += vec
        self._parts.append((info, vec))
        self._estimate = None
        self._rss += yy - float(rhs[:3] @ gain[:, -1])
        self._dof += 3 * len(seg) - 3
        self.segments += 1
        self.fixes += len(seg)
        return True

    def state(self) -> dict:
        """What the closed segments taught, as plain lists (for a state file); the open segment is left out."""
        return {"info": self._info.tolist(), "vec": self._vec.tolist(), "rss": self._rss, "dof": self._dof,
                "segments": self.segments, "fixes": self.fixes,
                "parts": [[info.tolist(), vec.tolist()] for info, vec in self._parts]}

    def restore(self, state: dict) -> None:
        """Take back a :meth:`state`; ValueError (and nothing changed) when it is malformed."""
        info = np.asarray(state["info"], float)
        vec = np.asarray(state["vec"], float)
        parts = [(np.asarray(i, float), np.asarray(v, float)) for i, v in state["parts"]]
        rss, dof, segments, fixes = float(state["rss"]), int(state["dof"]), int(state["segments"]), int(state["fixes"])
        shapes_ok = info.shape == (N_GLOBAL, N_GLOBAL) and vec.shape == (N_GLOBAL,) and all(
            i.shape == info.shape and v.shape == vec.shape for i, v in parts)
        if not shapes_ok or not all(np.isfinite(a).all() for a in (info, vec, *(x for p in parts for x in p))):
            raise ValueError("tilt state: the sums must be finite 4x4 and 4-vectors")
        if not math.isfinite(rss) or min(dof, segments, fixes) < 0:
            raise ValueError("tilt state: rss, dof, segments and fixes must be finite and non-negative")
        self._info, self._vec, self._rss, self._dof = info, vec, rss, dof
        self._parts = deque(parts, maxlen=SCATTER_SEGMENTS)
        self.segments, self.fixes = segments, fixes
        self._segment, self._path, self._turn = [], 0.0, 0.0
        self._estimate = None

    def estimate(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Roll and pitch (2,) [rad] and their covariance (2, 2); None until the segments determine them."""
        if self._estimate is None and self.segments:
            self._estimate = self._solve()
        return self._estimate

    def _solve(self) -> tuple[np.ndarray, np.ndarray] | None:
        if np.linalg.eigvalsh(self._info).min() <= 1e-9 * max(np.trace(self._info), 1e-300):
            return None
        cov = np.linalg.inv(self._info)
        x = cov @ self._vec
        dof = self._dof - N_GLOBAL
        s2 = (self._rss - float(x @ self._vec)) / dof if dof > 0 else 1.0
        if len(self._parts) > 2:
            # Errors that last over a pass (a detection bias along it) leave the residuals within a
            # segment small; they show as the scatter of each segment's tilt (odometry errors at
            # the estimate's) about the estimate.
            chi2 = 0.0
            for info, vec in self._parts:
                ntt = info[:2, :2]
                try:
                    d = np.linalg.solve(ntt, vec[:2] - info[:2, 2:] @ x[2:]) - x[:2]
                except np.linalg.LinAlgError:
                    continue
                chi2 += float(d @ ntt @ d)
            s2 = max(s2, chi2 / (2 * len(self._parts) - 2))  # (the last SCATTER_SEGMENTS)
        return x[:2], max(s2, 0.0) * cov[:2, :2]

    def flagged(self) -> bool:
        """True when the estimate departs from the configured tilt by over ``flag_threshold``, significantly.

        Only once :data:`MIN_SEGMENTS` segments count (so that their scatter is in the covariance)
        and the standard deviations are below a third of the threshold.
        """
        est = self.estimate()
        if est is None or self.segments < MIN_SEGMENTS:
            return False
        tau, cov = est
        if np.sqrt(np.diag(cov)).max() > self.config.flag_threshold / 3.0:
            return False
        d = tau - self.configured
        try:
            significant = float(d @ np.linalg.solve(cov, d)) > FLAG_CHI2
        except np.linalg.LinAlgError:
            significant = True
        return bool(np.hypot(*d) > self.config.flag_threshold and significant)

    def to_apply(self) -> np.ndarray | None:
        """The roll and pitch (2,) [rad] to solve fixes with (``apply`` and precise enough), else None."""
        est = self.estimate()
        if not self.config.apply or est is None or self.segments < MIN_SEGMENTS:
            return None
        tau, cov = est
        return tau if np.sqrt(np.diag(cov)).max() <= self.config.apply_std else None

    def status(self, applied) -> dict:
        """The estimate as a plain dict (radians): roll, pitch, their std, counts, flagged, applied."""
        est = self.estimate()
        tau, std = (None, None) if est is None else (est[0], np.sqrt(np.diag(est[1])))
        return {
            "roll": None if tau is None else float(tau[0]),
            "pitch": None if tau is None else float(tau[1]),
            "std_roll": None if std is None else float(std[0]),
            "std_pitch": None if std is None else float(std[1]),
            "configured_roll": float(self.configured[0]),
            "configured_pitch": float(self.configured[1]),
            "segments": self.segments,
            "fixes": self.fixes,
            "flagged": self.flagged(),
            "applied": None if applied is None else [float(v) for v in applied],
        }
