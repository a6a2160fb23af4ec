"""Recordings through the core: ``tagloc localize`` (replay through the Localizer), ``tagloc markers detect``
on a recording, and ``tagloc simulate --bag`` (a simulator run written as a bag). ``tagloc map`` reads
recordings in :func:`tagloc.experiments.mapping.map_log`.

**Replay.** :func:`localize_recording` is a thin loop: each event of
:meth:`tagloc.io.recordings.Recording.replay` becomes one Localizer call (odometry → ``on_odom``, a
scan with its odometry → ``on_scan``, an image → ``on_image``, detections made elsewhere →
``on_fix``), and what the Localizer says goes to a :class:`tagloc.io.runview.RunView`
(``run.mcap``, optionally a live WebSocket view). Outputs in ``out_dir``:

- ``trajectory.tum``: base_link in map at every scan (map→odom of the latest update composed with
  the scan's odometry), TUM format for evo;
- ``stats.json``: message rates, laser updates, fixes by fate, drops, CPU and wall time, real-time
  factor (data duration / wall time), reader counters, and with ground truth ``err_mean_m``,
  ``err_max_m``, ``err_p95_m``;
- ``run.mcap``: the channels of :mod:`tagloc.io.runview`;
- ``trajectory.png``: the map with the trajectory and the fixes.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tagloc.atomic import atomic_path, write_text_atomic
from tagloc.errors import InputError
from tagloc.geometry import compose, transform_from_se2, transform_from_xyzrpy
from tagloc.io.bagwriter import RecordingWriter
from tagloc.io.recordings import CameraInfo, Fixes, GroundTruth, Image, Odom, ReadStats, Recording, Scan
from tagloc.io.runview import FATE_COLORS, RunView, scan_points_in_base
from tagloc.io.tum import write_tum

REPLAY_OUTPUTS = ("trajectory.tum", "stats.json", "run.mcap", "trajectory.png")


@dataclass
class ReplayResult:
    """What a replay produced: the trajectory (base_link in map at every scan), the fixes and the stats."""

    times: np.ndarray
    poses: np.ndarray
    fixes: list = field(default_factory=list)
    stats: dict = field(default_factory=dict)


def localize_recording(path, grid, out_dir, config=None, *, markers=None, camera=None, camera_in_base=None,
                       topics=None,
                       initial_pose=None, ground_truth=None, live_port: int | None = None, host: str = "127.0.0.1",
                       seed: int = 0, image_period: float = 1.0, progress: bool = False,
                       force: bool = False) -> ReplayResult:
    """Localize a recording on ``grid`` and write the outputs of the module docstring to ``out_dir``.

    Parameters
    ----------
    path : path-like
        A ROS 1 bag, ROS 2 bag or MCAP file (:class:`~tagloc.io.recordings.Recording`).
    grid : OccupancyGrid
    out_dir : path-like
    config : LocalizerConfig, optional
    markers : MarkerDatabase, optional
        With markers, images (or detections on a fiducials topic) correct the filter; the
        detector looks for the database's dictionary when it has one.
    camera : CameraModel, optional
        Intrinsics; by default the recording's first CameraInfo when markers are given.
    camera_in_base : (6,), optional
        Optical frame in base_link (x, y, z [m], roll, pitch, yaw [rad]); by default from ``/tf_static``.
    topics : mapping, optional
        Topic overrides per kind.
    initial_pose : (3,), optional
        Start tracking at this pose (x, y [m], yaw [rad]) with the config's ``initial_cov_*``;
        otherwise start with global localization.
    ground_truth : tuple of (times (M,), poses (M, 3)), optional
        Overrides a ground-truth topic in the recording.
    live_port : int, optional
        Also serve the run live on ``host:live_port`` (Foxglove WebSocket).
    seed : int
        Seed of the Localizer's ``numpy.random.Generator``.
    image_period : float
        Data time [s] between two camera images (with the detected corners) in ``run.mcap``.
    """
    from tagloc.localizer import LaserSpec, Localizer, LocalizerConfig

    out_dir = Path(out_dir)
    existing = [name for name in REPLAY_OUTPUTS if (out_dir / name).exists()]
    if existing and not force:
        raise InputError(f"{out_dir}: would overwrite {', '.join(existing)} (use --force)")
    cfg = config or LocalizerConfig()
    if markers is not None and len(markers.dictionaries) == 1 and cfg.detector.dictionary != markers.dictionaries[0]:
        cfg = dataclasses.replace(cfg, detector=dataclasses.replace(cfg.detector, dictionary=markers.dictionaries[0]))
    wall0, cpu0 = time.perf_counter(), time.process_time()
    read = ReadStats()
    rec = Recording(path, topics)
    with rec:
        rec.require("scan", "odom")
        first = next(e for e in rec.events(["scan"]) if isinstance(e, Scan))
        laser = LaserSpec(first.angles, first.range_min, first.range_max,
                          laser_in_base=tuple(rec.laser_in_base(first.frame_id)))
        kinds = ["scan", "odom", "ground_truth"]
        if markers is not None:
            source = "fiducials" if "fiducials" in rec.streams else "image"
            rec.require(source)
            kinds.append(source)
            if camera is None:
                rec.require("camera_info")
                camera = camera_model(next(e for e in rec.events(["camera_info"]) if isinstance(e, CameraInfo)))
            if camera_in_base is None:
                camera_in_base = rec.camera_in_base(next(e for e in rec.events([source])).frame_id)
        loc = Localizer(cfg, grid, laser, markers=markers, camera=camera if markers is not None else None,
                        camera_in_base=camera_in_base, rng=np.random.default_rng(seed))
        out_dir.mkdir(parents=True, exist_ok=True)
        view = RunView(out_dir / "run.mcap", port=live_port, host=host)
        if view.port is not None:
            print(f"live view: Foxglove WebSocket on ws://{host}:{view.port}", file=sys.stderr)
        view.map(first.stamp, grid)
        if markers is not None:
            view.markers(first.stamp, markers)
        pending_pose = initial_pose
        if pending_pose is None:
            loc.global_localization()
        if markers is not None:
            from tagloc.markers.detection import MarkerDetector

            detector = MarkerDetector(cfg.detector, camera)  # for the image channel only
        last_image = -math.inf
        bar = _progress(rec.counts[rec.streams["scan"]], progress)
        times, poses, truth, fixes = [], [], [], []
        geometry_drops = 0
        try:
            for event in rec.replay(kinds, stats=read):
                if isinstance(event, Odom):
                    loc.on_odom(event.stamp, event.base_in_odom)
                    if pending_pose is not None:  # /initialpose at the first odometry
                        a = cfg.amcl
                        loc.set_pose(pending_pose, np.diag([a.initial_cov_xx, a.initial_cov_yy, a.initial_cov_aa]),
                                     stamp=event.stamp)
                        pending_pose = None
                elif isinstance(event, Scan):
                    bar.update(1)
                    if len(event.ranges) != len(laser.angles) or event.angle_min != first.angle_min:
                        geometry_drops += 1
                        continue
                    updated = loc.on_scan(event.stamp, event.ranges, base_in_odom=event.base_in_odom)
                    base_in_map = compose(loc.odom_in_map(), event.base_in_odom)
                    times.append(event.stamp)
                    poses.append(base_in_map)
                    if updated:
                        view.localizer_update(event.stamp, loc, event.base_in_odom, scan_points_in_base(
                            event.ranges, laser.angles, event.valid, laser.laser_in_base))
                elif isinstance(event, GroundTruth):
                    truth.append((event.stamp, event.base_in_map))
                    view.ground_truth(event.stamp, event.base_in_map)
                elif isinstance(event, (Image, Fixes)):
                    if isinstance(event, Image) and event.stamp - last_image >= image_period:
                        last_image = event.stamp
                        view.image(event.stamp, event.image, detector=detector)
                    outcome = (loc.on_image(event.stamp, event.image) if isinstance(event, Image)
                               else loc.on_fix(event.stamp, event.observations))
                    if outcome is not None:
                        fixes.append(outcome)
                        view.fix(outcome.stamp, outcome.fate, outcome.base_in_map)
        finally:
            bar.close()
            view.close()
    if not times:
        raise InputError(f"{rec.path}: no scan could be localized (read: {read.as_dict()})")
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    times_a, poses_a = np.array(times), np.array(poses)
    write_tum(out_dir / "trajectory.tum", times_a, poses_a,
              header=f"base_link in map from tagloc localize {rec.path.name}; stamps = scan header stamps")
    status = loc.status()
    duration = float(times_a[-1] - times_a[0])
    stats = {
        "recording": str(rec.path),
        "topics": dict(rec.streams),
        "duration_s": duration,
        "scans": len(times),
        "scan_rate_hz": (len(times) - 1) / duration if duration > 0 else None,
        "laser_updates": status.laser_updates,
        "frames": status.frames,
        "fixes": dict(status.fixes),
        "fixes_applied": status.fixes_applied,
        "fix_reasons": dict(sorted(Counter(f"{f.fate}: {f.reason}" for f in fixes if f.reason).items())),
        "drops": {**status.drops, **({"scan_geometry_changed": geometry_drops} if geometry_drops else {})},
        "reader": read.as_dict(),
        "wall_s": wall,
        "cpu_s": cpu,
        "realtime_factor": duration / wall if wall > 0 else None,
        "start": "tracking" if initial_pose is not None else "global",
        "seed": seed,
    }
    if status.tilt is not None:
        stats["camera_tilt"] = tilt_degrees(status.tilt)
    gt = ground_truth if ground_truth is not None else (
        (np.array([t for t, _ in truth]), np.array([p for _, p in truth])) if truth else None)
    if gt is not None:
        stats.update(trajectory_errors(times_a, poses_a, *gt))
    write_text_atomic(out_dir / "stats.json", json.dumps(stats, indent=2) + "\n")
    draw_replay(grid, poses_a, fixes, out_dir / "trajectory.png", truth=None if gt is None else gt[1])
    return ReplayResult(times=times_a, poses=poses_a, fixes=fixes, stats=stats)


def detect_recording(path, camera=None, markers=None, dictionary=None, size: float = 0.20, camera_in_base=None,
                     localizer_config=None, topics=None) -> list[dict]:
    """``tagloc markers detect`` on a recording: one record per frame of its image topic.

    The records are those of :func:`tagloc.markers.files.detect_files`, named ``<path>#<stamp>`` and
    with the frame's ``stamp`` [s]. ``camera`` defaults to the recording's first CameraInfo and
    ``camera_in_base`` to ``/tf_static``, or to the upward default of ``tagloc markers detect`` when the
    recording has no static transform for the camera frame.
    """
    from tagloc.markers.camera import DEFAULT_CAMERA_IN_BASE
    from tagloc.markers.files import detect_frames

    with Recording(path, topics) as rec:
        rec.require("image")
        if camera is None:
            rec.require("camera_info")
            camera = camera_model(next(e for e in rec.events(["camera_info"]) if isinstance(e, CameraInfo)))
        if camera_in_base is None:
            frame = next(e for e in rec.events(["image"])).frame_id
            try:
                camera_in_base = rec.camera_in_base(frame)
            except InputError:
                camera_in_base = DEFAULT_CAMERA_IN_BASE
        frames = ((f"{rec.path}#{e.stamp:.6f}", {"stamp": e.stamp}, lambda e=e: e.image)
                  for e in rec.events(["image"]))
        return detect_frames(frames, camera, markers, dictionary, size, camera_in_base, localizer_config)


def camera_model(info: CameraInfo):
    """The :class:`tagloc.markers.camera.CameraModel` of a recording's CameraInfo."""
    from tagloc.markers.camera import CameraModel

    return CameraModel(width=info.width, height=info.height, K=info.k, dist=info.d,
                       distortion_model=info.distortion_model, name=info.frame_id or "camera")


def tilt_degrees(tilt: dict) -> dict:
    """:attr:`LocalizerStatus.tilt <tagloc.localizer.LocalizerStatus.tilt>` with its angles in degrees (``*_deg``)."""
    out = {}
    for key, value in tilt.items():
        if key in ("segments", "fixes", "flagged"):
            out[key] = value
        elif key == "applied":
            out["applied_deg"] = None if value is None else [math.degrees(v) for v in value]
        else:
            out[f"{key}_deg"] = None if value is None else math.degrees(value)
    return out


def trajectory_errors(times, poses, gt_times, gt_poses, tolerance: float = 0.05) -> dict:
    """Position errors [m] of ``poses`` against ground truth interpolated at ``times``.

    Trajectory stamps farther than ``tolerance`` [s] from any ground-truth stamp are not scored.
    """
    gt_times = np.asarray(gt_times, float)
    gt_poses = np.asarray(gt_poses, float)
    order = np.argsort(gt_times, kind="stable")
    gt_times, gt_poses = gt_times[order], gt_poses[order]
    i = np.clip(np.searchsorted(gt_times, times), 1, len(gt_times) - 1) if len(gt_times) > 1 else None
    if i is None:
        return {"err_scored": 0}
    near = np.minimum(np.abs(gt_times[i] - times), np.abs(gt_times[i - 1] - times)) <= tolerance
    inside = (times >= gt_times[0]) & (times <= gt_times[-1])
    use = near & inside
    if not use.any():
        return {"err_scored": 0}
    t0, t1 = gt_times[i - 1][use], gt_times[i][use]
    f = np.where(t1 > t0, (times[use] - t0) / np.where(t1 > t0, t1 - t0, 1.0), 0.0)
    xy = gt_poses[i - 1][use, :2] + f[:, None] * (gt_poses[i][use, :2] - gt_poses[i - 1][use, :2])
    err = np.hypot(*(poses[use, :2] - xy).T)
    return {"err_mean_m": float(err.mean()), "err_max_m": float(err.max()),
            "err_p95_m": float(np.percentile(err, 95)), "err_scored": int(use.sum())}


def draw_replay(grid, poses, fixes, out: Path, truth=None, dpi: int = 120) -> None:
    """PNG of the map with the trajectory (and ground truth) and the fixes coloured by fate."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


    img = np.where(grid.data < 0, 0.8, 1.0 - grid.data / 100.0)
    xmin, xmax, ymin, ymax = grid.extent
    aspect = (ymax - ymin) / max(xmax - xmin, 1e-9)
    fig, ax = plt.subplots(figsize=(9.0, max(3.0, 9.0 * aspect)))
    ax.imshow(img, cmap="gray", origin="lower", extent=grid.extent, vmin=0, vmax=1, interpolation="nearest")
    if truth is not None and len(truth):
        ax.plot(truth[:, 0], truth[:, 1], color="0.3", lw=1.0, ls="--", label="ground truth")
    ax.plot(poses[:, 0], poses[:, 1], color="tab:blue", lw=1.0, label="estimate")
    for fate, color in FATE_COLORS.items():
        pts = np.array([f.base_in_map[:2] for f in fixes if f.fate == fate and f.base_in_map is not None])
        if len(pts):
            ax.scatter(pts[:, 0], pts[:, 1], s=12, color=color, label=f"fix {fate} ({len(pts)})", zorder=3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    tmp = out.with_name(out.name + ".tmp.png")
    fig.savefig(tmp, dpi=dpi)
    plt.close(fig)
    tmp.replace(out)


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, show: bool):
    if not show:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit="scan", desc="localize", mininterval=0.5)


def summary(stats: dict) -> str:
    """The one-line summary a replay prints at the end."""
    fixes = ", ".join(f"{k} {v}" for k, v in sorted(stats["fixes"].items())) or "none"
    err = f"; error mean {stats['err_mean_m']:.3f} m, max {stats['err_max_m']:.3f} m" if "err_mean_m" in stats else ""
    rtf = stats["realtime_factor"]
    return (f"{stats['scans']} scans, {stats['laser_updates']} laser updates, fixes: {fixes}; "
            f"{stats['duration_s']:.1f} s of data in {stats['wall_s']:.1f} s "
            f"(real-time factor {rtf or float('inf'):.1f}x){err}")


def write_run_bag(run, path: str | Path, fmt: str = "ros1") -> dict[str, int]:
    """Write a simulator run (:class:`tagloc.sim.log.RunLog`) as a recording; returns the messages per topic.

    Topics: ``/scan`` (no return = +inf, REP 117), ``/odom`` and ``/tf`` (odom → base_link),
    ``/tf_static`` (base_link → laser, base_link → camera), ``/base_pose_ground_truth`` (map →
    base_link), and with a camera ``/camera/image_raw`` (mono8) and ``/camera/camera_info``. The
    messages are written in stamp order.
    """
    from tagloc.markers.camera import camera_preset

    items: list[tuple[float, int, str, int]] = []
    for k, t in enumerate(run.odom["stamp"]):
        items.append((float(t), 0, "odom", k))
    for k, t in enumerate(run.ground_truth["stamp"]):
        items.append((float(t), 1, "truth", k))
    scans = run.scans
    if scans is not None:
        items += [(float(t), 2, "scan", k) for k, t in enumerate(scans["stamp"])]
    cam = run.meta.get("camera") if run.camera is not None else None
    if cam is not None:
        model = camera_preset(cam["camera"])
        items += [(float(t), 3, "image", k) for k, t in enumerate(run.camera["stamp"])]
    items.sort()
    if not items:
        raise InputError(f"{run.path}: the run has no messages")
    with atomic_path(path) as tmp, RecordingWriter(tmp, fmt) as w:
        static = []
        if scans is not None:
            static.append(("base_link", "laser", transform_from_se2(scans["laser_in_base"])))
        if cam is not None:
            static.append(("base_link", "camera", transform_from_xyzrpy(*cam["camera_in_base"])))
        if static:
            w.tf(items[0][0], static, topic="/tf_static")
        for stamp, _, kind, k in items:
            if kind == "odom":
                pose_k = run.odom["base_in_odom"][k]
                w.odom(stamp, pose_k)
                w.tf(stamp, [("odom", "base_link", transform_from_se2(pose_k))])
            elif kind == "truth":
                w.odom(stamp, run.ground_truth["base_in_map"][k], topic="/base_pose_ground_truth", frame_id="map")
            elif kind == "scan":
                w.scan(stamp, scans["ranges"][k], float(scans["angle_min"]), float(scans["angle_increment"]),
                       float(scans["range_min"]), float(scans["range_max"]))
            else:
                w.camera_info(stamp, model)
                w.image(stamp, run.camera_frame(k))
        return dict(w.counts)



def cut_recording(path: str | Path, out: str | Path, start_s: float, end_s: float, topics=None) -> int:
    """Write the scans and odometry of ``path`` between ``start_s`` and ``end_s`` [s after its first scan or
    odometry stamp] as a ROS 1 bag ``out``, with the laser's static transform; returns the scans written.

    A window of a long log, to tune on one part and check on another (``benchmarks/tune_log.py``).
    """
    if not 0.0 <= start_s < end_s:
        raise InputError(f"window [{start_s}, {end_s}] s: need 0 <= start < end")
    scans = 0
    with Recording(path, topics) as rec, RecordingWriter(out, "ros1") as w:
        rec.require("scan", "odom")
        first = None
        for e in rec.events(["scan", "odom"]):
            first = e.stamp if first is None else first
            if e.stamp - first > end_s:
                break
            if e.stamp - first < start_s:
                continue
            if isinstance(e, Scan):
                if not scans:
                    w.tf(e.stamp, [("base_link", e.frame_id, transform_from_se2(rec.laser_in_base(e.frame_id)))],
                         topic="/tf_static")
                scans += 1
                w.scan(e.stamp, e.ranges, e.angle_min, e.angle_increment, e.range_min, e.range_max,
                       frame_id=e.frame_id)
            else:
                w.odom(e.stamp, e.base_in_odom)
    return scans
