"""Robot-pose accuracy from one ceiling marker: planar vs IPPE, with and without a known camera tilt.

Renders 640×480 images of CeDRI marker 1 (3, 0, 2.5 m) from random poses with the marker within
28° of the optical axis, localizes with both solvers and prints/saves position and yaw errors.

    PYTHONPATH=src python benchmarks/markers_accuracy.py --out markers_accuracy.json
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from tagloc.atomic import write_text_atomic
from tagloc.geometry import wrap_angle
from tagloc.markers.database import load_marker_db
from tagloc.markers.detection import DetectorConfig, MarkerDetector
from tagloc.markers.localize import MarkerLocalizer, MarkerLocalizerConfig
from tagloc.sim.camera import CeilingCamera, CeilingCameraConfig

UPRIGHT = (0.0, 0.0, 0.3, 0.0, 0.0, 0.0)
TILTED = (0.0, 0.0, 0.3, math.radians(1.0), 0.0, 0.0)
CASES = {
    "plain": (CeilingCameraConfig(), UPRIGHT),
    "realistic, 1 deg tilt, calibrated": (CeilingCameraConfig.realistic(camera_in_base=TILTED), TILTED),
    "realistic, 1 deg tilt, unknown": (CeilingCameraConfig.realistic(camera_in_base=TILTED), UPRIGHT),
}


def run_case(config, solver_camera_in_base, solver, frames, seed):
    db = load_marker_db("cedri")
    cam = CeilingCamera(config, markers=db)
    loc = MarkerLocalizer(
        MarkerLocalizerConfig(solver=solver, combine="closest"),
        cam.camera,
        solver_camera_in_base,
        db,
        MarkerDetector(DetectorConfig(), cam.camera),
    )
    rng = np.random.default_rng(seed)
    pos, yaw = [], []
    for _ in range(frames):
        r = 2.2 * math.tan(math.radians(rng.uniform(0, 28)))
        a = rng.uniform(-np.pi, np.pi)
        base = np.array([3 + r * np.cos(a), r * np.sin(a), rng.uniform(-np.pi, np.pi)])
        _, fix = loc.locate(cam.render(base, rng))
        if fix is not None:
            pos.append(np.linalg.norm(fix.base_in_map[:2] - base[:2]))
            yaw.append(abs(wrap_angle(fix.base_in_map[2] - base[2])))
    p, y = np.array(pos) * 1e3, np.degrees(yaw)
    return {
        "fixes": len(p),
        "pos_med_mm": float(np.median(p)),
        "pos_p95_mm": float(np.percentile(p, 95)),
        "pos_max_mm": float(p.max()),
        "yaw_med_deg": float(np.median(y)),
        "yaw_max_deg": float(y.max()),
        "rejections": dict(loc.rejections),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", help="write the results as JSON")
    args = parser.parse_args()
    results = []
    for name, (config, solver_cib) in CASES.items():
        for solver in ("planar", "ippe"):
            row = {"case": name, "solver": solver, **run_case(config, solver_cib, solver, args.frames, args.seed)}
            results.append(row)
            print(
                f"{name:36s} {solver:6s} n={row['fixes']:3d}  pos median {row['pos_med_mm']:7.2f}  "
                f"p95 {row['pos_p95_mm']:7.2f}  max {row['pos_max_mm']:7.2f} mm  yaw max {row['yaw_max_deg']:.3f} deg"
            )
    if args.out:
        write_text_atomic(args.out, json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
