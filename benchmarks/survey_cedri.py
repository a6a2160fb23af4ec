"""The issue-13 measurement: survey CeDRI's markers from one mapping drive, then localize with them.

    tagloc simulate --route mapping --camera-config CAM.yaml --out RUN      # a tilted, realistic camera
    tagloc map RUN --out SLAM                                               # its SLAM trajectory
    python benchmarks/survey_cedri.py RUN --slam SLAM/trajectory.tum --out survey/ \
        [--anchors 0 19] [--routes 1 2 3] [--localize truth slam_anchored]
    # with the markers in the SLAM graph (tagloc map --markers first, or anchored on --anchor markers):
    python benchmarks/survey_cedri.py RUN --graph GRAPH --graph-anchored GRAPH_A --out survey/ \
        --localize graph graph_anchored

Surveys: robot poses from the simulator's truth and, with ``--slam``, from the SLAM trajectory,
with the first marker seen as the origin; with ``--anchors``, also from the SLAM trajectory with
those markers' true poses (Table 4.1, as if measured by hand) as anchors. ``--graph`` and
``--graph-anchored`` are ``tagloc map`` folders (or their trajectories) of SLAM with the markers in
its graph, already in the marker frame (the first marker seen as the origin, or anchored on
hand-measured markers): surveyed in the poses' frame, with no rigid move afterwards (``graph``,
``graph_anchored``); from a folder, the graph's marginal covariances are the poses' share of the
survey's covariance. For each it prints per
marker the position and yaw error against the markers the simulator placed, and the fitted camera
tilt against the run's true one. Then it runs scenario S2+ on each route with the true database
and with each surveyed database named in ``--localize``, and compares the mean errors. Writes
``survey_<name>.yaml``, ``survey_cedri.png`` (the docs figure) and ``results.json`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from tagloc.atomic import write_text_atomic
from tagloc.experiments.plots import draw_survey
from tagloc.experiments.runner import RunSpec, run_one
from tagloc.experiments.scenarios import SCENARIOS
from tagloc.experiments.survey import run_truth, survey_run, truth_errors, write_survey
from tagloc.sim.world import load_world


def survey_table(run: Path, name: str, poses: str, out: Path, anchors=None, origin: str = "first") -> dict:
    t0 = time.perf_counter()
    truth = run_truth(run)
    rs = survey_run(run, poses=poses, origin=origin, anchors={i: truth[i] for i in anchors or ()})
    wall = time.perf_counter() - t0
    path = out / f"survey_{name}.yaml"
    write_survey(rs, path)
    rows = truth_errors(rs.result, truth)
    meta = json.loads((run / "meta.json").read_text())
    true_tilt = np.degrees(meta["camera"]["camera_in_base"][3:5])
    fitted = np.degrees(rs.result.camera_in_base[3:5])
    frame = anchors or ("none (the poses' frame)" if origin == "poses" else "none (first marker seen is the origin)")
    print(f"\n== {name}: poses {poses}, anchors {frame}")
    print(f"{rs.result.sightings} sightings, RMS {rs.result.rms_px:.3f} px, {wall:.0f} s")
    print(f"camera tilt roll/pitch: fitted {fitted[0]:.3f} / {fitted[1]:.3f} deg, "
          f"true {true_tilt[0]:.3f} / {true_tilt[1]:.3f} deg")
    print("| id | sightings | xy error [mm] | z error [mm] | yaw error [deg] | 1-sigma xy [mm] |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['id']} | {r['sightings']} | {1000 * r['xy']:.1f} | {1000 * r['z']:.1f} | "
              f"{math.degrees(r['yaw']):.3f} | {1000 * r['std_xy']:.2f} |")
    worst_xy = max(r["xy"] for r in rows)
    worst_yaw = max(abs(r["yaw"]) for r in rows)
    print(f"worst: {1000 * worst_xy:.1f} mm, {math.degrees(worst_yaw):.3f} deg")
    return rs.result, {
        "name": name,
        "poses": str(poses),
        "anchors": list(anchors or ()),
        "database": str(path),
        "sightings": rs.result.sightings,
        "rms_px": rs.result.rms_px,
        "tilt_fitted_deg": fitted.tolist(),
        "tilt_true_deg": true_tilt.tolist(),
        "worst_xy_m": worst_xy,
        "worst_yaw_deg": math.degrees(worst_yaw),
        "markers": rows,
        "wall_s": wall,
    }


def localization(databases: dict, routes, seed: int) -> dict:
    """S2+ on each route with each database (name -> file; None: the world's true markers)."""
    s2 = SCENARIOS["S2+"]
    out = {}
    for route in routes:
        for label, markers in databases.items():
            record, _ = run_one(RunSpec(s2, route, seed, markers_path=markers))
            out[f"r{route}_{label}"] = {k: record[k] for k in ("err_mean_m", "err_max_m", "goal_reached")}
            print(f"S2+ route {route} {label:8s}: mean {record['err_mean_m']:.4f} m, "
                  f"max {record['err_max_m']:.4f} m")
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path)
    p.add_argument("--slam", help="SLAM trajectory (TUM) of the run")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--anchors", type=int, nargs="*", default=[], help="anchor marker ids for the SLAM survey")
    p.add_argument("--graph", help="tagloc map folder (or its TUM trajectory) of SLAM with the markers in the graph, "
                   "first marker = origin")
    p.add_argument("--graph-anchored", help="tagloc map folder (or its TUM trajectory) of SLAM with the markers in "
                   "the graph, anchored")
    p.add_argument("--routes", type=int, nargs="*", default=[1, 2, 3])
    p.add_argument("--localize", nargs="*", default=["truth"], help="surveys to run S2+ with")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--png", type=Path, help="figure path (default OUT/survey_cedri.png), written atomically")
    p.add_argument("--draw", nargs="*", help="surveys to draw (default all; the figure has three colours)")
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    done = [survey_table(args.run, "truth", "truth", args.out)]
    if args.slam:
        done.append(survey_table(args.run, "slam", args.slam, args.out))
        if args.anchors:
            done.append(survey_table(args.run, "slam_anchored", args.slam, args.out, args.anchors))
    for name, traj in (("graph", args.graph), ("graph_anchored", args.graph_anchored)):
        if traj:
            done.append(survey_table(args.run, name, traj, args.out, origin="poses"))
    surveys = [d for _, d in done]
    shown = {d["name"]: r for r, d in done if d["name"] in args.draw} if args.draw else {d["name"]: r for r, d in done}
    draw_survey(load_world("cedri"), shown, args.png or args.out / "survey_cedri.png")
    results = {"run": str(args.run), "surveys": surveys}
    databases = {"true": None, **{s["name"]: s["database"] for s in surveys if s["name"] in args.localize}}
    if args.routes:
        results["localization"] = localization(databases, args.routes, args.seed)
    write_text_atomic(args.out / "results.json", json.dumps(results, indent=1, default=float) + "\n")


if __name__ == "__main__":
    main()
