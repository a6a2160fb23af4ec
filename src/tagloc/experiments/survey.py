"""Survey and check the markers of a simulator run (``tagloc markers survey|check``).

A run directory (``tagloc simulate --camera ...``) gives the camera frames and, per frame, the
robot pose: the simulator's ground truth (``truth``) or a TUM trajectory (the run's SLAM
trajectory from ``tagloc map``, or a Localizer's), interpolated at the frame stamps. Wheel
odometry alone drifts too far over a drive to survey with. Markers are detected in every frame and
surveyed by
:func:`tagloc.markers.survey.survey`. :func:`truth_errors` scores a survey against the markers
the simulator placed, and :func:`check_database` compares a database with a survey.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tagloc.errors import InputError
from tagloc.geometry import rotation_angle, wrap_angle
from tagloc.markers.database import Marker, MarkerDatabase
from tagloc.markers.survey import POSE_KEYS, Sighting, SurveyConfig, SurveyResult, chain_markers, survey

#: Verdict thresholds of :func:`check_database` on the squared Mahalanobis distance over
#: (x, y, z, yaw): chi-square with 4 degrees of freedom at 99 % (suspect) and 99.9 % (wrong).
SUSPECT_D2 = 13.277
WRONG_D2 = 18.467
_CHECKED = (0, 1, 2, 5)


def graph_frame(poses: str) -> bool:
    """True if ``poses`` is a ``tagloc map`` output folder whose SLAM graph held the markers (the
    trajectory is then in the marker frame already: anchored, or the first marker seen as the origin)."""
    import json

    stats = Path(poses) / "stats.json"
    if poses in ("truth", "none") or not stats.is_file():
        return False
    try:
        return bool(json.loads(stats.read_text()).get("marker_nodes"))
    except (OSError, ValueError):
        return False


def graph_covariances(poses: str) -> dict | None:
    """The marker nodes' marginal covariances (id -> (3, 3) over x, y, yaw [m², rad²]) of a ``tagloc map``
    output folder whose graph held the markers, or None (another pose source, or no covariances)."""
    import json

    if not graph_frame(poses):
        return None
    nodes = json.loads((Path(poses) / "stats.json").read_text()).get("marker_nodes") or {}
    if "cov" not in nodes:
        return None
    return {int(i): np.asarray(c, float) for i, c in zip(nodes["marker_ids"], nodes["cov"], strict=True)}


def frame_poses(run, poses: str) -> np.ndarray:
    """Robot pose (F, 3) ``[x, y, yaw]`` of each camera frame of ``run`` (a RunLog).

    ``poses`` is ``truth``, a TUM file or a ``tagloc map`` output folder (its ``trajectory.tum``);
    a TUM trajectory is interpolated linearly (yaw unwrapped) and must cover every frame stamp.
    """
    if run.camera is None:
        raise InputError(f"{run.path}: the run has no camera frames (simulate it with --camera)")
    if poses == "truth":
        return np.asarray(run.camera["base_in_map"], float)
    from tagloc.io.tum import read_tum

    if Path(poses).is_dir():
        poses = str(Path(poses) / "trajectory.tum")
    times, traj = read_tum(poses)
    return interpolate_poses(times, traj, run.camera["stamp"], poses)


def interpolate_poses(times, poses, stamps, source: str) -> np.ndarray:
    """Planar poses (K, 3) at ``stamps`` (K,) [s], linear between ``poses`` (N, 3) at ``times`` (N,),
    yaw unwrapped; InputError naming ``source`` when the stamps are not covered."""
    times, poses, stamps = (np.asarray(a, float) for a in (times, poses, stamps))
    if len(times) == 0 or np.any(np.diff(times) <= 0):
        raise InputError(f"{source}: pose stamps must increase")
    if stamps.min() < times[0] - 0.05 or stamps.max() > times[-1] + 0.05:
        raise InputError(
            f"{source}: trajectory covers {times[0]:.2f}-{times[-1]:.2f} s, the camera frames "
            f"{stamps.min():.2f}-{stamps.max():.2f} s"
        )
    yaw = np.unwrap(poses[:, 2])
    out = np.column_stack([np.interp(stamps, times, poses[:, k]) for k in (0, 1)] + [np.interp(stamps, times, yaw)])
    out[:, 2] = wrap_angle(out[:, 2])
    return out


def accelerations(stamps, base_in_odom) -> np.ndarray:
    """Acceleration magnitude (F,) [m/s²] of base_link at each frame, from wheel odometry (F, 3).

    Forward ``dv/dt`` and centripetal ``v·ω`` by finite differences over the frame stamps (F,). The
    body pitches and rolls on its suspension when it accelerates, which tilts the camera.
    """
    t = np.asarray(stamps, float)
    p = np.asarray(base_in_odom, float)
    if len(t) < 3:
        return np.zeros(len(t))
    dt = np.maximum(np.diff(t), 1e-6)
    v = np.hypot(*np.diff(p[:, :2], axis=0).T) / dt
    w = wrap_angle(np.diff(p[:, 2])) / dt
    tm = 0.5 * (t[1:] + t[:-1])
    speed, rate = np.interp(t, tm, v), np.interp(t, tm, w)
    return np.hypot(np.gradient(speed, t), speed * rate)


def detect_sightings(images, camera, dictionary: str, steady) -> list[Sighting]:
    """Detect markers in ``images`` (an iterable of (H, W) uint8, or of callables giving one); one
    Sighting per marker and frame, for the frames where ``steady`` (F,) bool is true."""
    from tagloc.markers.detection import DetectorConfig, MarkerDetector

    detector = MarkerDetector(DetectorConfig(dictionary=dictionary), camera)
    out = []
    for k, image in enumerate(images):
        if steady[k]:
            for det in detector.detect(image() if callable(image) else image, source=f"frame {k}"):
                out.append(Sighting(k, det.id, det.corners))
    return out


def fiducial_sightings(events, camera, sizes, steady) -> list[Sighting]:
    """Sightings from detections made elsewhere (``Fixes`` events: aruco_detect's
    FiducialTransformArray, ar_track_alvar's markers), for the frames where ``steady`` (F,) is true.

    Each ``marker_in_camera`` is turned into the image corners it implies, the corners of the
    marker's square (side from ``sizes``, a dict or one float) projected with ``camera``; the survey
    then fits those as it fits detected corners. Markers with a corner behind the camera are
    dropped.
    """
    from tagloc.markers.database import square_corners

    out = []
    for k, event in enumerate(events):
        if not steady[k]:
            continue
        for marker_id, marker_in_camera in event.observations:
            size = sizes.get(marker_id) if isinstance(sizes, dict) else float(sizes)
            if size is None:
                continue
            t = np.asarray(marker_in_camera, float)
            pts = square_corners(size) @ t[:3, :3].T + t[:3, 3]
            if np.all(np.isfinite(pts)) and np.all(pts[:, 2] > 1e-3):
                out.append(Sighting(k, int(marker_id), camera.project(pts)))
    return out


@dataclass(frozen=True)
class RunSurvey:
    """A survey of a run with what went in: the result, the camera model, the pose source and the sightings."""

    result: SurveyResult
    camera: object
    poses: str
    sightings: int
    frames: int


def survey_run(
    path,
    poses: str = "truth",
    camera_in_base=None,
    camera=None,
    sizes: MarkerDatabase | float = 0.20,
    anchors: dict | None = None,
    origin: str = "first",
    config: SurveyConfig | None = None,
    max_accel: float = 0.05,
) -> RunSurvey:
    """Survey the markers of the simulator run at ``path``.

    Parameters
    ----------
    path : path
        Run directory with camera frames.
    poses : str
        ``truth`` or a TUM trajectory file (see :func:`frame_poses`); ``none``: no robot poses,
        the markers are chained from the anchors (:func:`tagloc.markers.survey.chain_markers`).
    camera_in_base : (6,), optional
        Configured optical frame in base_link [m, rad]; default
        :data:`tagloc.markers.camera.DEFAULT_CAMERA_IN_BASE` (not the run's true mount: the
        survey is meant to find its tilt).
    camera : CameraModel, optional
        Intrinsics; default the run's camera preset.
    sizes : MarkerDatabase or float
        Marker sides: from a database (ids not in it are not surveyed) or one side for all [m].
    anchors, origin, config
        As :func:`tagloc.markers.survey.survey`.
    max_accel : float
        Frames taken while the robot accelerates more than this [m/s²] are not used
        (:func:`accelerations`).
    """
    from tagloc.io.recordings import is_recording
    from tagloc.markers.camera import DEFAULT_CAMERA_IN_BASE, load_camera
    from tagloc.sim.log import load_run

    if is_recording(path):
        return _survey_recording(path, poses, camera_in_base, camera, sizes, anchors, origin, config, max_accel)
    run = load_run(path)
    if run.camera is None:
        raise InputError(f"{path}: the run has no camera frames (simulate it with --camera)")
    camera = camera or load_camera(run.meta["camera"]["camera"])
    cam6 = np.asarray(DEFAULT_CAMERA_IN_BASE if camera_in_base is None else camera_in_base, float)
    dictionary = run.meta.get("marker_dictionary") or run.meta["camera"]["dictionary"]
    base = None if poses == "none" else frame_poses(run, poses)
    stamps = run.camera["stamp"]
    steady = accelerations(stamps, run.camera["base_in_odom"]) <= max_accel
    frames = (lambda k=k: run.camera_frame(k) for k in range(len(stamps)))
    sightings = detect_sightings(frames, camera, dictionary, steady)
    return _finish(camera, cam6, base, sightings, sizes, dictionary, anchors, origin, config, poses, len(stamps),
                   graph_covariances(poses))


def _finish(camera, cam6, base, sightings, sizes, dictionary, anchors, origin, config, poses, frames,
            pose_covariances=None) -> RunSurvey:
    """Survey the sightings (or chain them, without poses ``base``) with the sizes of ``sizes``."""
    if isinstance(sizes, MarkerDatabase):
        size_of = {m.id: m.size for m in sizes}
        sightings = [s for s in sightings if s.marker_id in size_of]
    else:
        size_of = {s.marker_id: float(sizes) for s in sightings}
    if base is None:
        result = chain_markers(camera, sightings, size_of, dictionary, anchors or {})
    else:
        result = survey(camera, cam6, base, sightings, size_of, dictionary, config or SurveyConfig(), anchors, origin,
                        pose_covariances)
    return RunSurvey(result, camera, poses, len(sightings), frames)


def _survey_recording(path, poses, camera_in_base, camera, sizes, anchors, origin, config, max_accel) -> RunSurvey:
    """:func:`survey_run` on a ROS bag or MCAP: its image topic (else its detections made elsewhere,
    :func:`fiducial_sightings`) and camera_info, the mount from ``/tf_static`` (unless given),
    odometry for the acceleration gate, and poses from its ground truth topic (``truth``), a TUM
    file, or none."""
    from tagloc.experiments.recordings import camera_model
    from tagloc.io.recordings import CameraInfo, Recording
    from tagloc.markers.camera import DEFAULT_CAMERA_IN_BASE
    from tagloc.markers.dictionaries import DEFAULT_DICTIONARY

    with Recording(path) as rec:
        source = "fiducials" if "image" not in rec.streams and "fiducials" in rec.streams else "image"
        rec.require(source, "odom")
        if camera is None:
            rec.require("camera_info")
            camera = camera_model(next(e for e in rec.events(["camera_info"]) if isinstance(e, CameraInfo)))
        if camera_in_base is None:
            try:
                camera_in_base = rec.camera_in_base(next(iter(rec.events([source]))).frame_id)
            except InputError:
                camera_in_base = DEFAULT_CAMERA_IN_BASE
        odom = [(e.stamp, e.base_in_odom) for e in rec.events(["odom"])]
        truth = [(e.stamp, e.base_in_map) for e in rec.events(["ground_truth"])] if poses == "truth" else []
        stamps = [e.stamp for e in rec.events([source])]
        if not odom or not stamps:
            raise InputError(f"{path}: no odometry or no {source} messages")
        t_odom, p_odom = np.array([o[0] for o in odom]), np.array([o[1] for o in odom])
        steady = accelerations(stamps, interpolate_poses(t_odom, p_odom, stamps, f"{path} odometry")) <= max_accel
        dictionary = sizes.dictionaries[0] if isinstance(sizes, MarkerDatabase) and len(sizes) else DEFAULT_DICTIONARY
        if source == "image":
            sightings = detect_sightings((e.image for e in rec.events(["image"])), camera, dictionary, steady)
        else:
            size_of = {m.id: m.size for m in sizes} if isinstance(sizes, MarkerDatabase) else float(sizes)
            sightings = fiducial_sightings(rec.events(["fiducials"]), camera, size_of, steady)
    if poses == "truth":
        if not truth:
            raise InputError(f"{path}: no ground-truth topic; give --poses TRAJ.tum or none")
        base = interpolate_poses([t for t, _ in truth], [p for _, p in truth], stamps, f"{path} ground truth")
    elif poses == "none":
        base = None
    else:
        from tagloc.io.tum import read_tum

        base = interpolate_poses(*read_tum(poses), stamps, poses)
    cam6 = np.asarray(camera_in_base, float)
    return _finish(camera, cam6, base, sightings, sizes, dictionary, anchors, origin, config, poses, len(stamps))


def run_truth(path) -> MarkerDatabase:
    """The markers the simulator placed in the run at ``path`` (from its ``meta.json``)."""
    from tagloc.sim.log import load_run

    run = load_run(path)
    dictionary = run.meta.get("marker_dictionary")
    markers = [
        Marker(int(m["id"]), m["x"], m["y"], m["z"], yaw=m.get("yaw", 0.0), size=m["size"], dictionary=dictionary)
        for m in run.meta["markers"]
    ]
    return MarkerDatabase(markers, source=f"{path} (truth)")


def truth_errors(result: SurveyResult, truth: MarkerDatabase) -> list[dict]:
    """Per surveyed marker: horizontal position error [m], height error [m], yaw error and the
    angle between surveyed and true face rotations [rad]."""
    rows = []
    for s in result.markers:
        t = truth[s.marker.id]
        m = s.marker
        rows.append(
            {
                "id": m.id,
                "sightings": s.sightings,
                "xy": float(math.hypot(m.x - t.x, m.y - t.y)),
                "z": float(m.z - t.z),
                "yaw": float(wrap_angle(m.yaw - t.yaw)),
                "angle": rotation_angle(m.marker_in_map()[:3, :3].T @ t.marker_in_map()[:3, :3]),
                "std_xy": float(math.sqrt(max(s.cov[0, 0], 0.0) + max(s.cov[1, 1], 0.0))),
            }
        )
    return rows


def check_database(
    db: MarkerDatabase, result: SurveyResult, sigma_xyz: float = 0.02, sigma_yaw: float = math.radians(1.0)
) -> list[dict]:
    """Compare a database with a survey made in the same frame, marker by marker.

    The offset ``database − survey`` over (x, y, z, yaw) is weighed by the survey covariance plus
    the database's own accuracy (``sigma_xyz`` [m] per axis, ``sigma_yaw`` [rad]): its squared
    Mahalanobis distance ``d2`` gives the verdict ``ok`` (below :data:`SUSPECT_D2`), ``suspect``
    (below :data:`WRONG_D2`) or ``wrong``. A database marker the survey did not see is
    ``unseen``. The same test, on robot fixes, flags misplaced markers online
    (:mod:`tagloc.correction.consistency`).
    """
    surveyed = {s.marker.id: s for s in result.markers}
    tol = np.diag([sigma_xyz**2] * 3 + [sigma_yaw**2])
    rows = []
    for m in db:
        s = surveyed.get(m.id)
        if s is None:
            rows.append({"id": m.id, "verdict": "unseen", "offset": None, "d2": None, "sightings": 0})
            continue
        off = np.array([getattr(m, k) - getattr(s.marker, k) for k in POSE_KEYS])
        off[3:] = wrap_angle(off[3:])
        d = off[list(_CHECKED)]
        cov = s.cov[np.ix_(_CHECKED, _CHECKED)] + tol
        d2 = float(d @ np.linalg.solve(cov, d))
        verdict = "ok" if d2 <= SUSPECT_D2 else ("suspect" if d2 <= WRONG_D2 else "wrong")
        rows.append({"id": m.id, "verdict": verdict, "offset": off, "d2": d2, "sightings": s.sightings})
    return rows


def survey_section(run_survey: RunSurvey) -> dict:
    """The ``survey:`` section of the output YAML (plain data): camera, fit and per-marker statistics."""
    r = run_survey.result
    return {
        "poses": str(run_survey.poses),
        "frames": int(run_survey.frames),
        "sightings_used": int(r.sightings),
        "rms_px": float(r.rms_px),
        "camera_in_base": [float(v) for v in r.camera_in_base],
        "tilt_std": [float(math.sqrt(max(v, 0.0))) for v in np.diag(r.tilt_cov)],
        "left_out": {int(k): int(v) for k, v in r.left_out.items()},
        "markers": {
            int(s.marker.id): {
                "sightings": int(s.sightings),
                "rms_px": float(s.rms_px),
                "anchor": bool(s.anchor),
                "cov": [[float(v) for v in row] for row in s.cov],
            }
            for s in r.markers
        },
    }


def write_survey(run_survey: RunSurvey, out: str | Path, map_txt: bool = False) -> None:
    """Write the survey as tagloc's marker database YAML (with its ``survey:`` section), or as
    fiducial_slam's ``map.txt`` when ``map_txt``."""
    from tagloc.markers.database import save_fiducial_map, save_marker_db

    r = run_survey.result
    db = r.database(source=str(out))
    if map_txt:
        var = {s.marker.id: float(np.trace(s.cov[:3, :3])) for s in r.markers}
        save_fiducial_map(db, out, var, {s.marker.id: s.sightings for s in r.markers})
    else:
        save_marker_db(db, out, survey_section(run_survey))
