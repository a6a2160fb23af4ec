"""Detection + pose time for one marker in view: minimum and median of repeated runs.

Less sensitive to a loaded machine than ``tagloc bench markers`` (which times 40 different frames
once each): the same frame is processed 60 times and the minimum is reported beside the median.

    PYTHONPATH=src python benchmarks/markers_speed.py
"""

from __future__ import annotations

import timeit

import cv2
import numpy as np

from tagloc.bench.markers import bench_database
from tagloc.markers.detection import DetectorConfig, MarkerDetector
from tagloc.markers.localize import MarkerLocalizer, MarkerLocalizerConfig
from tagloc.sim.camera import CeilingCamera, CeilingCameraConfig


def time_camera(camera: str, db, repeat: int = 60) -> dict[str, np.ndarray]:
    """Times [ms] of ``repeat`` runs of each case on one rendered frame of ``camera``."""
    cfg = CeilingCameraConfig(camera=camera)
    sim = CeilingCamera(cfg, db)
    det = MarkerDetector(DetectorConfig(), sim.camera)
    loc = MarkerLocalizer(MarkerLocalizerConfig(), sim.camera, cfg.camera_in_base, db, det)
    base = np.array([0.03, 0.02, 0.5])
    img = sim.render(base, np.random.default_rng(0))
    prior = base + [0.03, -0.02, 0.01]

    def full():
        loc.observe(det.detect(img))

    def predicted(std_xy, std_yaw):
        loc.observe(det.detect_in_rois(img, loc.predict_rois(prior, std_xy, std_yaw)))

    cases = {
        "full": full,
        "predicted, prior 5 cm / 2 deg": lambda: predicted(0.05, np.radians(2.0)),
        "predicted, prior 2 cm / 1 deg": lambda: predicted(0.02, np.radians(1.0)),
    }
    out = {}
    for name, fn in cases.items():
        fn()
        out[name] = np.array(timeit.repeat(fn, number=1, repeat=repeat)) * 1e3
    return out


def main() -> None:
    db = bench_database()
    default_threads = cv2.getNumThreads()
    for threads in (1, default_threads):
        cv2.setNumThreads(threads)
        for camera in ("d435i_480", "d435i_1080"):
            for name, t in time_camera(camera, db).items():
                print(f"threads={threads} {camera:10s} {name:30s} min {t.min():6.2f} ms  median {np.median(t):6.2f} ms")
    cv2.setNumThreads(default_threads)


if __name__ == "__main__":
    main()
