"""Marker benchmark: detection + pose time and accuracy on rendered ceiling images.

Scenes have 0, 1 or 3 markers in view (a small 3-marker layout 0.6 m apart; the CeDRI markers are
too far apart to share one view), at 640×480 and 1920×1080. Modes:

- ``full``: the whole image goes to the detector;
- ``predicted``: the detector only sees boxes around the marker positions predicted from a pose
  prior (the filter's estimate; here the true pose disturbed by 5 cm and 2°) with
  :meth:`~tagloc.markers.localize.MarkerLocalizer.predict_rois`, and the corners are refined at
  full resolution. The prediction is part of the timed work.

Each is timed with ``cv2.setNumThreads(1)`` and with OpenCV's default thread count. Times are
wall-clock (``perf_counter``); single-thread runs also record the thread's CPU time, which is
less sensitive to other processes on the machine.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import cv2
import numpy as np

from tagloc.geometry import wrap_angle
from tagloc.markers.database import Marker, MarkerDatabase
from tagloc.markers.detection import DetectorConfig, MarkerDetector
from tagloc.markers.localize import MarkerLocalizer, MarkerLocalizerConfig


@dataclass(frozen=True)
class BenchConfig:
    """What to run: cameras, marker counts, frames per case and noise level."""

    cameras: tuple = ("d435i_480", "d435i_1080")
    markers: tuple = (0, 1, 3)
    frames: int = 40
    realistic: bool = False
    prior_error_xy: float = 0.05
    prior_error_yaw: float = math.radians(2.0)


def bench_database() -> MarkerDatabase:
    """The benchmark's ceiling: one marker alone at x = 0 and three markers 0.6 m apart at x = 10 m."""
    return MarkerDatabase(
        [Marker(0, 0.0, 0.0, 2.5), Marker(1, 10.0, -0.3, 2.5), Marker(2, 10.3, 0.25, 2.5), Marker(3, 9.7, 0.3, 2.5)],
        "bench",
    )


_SCENE_CENTRE = {0: (-20.0, 0.0), 1: (0.0, 0.0), 3: (10.0, 0.0)}


def _stats(values) -> tuple[float, float]:
    a = np.asarray(values, float) * 1e3
    return float(np.median(a)), float(np.percentile(a, 95))


def run_benchmark(config: BenchConfig, rng: np.random.Generator, progress=None) -> dict:
    """Run the benchmark; returns ``{"summary": [...], "accuracy": [...], "config": {...}}``.

    ``summary`` rows: ``width, height, markers, mode, threads, time_med_ms, time_p95_ms``, the mean
    number of markers detected per frame, and the CPU time with one thread. ``accuracy`` rows:
    position/yaw errors per solver and combination.
    """
    from tagloc.sim.camera import CeilingCamera, CeilingCameraConfig

    db = bench_database()
    default_threads = cv2.getNumThreads()
    summary, accuracy = [], []
    for cam_name in config.cameras:
        sim_cfg = (
            CeilingCameraConfig.realistic(camera=cam_name) if config.realistic else CeilingCameraConfig(camera=cam_name)
        )
        sim = CeilingCamera(sim_cfg, markers=db)
        detector = MarkerDetector(DetectorConfig(), sim.camera)
        localizers = {
            (solver, combine): MarkerLocalizer(
                MarkerLocalizerConfig(solver=solver, combine=combine), sim.camera, sim_cfg.camera_in_base, db, detector
            )
            for solver in ("planar", "ippe")
            for combine in ("fused", "closest")
        }
        timing_loc = localizers[("planar", "fused")]
        for n_markers in config.markers:
            cx, cy = _SCENE_CENTRE[n_markers]
            frames = []
            while len(frames) < config.frames:
                base = np.array([cx + rng.uniform(-0.1, 0.1), cy + rng.uniform(-0.1, 0.1), rng.uniform(-np.pi, np.pi)])
                if len(sim.expected_corners(base)) != n_markers:
                    continue
                prior = base + np.r_[rng.normal(0, config.prior_error_xy, 2), rng.normal(0, config.prior_error_yaw)]
                frames.append((base, sim.render(base, rng), prior))
            for threads in (1, default_threads):
                cv2.setNumThreads(threads)
                for mode in ("full", "predicted"):
                    wall, cpu, found = [], [], []
                    for _, img, prior in frames:
                        t0, c0 = time.perf_counter(), time.thread_time()
                        if mode == "full":
                            dets = detector.detect(img)
                        else:
                            rois = timing_loc.predict_rois(prior, config.prior_error_xy, config.prior_error_yaw)
                            dets = detector.detect_in_rois(img, rois)
                        timing_loc.observe(dets)
                        wall.append(time.perf_counter() - t0)
                        found.append(len(dets))
                        cpu.append(time.thread_time() - c0)
                    med, p95 = _stats(wall)
                    row = dict(
                        width=sim.camera.width,
                        height=sim.camera.height,
                        markers=n_markers,
                        mode=mode,
                        threads=threads,
                        time_med_ms=round(med, 3),
                        time_p95_ms=round(p95, 3),
                        detections_mean=round(float(np.mean(found)), 3),
                    )
                    if threads == 1:
                        cmed, cp95 = _stats(cpu)
                        row.update(cpu_med_ms=round(cmed, 3), cpu_p95_ms=round(cp95, 3))
                    summary.append(row)
                    if progress is not None:
                        progress(row)
            cv2.setNumThreads(default_threads)
            if n_markers == 0:
                continue
            for (solver, combine), loc in localizers.items():
                if combine == "closest" and n_markers == 1:
                    continue
                pos, yaw = [], []
                for base, img, _ in frames:
                    _, fix = loc.locate(img)
                    if fix is None:
                        continue
                    pos.append(float(np.linalg.norm(fix.base_in_map[:2] - base[:2])))
                    yaw.append(abs(float(wrap_angle(fix.base_in_map[2] - base[2]))))
                p, y = np.array(pos) * 1e3, np.degrees(yaw)
                accuracy.append(
                    dict(
                        width=sim.camera.width,
                        height=sim.camera.height,
                        markers=n_markers,
                        solver=solver,
                        combine=combine,
                        fixes=len(p),
                        frames=len(frames),
                        pos_med_mm=round(float(np.median(p)), 3) if len(p) else None,
                        pos_p95_mm=round(float(np.percentile(p, 95)), 3) if len(p) else None,
                        pos_max_mm=round(float(p.max()), 3) if len(p) else None,
                        yaw_med_deg=round(float(np.median(y)), 4) if len(y) else None,
                        yaw_max_deg=round(float(y.max()), 4) if len(y) else None,
                        rejections=dict(loc.rejections),
                    )
                )
    return {
        "config": {
            "cameras": list(config.cameras),
            "frames": config.frames,
            "realistic": config.realistic,
            "default_threads": default_threads,
        },
        "summary": summary,
        "accuracy": accuracy,
    }
