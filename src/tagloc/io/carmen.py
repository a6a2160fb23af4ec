"""CARMEN ``.clf`` laser logs (the "old" text format of the Freiburg/Radish SLAM datasets).

One message per line, whitespace-separated, ``#`` starts a comment line. Read messages:

``PARAM name value [ipc_timestamp ipc_hostname logger_timestamp]``
``ODOM x y theta tv rv accel ipc_timestamp ipc_hostname logger_timestamp``
``FLASER n r_1 … r_n x y theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname logger_timestamp``
``ROBOTLASER1 laser_type start_angle fov angular_resolution maximum_range accuracy remission_mode n r_1 … r_n
num_remissions [remissions] laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv forward_safety_dist
side_safety_dist turn_axis ipc_timestamp ipc_hostname logger_timestamp``

The scans are the FLASER lines; a log without any (Freiburg hospital style) gives its ROBOTLASER1
lines instead, and the unused kind is counted as skipped. Other message types (RLASER, TRUEPOS,
SYNC, NMEA, …) are counted and skipped. Lines are sorted by
``ipc_timestamp`` (Intel's log is not in time order). In FLASER, ``x y theta`` is the laser pose and
``odom_x odom_y odom_theta`` the robot (base_link) odometry pose at scan time; the two differ by
``PARAM robot_frontlaser_offset`` along the heading. A log without ODOM lines (MIT CSAIL style) is
fine: the FLASER odometry triple is all SLAM needs.

Beam geometry: ``PARAM laser_front_laser_fov`` / ``laser_front_laser_resolution`` [deg] when the log
has them, otherwise the GMapping convention: first beam at −fov/2 (right), counter-clockwise, with
fov = π for 180/181 beams (step π/180) and 360/361 beams (step π/360), else π spread evenly.
A ROBOTLASER1 line carries its own geometry: beam ``i`` at ``start_angle + i·angular_resolution``,
which may change from line to line, as may the beam count (shorter scans are padded with invalid
readings). Its laser pose sits at a fixed offset from the robot pose, which gives ``laser_in_base``
(rounded to the text's 1e-6 m).

Scans are held as a ROS ``sensor_msgs/LaserScan`` holds them (:mod:`tagloc.io.laser`): float32 ranges,
and beam angles from a float32 start and step, so that a log and a ROS bag of it give the same arrays.

No-return readings: a log marks them with one sentinel value, the largest reading (Intel 81.83 m,
ACES 50.00 m). ``max_range`` is that value when it occurs at least twice and in at least 0.1 % of all
readings (else inf); ROBOTLASER1 logs use their lines' ``maximum_range`` instead. Readings
``>= max_range`` and readings ``<= 0`` are no returns (:attr:`CarmenLog.valid`).
"""

from __future__ import annotations

import bz2
import gzip
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tagloc.errors import FormatError
from tagloc.io.laser import RANGE_DTYPE, scan_angles

SENTINEL_MIN_FRACTION = 1e-3
FLOAT32_MAX = float(np.finfo(np.float32).max)


@dataclass(frozen=True, eq=False)
class CarmenLog:
    """The laser scans and odometry of one CARMEN log, sorted by ipc timestamp.

    Attributes
    ----------
    path : Path
        The file read.
    scan_times : ndarray, shape (N,)
        FLASER (or ROBOTLASER1) ``ipc_timestamp`` [s] (the timestamps of the Kümmerle relation files).
    ranges : ndarray of float32, shape (N, B)
        Range readings [m], raw (sentinels kept; see :attr:`valid`), float32 as in a LaserScan.
    angles : ndarray, shape (N, B)
        Beam angles of each scan in the laser frame [rad], counter-clockwise from the laser's x axis
        (the same row for every FLASER scan): :func:`tagloc.io.laser.scan_angles` of the start and step.
    laser_poses : ndarray, shape (N, 3)
        FLASER ``x y theta`` (ROBOTLASER1 ``laser_x laser_y laser_theta``): laser pose in the odometry
        frame (raw odometry) [m, rad].
    odom_poses : ndarray, shape (N, 3)
        FLASER ``odom_x odom_y odom_theta`` (ROBOTLASER1 ``robot_x robot_y robot_theta``): base_link in
        odom at scan time [m, rad].
    odom_times, odom : ndarray, shape (M,), (M, 3)
        The ODOM messages (empty when the log has none).
    max_range : float
        The no-return sentinel [m] (inf when the log has none).
    frontlaser_offset : float
        ``robot_frontlaser_offset`` [m] (ROBOTLASER1: the laser's offset from the robot pose):
        laser_in_base = (offset, 0, 0).
    params : dict
        All PARAM values as strings.
    skipped : dict
        Count of skipped lines per message type.
    """

    path: Path
    scan_times: np.ndarray
    ranges: np.ndarray
    angles: np.ndarray
    laser_poses: np.ndarray
    odom_poses: np.ndarray
    odom_times: np.ndarray
    odom: np.ndarray
    max_range: float
    frontlaser_offset: float
    params: dict = field(default_factory=dict)
    skipped: dict = field(default_factory=dict)

    @property
    def valid(self) -> np.ndarray:
        """Boolean (N, B): readings that are real returns."""
        return (self.ranges > 0.0) & (self.ranges < self.max_range) & np.isfinite(self.ranges)

    @property
    def laser_in_base(self) -> np.ndarray:
        """Pose (3,) of the laser in base_link [m, rad]."""
        return np.array([self.frontlaser_offset, 0.0, 0.0])

    @property
    def duration(self) -> float:
        """Time span of the scans [s]."""
        return float(self.scan_times[-1] - self.scan_times[0]) if len(self.scan_times) > 1 else 0.0

    def __len__(self) -> int:
        return len(self.scan_times)


def open_text(path: Path):
    """Open a text file, transparently decompressing ``.bz2`` and ``.gz``."""
    if path.suffix == ".bz2":
        return bz2.open(path, "rt", encoding="utf-8")
    if path.suffix == ".gz":
        return gzip.open(path, "rt", encoding="utf-8")
    return open(path, encoding="utf-8")


def beam_angles(n: int, fov: float | None = None, resolution: float | None = None) -> np.ndarray:
    """Beam angles [rad] of an ``n``-beam scan; see the module docstring for the convention.

    The first angle and the step are held as float32, as in a LaserScan (:func:`tagloc.io.laser.scan_angles`).
    """
    if resolution is not None:
        step = resolution
        first = -0.5 * (fov if fov is not None else step * (n - 1))
    elif fov is not None:
        step = fov / max(n - 1, 1)
        first = -0.5 * fov
    elif n in (180, 181):
        step, first = math.pi / 180.0, -0.5 * math.pi
    elif n in (360, 361):
        step, first = math.pi / 360.0, -0.5 * math.pi
    else:
        step = math.pi / max(n - 1, 1)
        first = -0.5 * math.pi
    return scan_angles(first, step, n)


def _floats(tokens, where: str, names: str) -> list[float]:
    try:
        values = [float(t) for t in tokens]
    except ValueError:
        bad = next(t for t in tokens if not _is_float(t))
        raise FormatError(f"{where}: {names}: {bad!r} is not a number") from None
    if not all(math.isfinite(v) for v in values):
        raise FormatError(f"{where}: {names}: non-finite value")
    return values


def _ranges(tokens, where: str, names: str) -> list[float]:
    values = _floats(tokens, where, names)
    if max(map(abs, values)) > FLOAT32_MAX:
        raise FormatError(f"{where}: {names}: a reading beyond float32 ({FLOAT32_MAX:.3g} m)")
    return values


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def read_carmen(path: str | Path) -> CarmenLog:
    """Read a CARMEN ``.clf`` (optionally ``.bz2``/``.gz``) log.

    Raises
    ------
    FormatError
        Naming the file and line number for a truncated or corrupt line, or when the log has
        no FLASER line or scans with different beam counts.
    """
    path = Path(path)
    scans, robotlaser, odoms, params, skipped = [], [], [], {}, {}
    try:
        with open_text(path) as fh:
            for lineno, line in enumerate(fh, 1):
                tok = line.split()
                if not tok or tok[0].startswith("#"):
                    continue
                where = f"{path}:{lineno}"
                kind = tok[0]
                if kind == "FLASER":
                    scans.append(_parse_flaser(tok, where))
                elif kind == "ROBOTLASER1":
                    robotlaser.append(_parse_robotlaser(tok, where))
                elif kind == "ODOM":
                    if len(tok) != 10:
                        raise FormatError(f"{where}: ODOM needs 9 fields, got {len(tok) - 1} (truncated line?)")
                    v = _floats(tok[1:4] + tok[7:8], where, "ODOM x y theta ipc_timestamp")
                    odoms.append(v)
                elif kind == "PARAM":
                    if len(tok) < 3:
                        raise FormatError(f"{where}: PARAM needs a name and a value")
                    params[tok[1]] = tok[2]
                else:
                    skipped[kind] = skipped.get(kind, 0) + 1
    except OSError as exc:
        raise FormatError(f"{path}: cannot read log: {exc}") from None
    except EOFError:
        raise FormatError(f"{path}: compressed stream ends early (truncated file)") from None
    except zlib.error as exc:
        raise FormatError(f"{path}: corrupt compressed stream ({exc})") from None
    except UnicodeDecodeError as exc:  # decoded in blocks, so no line number
        raise FormatError(f"{path}: not a text log (byte {exc.start} of a block is not UTF-8)") from None
    if scans and robotlaser:
        skipped["ROBOTLASER1"] = len(robotlaser)
    if not scans and not robotlaser:
        raise FormatError(f"{path}: no FLASER or ROBOTLASER1 line (not a CARMEN laser log?)")
    odom = np.array(odoms, float).reshape(-1, 4)
    odom = odom[np.argsort(odom[:, 3], kind="stable")]
    if scans:
        n_beams = {len(s[1]) for s in scans}
        if len(n_beams) != 1:
            raise FormatError(f"{path}: FLASER lines have different beam counts {sorted(n_beams)}")
        times = np.array([s[0] for s in scans])
        order = np.argsort(times, kind="stable")
        ranges = np.array([s[1] for s in scans], RANGE_DTYPE)[order]
        poses = np.array([s[2] for s in scans])[order]
        offset = _param_float(params, "robot_frontlaser_offset", path, 0.0)
        fov = _param_float(params, "laser_front_laser_fov", path, None)
        res = _param_float(params, "laser_front_laser_resolution", path, None)
        angles = beam_angles(ranges.shape[1], None if fov is None else math.radians(fov),
                             None if res is None else math.radians(res))
        angles = np.broadcast_to(angles, ranges.shape)
        max_range = detect_max_range(ranges)
    else:
        times, ranges, angles, poses, max_range, offset = _robotlaser_arrays(robotlaser, path)
        order = np.argsort(times, kind="stable")
        ranges, angles, poses = ranges[order], angles[order], poses[order]
    return CarmenLog(
        path=path,
        scan_times=times[order],
        ranges=ranges,
        angles=angles,
        laser_poses=poses[:, :3],
        odom_poses=poses[:, 3:],
        odom_times=odom[:, 3].copy(),
        odom=odom[:, :3].copy(),
        max_range=max_range,
        frontlaser_offset=offset,
        params=params,
        skipped=skipped,
    )


def _parse_robotlaser(tok: list[str], where: str):
    if len(tok) < 9:
        raise FormatError(f"{where}: ROBOTLASER1 without a beam count (truncated line?)")
    try:
        n = int(tok[8])
        n_rem = int(tok[9 + n]) if len(tok) > 9 + n else -1
    except ValueError:
        raise FormatError(f"{where}: ROBOTLASER1 beam or remission count is not an integer") from None
    if n <= 0:
        raise FormatError(f"{where}: ROBOTLASER1 beam count {n} must be positive")
    need = 8 + n + 1 + max(n_rem, 0) + 14
    if n_rem < 0 or len(tok) - 1 != need:
        raise FormatError(f"{where}: ROBOTLASER1 with {n} beams and {max(n_rem, 0)} remissions needs {need} fields, "
                          f"got {len(tok) - 1} (truncated line?)")
    start, _fov, res, max_range = _floats(tok[2:6], where, "ROBOTLASER1 start_angle fov angular_resolution "
                                          "maximum_range")
    ranges = _ranges(tok[9:9 + n], where, "ROBOTLASER1 ranges")
    k = 10 + n + n_rem
    pose = _floats(tok[k:k + 6], where, "ROBOTLASER1 laser_x laser_y laser_theta robot_x robot_y robot_theta")
    (stamp,) = _floats(tok[k + 11:k + 12], where, "ROBOTLASER1 ipc_timestamp")
    return stamp, ranges, pose, start, res, max_range


def _robotlaser_arrays(lines: list, path: Path):
    """Pad ROBOTLASER1 scans to one beam count: (times, ranges, angles, poses, max_range, offset)."""
    width = max(len(r[1]) for r in lines)
    times = np.array([r[0] for r in lines])
    ranges = np.zeros((len(lines), width), RANGE_DTYPE)
    for i, r in enumerate(lines):
        ranges[i, :len(r[1])] = r[1]
    angles = scan_angles([r[3] for r in lines], [r[4] for r in lines], width)
    poses = np.array([r[2] for r in lines])
    # Laser pose in the robot frame, which must be the same on every line.
    dx, dy = poses[:, 0] - poses[:, 3], poses[:, 1] - poses[:, 4]
    c, s = np.cos(poses[:, 5]), np.sin(poses[:, 5])
    fwd, side = c * dx + s * dy, -s * dx + c * dy
    turn = np.angle(np.exp(1j * (poses[:, 2] - poses[:, 5])))
    offset = round(float(np.median(fwd)), 6)  # the text's resolution: 0.220000 stays 0.22, not 0.22000000797
    if np.abs(fwd - offset).max() > 1e-3 or np.abs(side).max() > 1e-3 or np.abs(turn).max() > 1e-3:
        raise FormatError(f"{path}: ROBOTLASER1 laser poses are not at one fixed offset along the robot's heading")
    return times, ranges, angles, poses, float(min(r[5] for r in lines)), offset


def _parse_flaser(tok: list[str], where: str):
    if len(tok) < 2:
        raise FormatError(f"{where}: FLASER without a beam count (truncated line?)")
    try:
        n = int(tok[1])
    except ValueError:
        raise FormatError(f"{where}: FLASER beam count {tok[1]!r} is not an integer") from None
    if n <= 0:
        raise FormatError(f"{where}: FLASER beam count {n} must be positive")
    if len(tok) != n + 11:
        raise FormatError(f"{where}: FLASER with {n} beams needs {n + 10} fields, got {len(tok) - 1} (truncated line?)")
    ranges = _ranges(tok[2:2 + n], where, "FLASER ranges")
    pose = _floats(tok[2 + n:8 + n], where, "FLASER x y theta odom_x odom_y odom_theta")
    (stamp,) = _floats(tok[8 + n:9 + n], where, "FLASER ipc_timestamp")
    return stamp, ranges, pose


def _param_float(params: dict, name: str, path: Path, default):
    if name not in params:
        return default
    try:
        value = float(params[name])
    except ValueError:
        raise FormatError(f"{path}: PARAM {name}={params[name]!r} is not a number") from None
    if not math.isfinite(value):
        raise FormatError(f"{path}: PARAM {name}={value} must be finite")
    return value


def detect_max_range(ranges: np.ndarray) -> float:
    """The no-return sentinel of ``ranges`` [m]: the largest reading if frequent enough, else inf."""
    top = float(np.max(ranges))
    if top <= 0 or np.count_nonzero(ranges >= top) < max(2.0, SENTINEL_MIN_FRACTION * ranges.size):
        return math.inf
    return top

