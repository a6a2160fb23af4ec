"""The Localizer's online camera-tilt estimate on recorded drives (docs/survey.md, "The extrinsic in localization").

    python benchmarks/tilt_online.py RUN.bag [RUN.bag ...] --map cedri.yaml --true-tilt 0 1 \
        --config cedri_tracking.yaml --out results.json [--cache DIR]

Each recording (``tagloc simulate --bag``, a camera with a tilt the Localizer is not told about)
is replayed through :class:`tagloc.Localizer` as ``tagloc localize`` does (odometry, scans with
their odometry, every image's detections, the first ground-truth pose as the initial pose), four
times: the configured mount untilted (``uncorrected``), the true tilt configured (``true``), the
untilted mount with the online estimate on (``estimate``: flag and estimate, nothing applied) and
with ``apply`` (``estimated``: the fixes are solved with the estimate once it is precise), and
the estimate of ``estimate`` configured as the mount from the start (``configured``: the next
drive, after the tilt was estimated on this one). It
prints and writes, per recording and variant, the mean / max position error against the ground
truth and the tilt estimate. The images are detected once (cached with ``--cache``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import pickle
from pathlib import Path

import numpy as np

from tagloc.atomic import write_text_atomic
from tagloc.experiments.recordings import camera_model, tilt_degrees, trajectory_errors
from tagloc.geometry import compose
from tagloc.io.recordings import CameraInfo, GroundTruth, Image, Odom, Recording, Scan
from tagloc.localizer import LaserSpec, Localizer, LocalizerConfig
from tagloc.maps import load_map
from tagloc.markers.database import load_marker_db
from tagloc.markers.detection import MarkerDetector

VARIANTS = ("uncorrected", "true", "estimate", "estimated", "configured")


def load_events(path: Path, cfg: LocalizerConfig, markers, cache: Path | None):
    """The recording's events with each image replaced by its detections, and its laser and camera."""
    cached = None if cache is None else cache / f"{path.name}.pickle"
    if cached is not None and cached.exists():
        return pickle.loads(cached.read_bytes())
    with Recording(path) as rec:
        first = next(e for e in rec.events(["scan"]) if isinstance(e, Scan))
        laser = LaserSpec(first.angles, first.range_min, first.range_max,
                          laser_in_base=tuple(rec.laser_in_base(first.frame_id)))
        camera = camera_model(next(e for e in rec.events(["camera_info"]) if isinstance(e, CameraInfo)))
        detector = MarkerDetector(dataclasses.replace(cfg.detector, dictionary=markers.dictionaries[0]), camera)
        events = []
        for e in rec.replay(["scan", "odom", "ground_truth", "image"]):
            if isinstance(e, Odom):
                events.append(("odom", e.stamp, np.asarray(e.base_in_odom)))
            elif isinstance(e, Scan):
                events.append(("scan", e.stamp, (np.asarray(e.ranges), np.asarray(e.base_in_odom))))
            elif isinstance(e, GroundTruth):
                events.append(("truth", e.stamp, np.asarray(e.base_in_map)))
            elif isinstance(e, Image):
                events.append(("image", e.stamp, detector.detect(e.image)))
    out = (events, laser, camera)
    if cached is not None:
        cache.mkdir(parents=True, exist_ok=True)
        cached.write_bytes(pickle.dumps(out))
    return out


def replay(events, laser, camera, grid, markers, cfg: LocalizerConfig, mount, seed: int = 0) -> dict:
    """One replay; the trajectory's errors against the truth and the Localizer's tilt status."""
    loc = Localizer(cfg, grid, laser, markers=markers, camera=camera, camera_in_base=mount,
                    rng=np.random.default_rng(seed))
    truth = [(t, p) for kind, t, p in events if kind == "truth"]
    start = truth[0][1]
    a = cfg.amcl
    times, poses, posed = [], [], False
    for kind, t, value in events:
        if kind == "odom":
            loc.on_odom(t, value)
            if not posed:
                loc.set_pose(start, np.diag([a.initial_cov_xx, a.initial_cov_yy, a.initial_cov_aa]), stamp=t)
                posed = True
        elif kind == "scan":
            loc.on_scan(t, value[0], base_in_odom=value[1])
            times.append(t)
            poses.append(compose(loc.odom_in_map(), value[1]))
        elif kind == "image":
            loc.on_detections(t, value)
    gt_t = np.array([t for t, _ in truth])
    gt_p = np.array([p for _, p in truth])
    out = trajectory_errors(np.array(times), np.array(poses), gt_t, gt_p)
    status = loc.status()
    out["fixes"] = dict(status.fixes)
    if status.tilt is not None:
        out["camera_tilt"] = tilt_degrees(status.tilt)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("recordings", nargs="+", type=Path)
    p.add_argument("--map", type=Path, required=True)
    p.add_argument("--markers", default="cedri")
    p.add_argument("--config", type=Path, help="localizer YAML (its tilt_estimation section is overridden)")
    p.add_argument("--mount", type=float, nargs=3, default=(0.0, 0.0, 0.3), help="camera x y z in base_link [m]")
    p.add_argument("--true-tilt", type=float, nargs=2, required=True, metavar=("ROLL", "PITCH"),
                   help="the recordings' true camera roll and pitch [deg]")
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    p.add_argument("--window", type=float, help="tilt_estimation.window [m]")
    p.add_argument("--min-heading-change", type=float, help="tilt_estimation.min_heading_change [deg]")
    p.add_argument("--cache", type=Path, help="folder for the detections of each recording")
    p.add_argument("--out", type=Path, required=True, help="results JSON")
    args = p.parse_args(argv)

    base = LocalizerConfig.from_yaml(args.config) if args.config else LocalizerConfig()
    tilt = dict(enabled=True)
    if args.window is not None:
        tilt["window"] = args.window
    if args.min_heading_change is not None:
        tilt["min_heading_change"] = math.radians(args.min_heading_change)
    tilt_cfg = dataclasses.replace(base.tilt_estimation, **tilt)
    configs = {
        "uncorrected": dataclasses.replace(base, tilt_estimation=dataclasses.replace(tilt_cfg, enabled=False)),
        "true": dataclasses.replace(base, tilt_estimation=tilt_cfg),
        "estimate": dataclasses.replace(base, tilt_estimation=tilt_cfg),
        "estimated": dataclasses.replace(base, tilt_estimation=dataclasses.replace(tilt_cfg, apply=True)),
        "configured": dataclasses.replace(base, tilt_estimation=tilt_cfg),
    }
    grid = load_map(args.map)
    markers = load_marker_db(args.markers)
    untilted = (*args.mount, 0.0, 0.0, 0.0)
    true = (*args.mount, math.radians(args.true_tilt[0]), math.radians(args.true_tilt[1]), 0.0)
    results = {}
    for path in args.recordings:
        events, laser, camera = load_events(path, base, markers, args.cache)
        results[path.name] = {}
        for name in args.variants:
            mount = true if name == "true" else untilted
            if name == "configured":
                est = results[path.name].get("estimate", {}).get("camera_tilt", {})
                if est.get("roll_deg") is None:
                    continue
                mount = (*args.mount, math.radians(est["roll_deg"]), math.radians(est["pitch_deg"]), 0.0)
            r = replay(events, laser, camera, grid, markers, configs[name], mount)
            results[path.name][name] = r
            tilt_txt = ""
            if "camera_tilt" in r:
                c = r["camera_tilt"]
                if c["roll_deg"] is not None:
                    tilt_txt = (f"  tilt {c['roll_deg']:.3f} / {c['pitch_deg']:.3f} deg "
                                f"(std {c['std_roll_deg']:.3f} / {c['std_pitch_deg']:.3f}), {c['segments']} segments, "
                                f"{c['fixes']} fixes, flagged {c['flagged']}, applied {c['applied_deg']}")
            print(f"{path.name:24s} {name:12s} {1000 * r['err_mean_m']:6.1f} / {1000 * r['err_max_m']:6.1f} mm"
                  f"{tilt_txt}", flush=True)
    write_text_atomic(args.out, json.dumps({"true_tilt_deg": list(args.true_tilt), "results": results}, indent=1)
                      + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
