"""The online localizer: AMCL on a LiDAR map, corrected by ceiling-marker fixes, behind one event API.

A ROS node, a recording replay and the simulator runner all drive the same object::

    loc = Localizer(LocalizerConfig.from_yaml(path), grid, LaserSpec(angles, 0.06, 10.0), markers=db,
                    camera=camera, camera_in_base=(0, 0, 0.3, 0, 0, 0), rng=np.random.default_rng(0))
    loc.on_odom(t, base_in_odom)      # 50 Hz
    loc.on_scan(t, ranges)            # ROS amcl's laserReceived: gated by update_min_d / update_min_a
    loc.on_image(t, image)            # detect, solve, gate, screen, correct
    # or, detecting on another thread: loc.on_detections(t, loc.detect(image))
    base_in_map = compose(loc.odom_in_map(), base_in_odom)

Timing (what ``experiments/runner.py`` used to handle by hand):

- Odometry arrives through :meth:`Localizer.on_odom` and is kept for ``odom_history`` seconds. A
  scan or frame is placed on it by interpolation at its stamp; one up to ``odom_tolerance`` newer
  than the latest odometry is extrapolated at the last velocity. Older than the history, or newer
  than the tolerance: the event is dropped and counted (``status().drops``). A scan may also bring
  its own odometry (``base_in_odom=``), as CARMEN logs and the simulator do.
- Stamps going backwards (odometry, scans, frames, each against its own stream) are dropped and
  counted, never used.
- Odometry more than ``odom_history`` older than the last means the clock was reset (a bag
  replayed from the start, a restarted simulator; tf2 clears its buffer on such a jump): the
  odometry history and the scan and frame order start anew, the particles and their odometry
  reference are kept, and ``status().drops["clock_reset"]`` counts it (nothing is dropped).
- A malformed call (NaN or inf, a wrong size, not numbers, a bad covariance, map or state file)
  raises tagloc's own error, changes nothing, and is counted as ``<stream>_invalid`` in
  ``status().drops`` (``odom``, ``scan``, ``frame``, ``pose``, ``map``, ``state``).
- The particles stand at one odometry instant, that of the last weighed scan (ROS
  ``pf_odom_pose_``). A marker fix taken at another instant is carried to that instant along
  the odometry before it is compared with or applied to the particles, so a camera frame never
  moves the particles or the update gate. (The earlier runner advanced the filter by the motion
  model on every frame with a fix: at 10 Hz the LiDAR then almost never passed the gate.)
- After a reset (``set_pose``, a ``reset`` correction) the particles are anchored at the
  odometry of the pose's instant and the next scan is always weighed, as after ``/initialpose``
  in ROS.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from collections import Counter, deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from tagloc.atomic import write_text_atomic
from tagloc.config import config_from_mapping
from tagloc.correction.consistency import ConsistencyConfig
from tagloc.correction.policies import PolicyConfig
from tagloc.correction.tilt import TiltConfig, TiltEstimator
from tagloc.correction.triggers import CorrectorConfig, MarkerCorrector
from tagloc.errors import ConfigError, FormatError, InputError, TaglocError
from tagloc.filters.amcl import Amcl, AmclConfig, Estimate
from tagloc.geometry import compose, inverse, relative, transform_from_xyzrpy, wrap_angle, xyzrpy_from_transform
from tagloc.maps import OccupancyGrid
from tagloc.markers.detection import Detection, DetectorConfig, MarkerDetector
from tagloc.markers.localize import MarkerFix, MarkerLocalizer, MarkerLocalizerConfig, MarkerObservation
from tagloc.yamlio import finite_number, key_names, read_yaml

#: What a frame's fix came to (:attr:`FixOutcome.fate`).
FATES = ("applied", "not_triggered", "gated", "held", "skipped", "dropped")
#: Format tag of :meth:`Localizer.save_state` files.
STATE_FORMAT = "tagloc-localizer-state"
#: Largest |x|, |y| [m] of a pose or odometry, and standard deviation [m, rad] of a covariance,
#: handed in. Beyond about 1e150 the particle covariance overflows to inf, and far before that
#: float spacing makes a particle cloud meaningless; no map is a million kilometres wide.
MAX_COORD = 1e9
#: Step [rad] of the roll and pitch by which a fix's sensitivity to the camera tilt is differenced.
TILT_PROBE = 1e-3
#: A marker fix farther than this [m] outside the map's rectangle is rejected (``off_map``).
OFF_MAP_MARGIN = 1.0
#: The particles are stale when the odometry since their instant exceeds this many update gates
#: (``update_min_d``, ``update_min_a``): no scan has been weighed for that long (a LiDAR dropout,
#: rejected scans), so a disagreement with a marker says nothing about the marker, and the
#: consistency screen is skipped. A running filter is never more than one gate and a scan behind.
STALE_UPDATES = 2.0


@dataclass(frozen=True)
class LaserSpec:
    """The LiDAR as the filter needs it.

    Parameters
    ----------
    angles : ndarray, shape (B,)
        Bearing [rad] of each range, in the laser frame.
    range_min, range_max : float
        ``LaserScan.range_min`` / ``range_max`` [m].
    laser_in_base : tuple of 3 float
        Laser in base_link: x [m], y [m], yaw [rad].
    """

    angles: np.ndarray
    range_min: float
    range_max: float
    laser_in_base: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        a = np.asarray(self.angles, float).ravel()
        if a.size < 2 or not np.isfinite(a).all():
            raise ConfigError(f"laser angles must be at least 2 finite values, got {a.size}")
        if not (math.isfinite(self.range_max) and 0 <= self.range_min < self.range_max):
            raise ConfigError(f"laser ranges must satisfy 0 <= range_min < range_max, got {self.range_min}, "
                              f"{self.range_max}")
        object.__setattr__(self, "angles", a)
        object.__setattr__(self, "laser_in_base", tuple(float(v) for v in self.laser_in_base))


@dataclass(frozen=True)
class LocalizerConfig:
    """Every parameter of the online localizer.

    In YAML the ROS amcl parameters stand at the top level with their ROS names (an amcl
    ``params.yaml`` is a valid file), beside ``odom_tolerance`` and ``odom_history`` and the
    sections ``markers`` (:class:`~tagloc.markers.localize.MarkerLocalizerConfig`), ``detector``
    (:class:`~tagloc.markers.detection.DetectorConfig`) and ``corrector``
    (:class:`~tagloc.correction.triggers.CorrectorConfig`, with its own ``policy`` and
    ``consistency`` sections) and ``tilt_estimation`` (:class:`~tagloc.correction.tilt.TiltConfig`,
    the online camera-tilt estimate). An unknown key is an error. ``tagloc dump-config`` writes the
    defaults.

    Parameters
    ----------
    amcl, markers, detector, corrector, tilt_estimation
        The components' configs.
    odom_tolerance : float
        How far [s] a scan or frame may be newer than the latest odometry (extrapolated).
    odom_history : float
        How long [s] odometry is kept for placing late frames.
    """

    amcl: AmclConfig = field(default_factory=AmclConfig)
    markers: MarkerLocalizerConfig = field(default_factory=MarkerLocalizerConfig)
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    corrector: CorrectorConfig = field(default_factory=CorrectorConfig)
    tilt_estimation: TiltConfig = field(default_factory=TiltConfig)
    odom_tolerance: float = 0.1
    odom_history: float = 2.0

    def __post_init__(self):
        for name in ("odom_tolerance", "odom_history"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not finite_number(value) or value < 0:
                raise ConfigError(f"{name}={value!r} must be a finite number >= 0")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], source: str = "localizer config") -> LocalizerConfig:
        """Build from a mapping laid out as the YAML file (class docstring)."""
        if not isinstance(values, Mapping):
            raise ConfigError(f"{source}: expected a mapping of parameters, got {type(values).__name__}")
        sections = {"markers": MarkerLocalizerConfig, "detector": DetectorConfig, "tilt_estimation": TiltConfig}
        amcl_keys = {f.name for f in dataclasses.fields(AmclConfig)}
        top = {f.name for f in dataclasses.fields(cls)} - {"amcl", *sections, "corrector"}
        unknown = set(values) - amcl_keys - top - set(sections) - {"corrector"}
        if unknown:
            raise ConfigError(f"{source}: unknown parameter(s) {key_names(unknown)}")
        kwargs: dict[str, Any] = {
            "amcl": config_from_mapping(AmclConfig, {k: v for k, v in values.items() if k in amcl_keys}, source)
        }
        for name, kind in sections.items():
            kwargs[name] = config_from_mapping(kind, values.get(name) or {}, f"{source}: {name}")
        kwargs["corrector"] = _corrector_from_mapping(values.get("corrector") or {}, f"{source}: corrector")
        for name in top:
            if name in values:
                value = values[name]
                if not isinstance(value, (int, float)) or not finite_number(value):
                    raise ConfigError(f"{source}: parameter {name}={value!r} is not a finite float")
                kwargs[name] = float(value)
        return cls(**kwargs)

    @classmethod
    def from_yaml(cls, path) -> LocalizerConfig:
        """Load a YAML file (ConfigError naming the file for a bad one)."""
        return cls.from_mapping(read_yaml(path, "localizer config") or {}, str(path))

    def to_mapping(self) -> dict:
        """The YAML layout of this config (``from_mapping(to_mapping())`` gives it back)."""
        c = self.corrector
        corrector = {k: v for k, v in dataclasses.asdict(c).items() if k not in ("policy", "consistency")}
        corrector["policy"] = dataclasses.asdict(c.policy)
        corrector["consistency"] = dataclasses.asdict(c.consistency)
        return {
            **dataclasses.asdict(self.amcl),
            "odom_tolerance": self.odom_tolerance,
            "odom_history": self.odom_history,
            "markers": dataclasses.asdict(self.markers),
            "detector": dataclasses.asdict(self.detector),
            "corrector": corrector,
            "tilt_estimation": dataclasses.asdict(self.tilt_estimation),
        }


def _corrector_from_mapping(values, source: str) -> CorrectorConfig:
    if not isinstance(values, Mapping):
        raise ConfigError(f"{source}: expected a mapping of parameters, got {type(values).__name__}")
    flat = {k: v for k, v in values.items() if k not in ("policy", "consistency")}
    policy = config_from_mapping(PolicyConfig, values.get("policy") or {}, f"{source}: policy")
    consistency = config_from_mapping(ConsistencyConfig, values.get("consistency") or {}, f"{source}: consistency")
    base = config_from_mapping(CorrectorConfig, flat, source)
    return dataclasses.replace(base, policy=policy, consistency=consistency)


@dataclass(frozen=True)
class FixOutcome:
    """What one camera frame (or one set of external detections) came to.

    Attributes
    ----------
    stamp : float
        The frame's stamp [s].
    fate : str
        One of :data:`FATES`: ``applied`` (the policy corrected the filter), ``not_triggered`` (a
        fix, but no correction was due), ``gated`` (no marker passed the gates), ``held`` (held
        back by the consistency check), ``skipped`` (the policy declined it), ``dropped`` (no
        odometry for its stamp, or out of order).
    reason : str
        Why, for ``gated`` (the rejection reasons), ``held``, ``skipped`` and ``dropped``; the
        policy's action (``reset``, ``fuse``, ``inject``) for ``applied``.
    marker_ids : tuple of int
        Markers of the fix (accepted markers for ``gated``/``held``: empty).
    base_in_map : ndarray, shape (3,) or None
        The fix at the frame's instant [m, m, rad], when there was one.
    cov : ndarray, shape (3, 3) or None
        Its covariance [m², rad²] over (x, y, yaw), with ``base_in_map``. The corrector gets both
        carried to the particles' instant (:func:`_carry`).
    estimate_before : ndarray, shape (3,) or None
        The localizer's pose at the frame's instant before any correction.
    """

    stamp: float
    fate: str
    reason: str = ""
    marker_ids: tuple[int, ...] = ()
    base_in_map: np.ndarray | None = None
    cov: np.ndarray | None = None
    estimate_before: np.ndarray | None = None


@dataclass(frozen=True)
class LocalizerStatus:
    """A small record of the localizer's state and counters (see :meth:`Localizer.status`).

    ``tilt`` is the online camera-tilt estimate (:meth:`TiltEstimator.status
    <tagloc.correction.tilt.TiltEstimator.status>`, radians) when ``tilt_estimation`` is enabled.
    ``unscreened`` counts the frames whose fixes skipped the consistency screen because the
    particles were stale (:data:`STALE_UPDATES`).
    """

    converged: bool
    clusters: int
    laser_scans: int
    laser_updates: int
    frames: int
    fixes: dict
    drops: dict
    last_fix: FixOutcome | None
    tilt: dict | None = None
    unscreened: int = 0

    @property
    def fixes_applied(self) -> int:
        return int(self.fixes.get("applied", 0))


class _OdomHistory:
    """base_link in odom over time, for placing scans and frames at their stamps."""

    def __init__(self, horizon: float, tolerance: float):
        self.horizon = horizon
        self.tolerance = tolerance
        self._t: deque[float] = deque()
        self._p: deque[np.ndarray] = deque()

    @property
    def latest(self) -> np.ndarray | None:
        return self._p[-1] if self._p else None

    @property
    def latest_stamp(self) -> float | None:
        return self._t[-1] if self._t else None

    def add(self, stamp: float, pose: np.ndarray) -> None:
        self._t.append(stamp)
        self._p.append(pose)
        while len(self._t) > 2 and self._t[1] < stamp - self.horizon:
            self._t.popleft()
            self._p.popleft()

    def at(self, stamp: float) -> np.ndarray | str:
        """The pose at ``stamp`` (3,), or the drop reason ``no_odom`` / ``stale``."""
        if not self._t:
            return "no_odom"
        t, p = self._t, self._p
        if stamp >= t[-1]:
            if stamp - t[-1] > self.tolerance:
                return "no_odom"
            if len(t) < 2 or t[-1] <= t[-2] or stamp == t[-1]:
                return p[-1].copy()
            return _interpolate(p[-2], p[-1], (stamp - t[-2]) / (t[-1] - t[-2]))
        if stamp < t[0]:
            return "stale"
        k = int(np.searchsorted(np.fromiter(t, float, len(t)), stamp, side="right"))
        t0, t1 = t[k - 1], t[k]
        return _interpolate(p[k - 1], p[k], 0.0 if t1 <= t0 else (stamp - t0) / (t1 - t0))

    def acceleration(self, stamp: float, dt: float = 0.1) -> float:
        """Acceleration [m/s²] of base_link at ``stamp``: forward ``dv/dt`` and centripetal ``v·ω``,
        by backward differences over ``dt`` [s]; inf when the history does not cover them."""
        p = [self.at(stamp - k * dt) for k in (2, 1, 0)]
        if any(isinstance(q, str) for q in p):
            return math.inf
        v0, v1 = (relative(a, b)[0] / dt for a, b in zip(p[:-1], p[1:], strict=True))
        w1 = float(wrap_angle(p[2][2] - p[1][2])) / dt
        return float(math.hypot((v1 - v0) / dt, v1 * w1))


def _interpolate(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    """Pose between a (s = 0) and b (s = 1), yaw along the shorter way; s > 1 extrapolates."""
    d = b - a
    d[2] = wrap_angle(d[2])
    out = a + s * d
    out[2] = wrap_angle(out[2])
    return out


def _carry(pose, cov, delta) -> tuple[np.ndarray, np.ndarray]:
    """``pose ∘ delta`` (3,) and its covariance: the yaw error swings the position by the lever arm."""
    moved = compose(pose, delta)
    jac = np.eye(3)
    jac[0, 2] = -(moved[1] - pose[1])
    jac[1, 2] = moved[0] - pose[0]
    return moved, jac @ np.asarray(cov, float) @ jac.T


def _floats(value, name: str) -> np.ndarray:
    """``value`` as a float64 array; InputError when it is not numbers."""
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be numbers, got {type(value).__name__}") from None


def _check_pose(pose, name: str) -> np.ndarray:
    p = _floats(pose, name)
    if p.shape != (3,) or not np.isfinite(p).all():
        raise InputError(f"{name} must be 3 finite values (x, y, yaw), got {p.tolist()!r}")
    if max(abs(p[0]), abs(p[1])) > MAX_COORD:
        raise InputError(f"{name} {p.tolist()!r} is more than {MAX_COORD:g} m from the origin")
    return p


def _check_spread(cov, name: str) -> None:
    c = _floats(cov, name)
    if c.shape == (3, 3) and (np.abs(np.diag(c)) > MAX_COORD**2).any():
        raise InputError(f"{name} has a variance above {MAX_COORD:g}^2")


def _check_stamp(stamp, name: str) -> float:
    t = _floats(stamp, f"{name} stamp")
    if t.shape != () or not math.isfinite(t):
        raise InputError(f"{name} stamp must be one finite number, got {stamp!r}")
    return float(t)


def _counted(kind: str):
    """Count each tagloc error the wrapped call raises in ``status().drops["<kind>_invalid"]``."""

    def wrap(method):
        @functools.wraps(method)
        def counted(self, *args, **kwargs):
            try:
                return method(self, *args, **kwargs)
            except TaglocError:
                self._drops[f"{kind}_invalid"] += 1
                raise

        return counted

    return wrap


class Localizer:
    """AMCL plus marker fixes, driven by events (module docstring).

    Parameters
    ----------
    config : LocalizerConfig
    grid : OccupancyGrid
        The map.
    laser : LaserSpec
    markers : MarkerDatabase, optional
        The markers' global poses; without it (or without ``camera``) the localizer is AMCL alone
        and :meth:`on_image` / :meth:`on_fix` raise ConfigError.
    camera : CameraModel, optional
        Intrinsics of the upward camera.
    camera_in_base : array_like, shape (6,) or (4, 4), optional
        Optical frame in base_link (x, y, z [m], roll, pitch, yaw [rad], or a 4×4 transform).
    rng : numpy.random.Generator
        The only source of randomness (filter and corrections).
    """

    def __init__(self, config: LocalizerConfig, grid: OccupancyGrid, laser: LaserSpec, *, markers=None,
                 camera=None, camera_in_base=None, rng: np.random.Generator):
        if not isinstance(config, LocalizerConfig):
            raise ConfigError(f"config must be a LocalizerConfig, got {type(config).__name__}")
        if not isinstance(laser, LaserSpec):
            raise ConfigError(f"laser must be a LaserSpec, got {type(laser).__name__}")
        self.config = config
        self.laser = laser
        self.rng = rng
        self._amcl = self._make_filter(grid)
        self._odom = _OdomHistory(config.odom_history, config.odom_tolerance)
        self._markers: MarkerLocalizer | None = None
        self._detector: MarkerDetector | None = None
        if markers is not None and camera is not None:
            if camera_in_base is None:
                raise ConfigError("markers and camera given without camera_in_base")
            self._markers = MarkerLocalizer(config.markers, camera, camera_in_base, markers)
            self._detector = MarkerDetector(config.detector, camera)
        self._tilt: TiltEstimator | None = None
        if self._markers is not None and config.tilt_estimation.enabled:
            self._mount = xyzrpy_from_transform(self._markers.camera_in_base)
            self._tilt = TiltEstimator(config.tilt_estimation, self._mount[3:5])
            self._tilt_applied: np.ndarray | None = None
            self._tilt_probes = self._probes(self._mount)
        self._corrector = MarkerCorrector(config.corrector, rng)
        self._last_scan_stamp = -math.inf
        self._last_frame_stamp = -math.inf
        self._latest_scan: tuple[np.ndarray, np.ndarray] | None = None  # ranges, base_in_odom
        self._scans = 0
        self._updates = 0
        self._frames = 0
        self._fates: Counter[str] = Counter()
        self._unscreened = 0
        self._drops: Counter[str] = Counter()
        self._last_fix: FixOutcome | None = None
        self._stamp = math.nan
        self._publish()

    def _make_filter(self, grid) -> Amcl:
        lz = self.laser
        return Amcl(self.config.amcl, grid, lz.angles, lz.laser_in_base, rng=self.rng, range_min=lz.range_min,
                    range_max=lz.range_max)

    # -- what a node publishes -----------------------------------------------------------
    @property
    def particles(self) -> np.ndarray:
        """(N, 3) particles: base_link in map, x [m], y [m], yaw [rad]."""
        return self._amcl.particles

    @property
    def weights(self) -> np.ndarray:
        """(N,) normalised weights."""
        return self._amcl.weights

    @property
    def grid(self) -> OccupancyGrid:
        return self._amcl.grid

    def estimate(self) -> Estimate:
        """The filter's estimate at its instant (:attr:`stamp`): the heaviest cluster's pose, ROS's covariance."""
        return self._amcl.estimate()

    @property
    def stamp(self) -> float:
        """Stamp [s] of the particles' instant (the last weighed scan or reset); NaN before any."""
        return self._stamp

    def odom_in_map(self) -> np.ndarray:
        """odom in map (3,): the transform a node publishes as map→odom."""
        return self._odom_in_map.copy()

    def base_in_map(self, base_in_odom=None) -> np.ndarray:
        """base_link in map through map→odom→base_link, at ``base_in_odom`` (default: the latest odometry)."""
        odom = self._odom.latest if base_in_odom is None else _check_pose(base_in_odom, "base_in_odom")
        return compose(self._odom_in_map, np.zeros(3) if odom is None else odom)

    def status(self) -> LocalizerStatus:
        est = self._amcl.estimate()
        return LocalizerStatus(
            converged=bool(self._amcl.converged), clusters=int(est.n_clusters), laser_scans=self._scans,
            laser_updates=self._updates, frames=self._frames, fixes=dict(self._fates), drops=dict(self._drops),
            last_fix=self._last_fix, unscreened=self._unscreened,
            tilt=None if self._tilt is None else self._tilt.status(self._tilt_applied))

    @property
    def marker_localizer(self) -> MarkerLocalizer | None:
        """The marker solver and its rejection counters (None without markers)."""
        return self._markers

    @property
    def corrector(self) -> MarkerCorrector:
        """Trigger, policy and consistency monitor (``corrector.monitor.flagged``)."""
        return self._corrector

    def _publish(self) -> None:
        ref = self._amcl.odom_ref
        if ref is None:
            ref = self._odom.latest if self._odom.latest is not None else np.zeros(3)
        self._odom_in_map = compose(self._amcl.estimate().pose, inverse(ref))

    # -- events --------------------------------------------------------------------------
    @_counted("odom")
    def on_odom(self, stamp: float, base_in_odom) -> None:
        """Odometry: base_link in odom (3,) at ``stamp`` [s].

        A stamp older than the last by up to ``odom_history`` is dropped (out of order); older by
        more, the clock was reset (module docstring).
        """
        t = _check_stamp(stamp, "odometry")
        pose = _check_pose(base_in_odom, "base_in_odom")
        last = self._odom.latest_stamp
        if last is not None and t < last:
            if last - t <= self.config.odom_history:
                self._drops["odom_backwards"] += 1
                return
            self._drops["clock_reset"] += 1
            if self._tilt is not None:
                self._tilt.close_segment()
            self._odom = _OdomHistory(self.config.odom_history, self.config.odom_tolerance)
            self._last_scan_stamp = self._last_frame_stamp = -math.inf
        self._odom.add(t, pose)

    @_counted("scan")
    def on_scan(self, stamp: float, ranges, base_in_odom=None) -> bool:
        """One LiDAR scan (B,) [m]; True when the filter updated (ROS ``laserReceived``'s gates).

        ``base_in_odom`` (3,) is the odometry at the scan's stamp when the caller has it; else it
        is interpolated from :meth:`on_odom`'s history. A scan with the wrong number of ranges is
        an InputError; one out of order or without odometry is dropped and counted.
        """
        t = _check_stamp(stamp, "scan")
        r = _floats(ranges, "scan")
        if r.shape != self.laser.angles.shape:
            raise InputError(f"scan has {r.size} ranges, the laser has {self.laser.angles.size}")
        if t < self._last_scan_stamp:
            self._drops["scan_backwards"] += 1
            return False
        odom = self._odom.at(t) if base_in_odom is None else _check_pose(base_in_odom, "base_in_odom")
        if isinstance(odom, str):
            self._drops[f"scan_{odom}"] += 1
            return False
        self._last_scan_stamp = t
        self._scans += 1
        self._latest_scan = (r, odom)
        if not self._amcl.update(odom, r):
            return False
        self._updates += 1
        self._stamp = t
        self._publish()
        return True

    @_counted("frame")
    def on_image(self, stamp: float, image) -> FixOutcome | None:
        """Detect the markers in one camera image and correct as the trigger and policy say.

        Returns None when no marker was detected; else the frame's :class:`FixOutcome`. The same
        as ``on_detections(stamp, detect(image))``.
        """
        return self._on_detections(stamp, self.detect(image))

    def detect(self, image) -> list[Detection]:
        """The markers OpenCV finds in one camera image (grey or BGR uint8), their ids and corners [px].

        Reads only the detector and camera model and changes nothing, so a node may call it on its
        image thread, outside the lock its other events share, and hand the list to
        :meth:`on_detections` (the slow part of a frame runs in parallel with scans). A bad image
        is an InputError, not counted here (``on_image`` and ``on_detections`` count theirs).
        """
        self._require_markers()
        return self._detector.detect(image, "camera frame")

    @_counted("frame")
    def on_detections(self, stamp: float, detections: Iterable[Detection]) -> FixOutcome | None:
        """The second half of :meth:`on_image`: solve, gate, screen and correct with the frame's detections.

        ``detections`` are :meth:`detect`'s, from the image stamped ``stamp`` [s]. Returns None
        when there are none; else the frame's :class:`FixOutcome`.
        """
        return self._on_detections(stamp, detections)

    def _on_detections(self, stamp, detections) -> FixOutcome | None:
        self._require_markers()
        detections = list(detections) if isinstance(detections, Iterable) else [detections]
        if not all(isinstance(d, Detection) for d in detections):
            raise InputError("detections must be tagloc.markers.detection.Detection objects (Localizer.detect)")
        if not detections:
            self._frames += 1
            self._corrector.on_frame(self._amcl, None)
            return None
        return self._observe(stamp, [self._markers.observe_one(d) for d in detections])

    @_counted("frame")
    def on_fix(self, stamp: float, poses: Iterable) -> FixOutcome | None:
        """Detections made elsewhere: ``(marker_id, marker_in_camera (4, 4))`` pairs, optical frame.

        This is how aruco_detect's FiducialTransformArray or ar_track_alvar's markers come in.
        """
        self._require_markers()
        try:
            pairs = [(int(i), t) for i, t in poses]
        except (TypeError, ValueError):
            raise InputError("detections must be (marker_id, marker_in_camera (4, 4)) pairs") from None
        obs = [self._markers.observe_pose(i, t) for i, t in pairs]
        if not obs:
            return None
        return self._observe(stamp, obs)

    def _require_markers(self) -> None:
        if self._markers is None:
            raise ConfigError("this localizer has no markers: give markers, camera and camera_in_base")

    def _outcome(self, outcome: FixOutcome) -> FixOutcome:
        self._fates[outcome.fate] += 1
        self._last_fix = outcome
        return outcome

    def _on_map(self, o: MarkerObservation) -> MarkerObservation:
        """``o``, or ``o`` rejected as ``off_map`` when its fix lies off the map (by OFF_MAP_MARGIN)."""
        if not o.accepted:
            return o
        grid = self._amcl.grid
        col, row = grid.world_to_grid(o.base_in_map[:2])
        m = OFF_MAP_MARGIN / grid.resolution
        if -m <= col <= grid.width + m and -m <= row <= grid.height + m:
            return o
        return dataclasses.replace(o, accepted=False, reason="off_map", base_in_map=None, cov=None)

    def _observe(self, stamp, observations: list[MarkerObservation]) -> FixOutcome:
        t = _check_stamp(stamp, "frame")
        observations = [self._on_map(o) for o in observations]
        self._markers.count(observations)
        self._frames += 1
        if t < self._last_frame_stamp:
            self._corrector.on_frame(self._amcl, None)
            return self._outcome(FixOutcome(t, "dropped", "frame_backwards"))
        odom_f = self._odom.at(t)
        if isinstance(odom_f, str):
            self._corrector.on_frame(self._amcl, None)
            return self._outcome(FixOutcome(t, "dropped", odom_f))
        self._last_frame_stamp = t
        accepted = [o for o in observations if o.accepted]
        before = self.base_in_map(odom_f)
        if not accepted:
            reasons = ",".join(sorted({o.reason for o in observations}))
            self._corrector.on_frame(self._amcl, None)
            return self._outcome(FixOutcome(t, "gated", reasons, estimate_before=before))
        if self._tilt is not None:  # every accepted marker, whatever the screen and the trigger make of it
            self._observe_tilt(t, odom_f, accepted)
        # The particles' instant; before the first scan, the frame's own (anchored if the fix is applied).
        ref = self._amcl.odom_ref if self._amcl.odom_ref is not None else odom_f
        delta = relative(odom_f, ref)
        kept = accepted
        a = self.config.amcl
        stale = (math.hypot(delta[0], delta[1]) > STALE_UPDATES * a.update_min_d
                 or abs(delta[2]) > STALE_UPDATES * a.update_min_a)
        screen = self.config.corrector.screen and self._corrector.wants_fix()
        if screen and stale:
            self._unscreened += 1
        if screen and not stale:
            held_before = Counter(self._corrector.held)
            moved = []
            for o in accepted:
                pose, cov = _carry(o.base_in_map, o.cov, delta)
                extra = None if o.marker_cov is None else _carry(o.base_in_map, o.marker_cov, delta)[1]
                moved.append(dataclasses.replace(o, base_in_map=pose, cov=cov, marker_cov=extra))
            scan_fit = None
            if self._latest_scan is not None:
                # The latest scan, weighed at the poses (particles' instant) carried to its own instant.
                scan, odom_scan = self._latest_scan
                to_scan = relative(ref, odom_scan)
                scan_fit = lambda poses: self._amcl.scan_log_likelihood(compose(poses, to_scan), scan)  # noqa: E731
            keep = {id(o) for o in self._corrector.screen(self._amcl, moved, scan_fit, stamp=t)}
            kept = [o for o, m in zip(accepted, moved, strict=True) if id(m) in keep]
            if not kept:
                reason = ",".join(sorted(self._corrector.held - held_before))
                self._corrector.on_frame(self._amcl, None)
                return self._outcome(FixOutcome(t, "held", reason, estimate_before=before))
        fix = self._markers.combine(kept)
        pose_ref, cov_ref = _carry(fix.base_in_map, fix.cov, delta)
        event = self._corrector.on_frame(self._amcl, MarkerFix(pose_ref, cov_ref, fix.marker_ids))
        common = dict(marker_ids=tuple(fix.marker_ids), base_in_map=np.asarray(fix.base_in_map, float),
                      cov=np.asarray(fix.cov, float), estimate_before=before)
        if event.action == "none":
            return self._outcome(FixOutcome(t, "not_triggered", **common))
        if event.action == "suspect":
            return self._outcome(FixOutcome(t, "held", "flagged", **common))
        if event.action == "skipped":
            return self._outcome(FixOutcome(t, "skipped", "likelihood_collapsed", **common))
        if self._amcl.odom_ref is None:
            self._amcl.anchor(ref)
        self._publish()
        return self._outcome(FixOutcome(t, "applied", event.action, **common))

    # -- camera tilt -------------------------------------------------------------------
    def _probes(self, mount: np.ndarray) -> list[MarkerLocalizer]:
        """Marker solvers with the mount's roll, then pitch, raised by TILT_PROBE (for the sensitivity)."""
        out = []
        for axis in (3, 4):
            m = mount.copy()
            m[axis] += TILT_PROBE
            ml = self._markers
            out.append(MarkerLocalizer(ml.config, ml.camera, transform_from_xyzrpy(*m), ml.markers))
        return out

    def _observe_tilt(self, t: float, odom: np.ndarray, accepted: list[MarkerObservation]) -> None:
        """Feed one frame's fix, its noise and its sensitivity to the tilt to the estimator."""
        obs = [o for o in accepted if not self._corrector.monitor.is_flagged(o.marker.id)]
        if not obs or self._odom.acceleration(t) > self.config.tilt_estimation.max_accel:
            return
        fix = self._markers.combine(obs)
        columns = []
        for probe in self._tilt_probes:
            moved = [probe.observe_one(o.detection) if o.detection is not None
                     else probe.observe_pose(o.marker.id, o.marker_in_camera) for o in obs]
            if not all(o.accepted for o in moved):
                return
            other = probe.combine(moved)
            if other.marker_ids != fix.marker_ids:
                return
            d = other.base_in_map - fix.base_in_map
            d[2] = wrap_angle(d[2])
            columns.append(-d / TILT_PROBE)  # the fix moves against a raised configured tilt
        used = [o for o in obs if o.marker.id in fix.marker_ids]
        share = np.mean([(o.marker_in_camera[2, 3] * self.config.markers.sigma_tilt) ** 2 for o in used])
        noise = np.asarray(fix.cov, float) - np.diag([share, share, 0.0])
        used_tilt = self._mount[3:5] if self._tilt_applied is None else self._tilt_applied
        self._tilt.add(odom, fix.base_in_map, noise, np.column_stack(columns), used_tilt)
        tilt = self._tilt.to_apply()
        if tilt is not None and (self._tilt_applied is None or np.abs(tilt - self._tilt_applied).max() > 1e-5):
            self._apply_tilt(tilt)

    def _apply_tilt(self, tilt: np.ndarray | None) -> None:
        """Solve fixes with the roll and pitch ``tilt`` (2,) [rad] from now on (None: the configured mount)."""
        self._tilt_applied = tilt
        mount = self._mount if tilt is None else np.r_[self._mount[:3], tilt, self._mount[5]]
        self._markers.camera_in_base = transform_from_xyzrpy(*mount)
        self._tilt_probes = self._probes(mount)

    # -- commands ------------------------------------------------------------------------
    def on_navigation_start(self) -> None:
        """Navigation began (trigger ``start+waypoint``: the first fix that arrives corrects)."""
        self._corrector.on_navigation_start()

    def on_waypoint(self) -> None:
        """A waypoint was reached (trigger ``start+waypoint``: the next frame's fix corrects)."""
        self._corrector.on_waypoint()

    def request_correction(self) -> None:
        """``/navigation_request`` (trigger ``request``): the next fix that arrives corrects."""
        self._corrector.request()

    @_counted("pose")
    def set_pose(self, pose, cov, stamp: float | None = None) -> None:
        """Re-draw the particles from N(pose, cov) (ROS ``/initialpose``).

        ``pose`` (3,) is base_link in map at ``stamp`` (default: the latest odometry); the
        particles are anchored at the odometry of that instant and the next scan is weighed.
        Before any odometry the stamp is only recorded (the first scan anchors the particles).
        """
        t = None if stamp is None else _check_stamp(stamp, "pose")
        odom = self._odom.latest if t is None or self._odom.latest is None else self._odom.at(t)
        if isinstance(odom, str):
            raise InputError(f"set_pose: no odometry at stamp {stamp} ({odom})")
        pose = _check_pose(pose, "pose")
        _check_spread(cov, "pose covariance")
        self._amcl.reset(pose, cov)
        if odom is not None:
            self._amcl.anchor(odom)
        latest = self._odom.latest_stamp
        self._stamp = t if t is not None else math.nan if latest is None else latest
        self._publish()

    def global_localization(self) -> None:
        """Spread the particles uniformly over the free space (ROS ``global_localization``)."""
        self._amcl.global_localization()
        self._publish()

    def request_nomotion_update(self) -> None:
        """Weigh the next scan even without motion (ROS ``request_nomotion_update``)."""
        self._amcl.force_update()

    @_counted("map")
    def set_map(self, grid: OccupancyGrid) -> None:
        """Localize on a new map from now on; the particle set and its odometry instant carry over."""
        old = self._amcl
        new = self._make_filter(grid)
        new.set_particles(old.particles, old.weights)
        if old.odom_ref is not None:
            new.anchor(old.odom_ref)
        self._amcl = new
        self._publish()

    # -- persistence ---------------------------------------------------------------------
    def save_state(self, path, particles: bool = False) -> None:
        """Write the estimate and its covariance (and the particle set) to a JSON file, atomically.

        ROS amcl keeps the last pose in ``~initial_pose_*`` for a restart; this is the same idea
        as a file. The file is written beside ``path`` and renamed over it, so a crash mid-write
        leaves the old file whole.
        """
        est = self._amcl.estimate()
        stamp = self._stamp if math.isfinite(self._stamp) else None
        state: dict[str, Any] = {"format": STATE_FORMAT, "version": 1, "stamp": stamp, "pose": est.pose.tolist(),
                                 "cov": est.cov.tolist()}
        if particles:
            state["particles"] = self._amcl.particles.tolist()
            state["weights"] = self._amcl.weights.tolist()
        if self._tilt is not None:
            applied = None if self._tilt_applied is None else self._tilt_applied.tolist()
            state["tilt"] = {**self._tilt.state(), "applied": applied}
        write_text_atomic(path, json.dumps(state, indent=1) + "\n")

    @_counted("state")
    def load_state(self, path) -> None:
        """Restore a :meth:`save_state` file: the particle set when it has one, else N(pose, cov),
        and the camera-tilt estimate when the file has one and ``tilt_estimation`` is on.

        A malformed file is a FormatError and changes nothing.
        """
        path = Path(path)
        try:
            state = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise FormatError(f"{path}: not a localizer state file ({exc})") from None
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            raise FormatError(f"{path}: not a localizer state file (no format: {STATE_FORMAT})")
        try:
            pose = _check_pose(state["pose"], "pose")
            cov = np.asarray(state["cov"], float)
            parts = None
            if "particles" in state:
                parts = (np.asarray(state["particles"], float), np.asarray(state["weights"], float))
                if parts[0].ndim == 2 and parts[0].shape[1] == 3 and (np.abs(parts[0][:, :2]) > MAX_COORD).any():
                    raise InputError(f"particles more than {MAX_COORD:g} m from the origin")
            tilt = state.get("tilt") if self._tilt is not None else None
            if tilt is not None:
                applied = None if tilt["applied"] is None else np.asarray(tilt["applied"], float).reshape(2)
                if applied is not None and not np.isfinite(applied).all():
                    raise ValueError("tilt applied must be finite")
                estimator = TiltEstimator(self.config.tilt_estimation, self._mount[3:5])
                estimator.restore(tilt)
            if parts is not None:
                self._amcl.set_particles(*parts)
                odom = self._odom.latest
                if odom is not None:
                    self._amcl.anchor(odom)
                self._publish()
            else:
                self.set_pose(pose, cov)
            if tilt is not None:
                self._tilt = estimator
                self._apply_tilt(applied)
        except (KeyError, TypeError, ValueError) as exc:
            raise FormatError(f"{path}: bad localizer state ({exc})") from None


def preset_path(name: str) -> Path:
    """The YAML file of a shipped localizer preset (``tagloc/data/localizer/<name>.yaml``)."""
    from importlib import resources

    folder = Path(str(resources.files("tagloc") / "data" / "localizer"))
    path = folder / f"{name}.yaml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in folder.glob("*.yaml")))
        raise ConfigError(f"unknown localizer preset {name!r} (known: {known})")
    return path
