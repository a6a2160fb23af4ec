"""Scenario E1 (8 people walking the hallways) driven by pure pursuit and by the navigation stack.

Runs ``tagloc experiment --scenarios E1 --drive D --pedestrians P`` for each mode ``D:P`` of
``--modes`` (default ``graph:blind,nav:blind,nav:reactive``) on the same routes and seeds
(ground-truth map, steering from the Localizer's estimate), then writes one JSON with a summary per
mode and a figure of the ground-truth paths of route 2.

    python benchmarks/nav_e1.py [--routes 1,2,3] [--seeds 3] [--workers 2] [--modes ...] --work runs/nav_e1 \
        --json docs/results/nav_e1.json --figure docs/img/nav_e1.png [--reuse]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from tagloc.experiments.experiment import run_experiment
from tagloc.experiments.plots import draw_drive_comparison
from tagloc.experiments.runner import cedri_world
from tagloc.experiments.scenarios import SCENARIOS, parse_routes


def summarise(runs: list[dict]) -> dict:
    """Per-mode figures over runs: rates, contacts, clearances, times, localization error."""
    def med(key):
        vals = [r[key] for r in runs if r.get(key) is not None]
        return float(np.median(vals)) if vals else None

    out = {
        "runs": len(runs),
        "goal_reached_rate": float(np.mean([r["goal_reached"] for r in runs])),
        "static_collision_rate": float(np.mean([r["collision"] for r in runs])),
        "person_contacts": int(sum(r["person_contacts"] for r in runs)),
        "person_contacts_moving": int(sum(r["person_contacts_moving"] for r in runs)),
        "person_contacts_by_robot": int(sum(r["person_contacts_by_robot"] for r in runs)),
        # The hit: the footprint touched a person, whatever moved; and those with the robot moving.
        "person_contact_rate": float(np.mean([r["person_contacts"] > 0 for r in runs])),
        "person_contact_moving_rate": float(np.mean([r["person_contacts_moving"] > 0 for r in runs])),
        "person_contacts_moving_per_min": float(60.0 * sum(r["person_contacts_moving"] for r in runs)
                                                / sum(r["duration_s"] for r in runs)),
        "min_clearance_m": float(min(r["min_clearance_m"] for r in runs)),
        "min_clearance_median_m": med("min_clearance_m"),
        "min_people_clearance_median_m": med("min_people_clearance_m"),
        "duration_median_s": med("duration_s"),
        "path_ratio_median": float(np.median([r["path_length_m"] / r["route_length_m"] for r in runs])),
        "err_mean_m": float(np.mean([r["err_mean_m"] for r in runs])),
    }
    if runs and "recoveries" in runs[0]:
        out.update({"recoveries": int(sum(r["recoveries"] for r in runs)),
                    "local_step_ms_median": med("local_step_ms_median"),
                    "costmap_update_ms_median": med("costmap_update_ms_median")})
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--routes", default="1,2,3")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="local Dask workers")
    p.add_argument("--work", required=True, help="directory for the two experiments")
    p.add_argument("--json", required=True)
    p.add_argument("--figure", required=True)
    p.add_argument("--modes", default="graph:blind,nav:blind,nav:reactive",
                   help="comma-separated DRIVE:PEDESTRIANS (graph|nav : blind|reactive)")
    p.add_argument("--reuse", action="store_true", help="reuse a mode's results.json already in --work")
    args = p.parse_args()
    routes = parse_routes(args.routes)
    modes = [tuple(m.split(":")) for m in args.modes.split(",") if m]
    if any(len(m) != 2 or m[0] not in ("graph", "nav") or m[1] not in ("blind", "reactive") for m in modes):
        p.error(f"--modes expects DRIVE:PEDESTRIANS pairs, got {args.modes!r}")
    work = Path(args.work)
    results, paths = {}, {}
    for drive, pedestrians in modes:
        name = f"{drive}:{pedestrians}"
        out = work / f"{drive}_{pedestrians}"
        if args.reuse and (out / "results.json").exists():
            res = json.loads((out / "results.json").read_text())
        else:
            res = run_experiment([SCENARIOS["E1"]], routes, args.seeds, out, drive=drive, pedestrians=pedestrians,
                                 map_path=None, workers=args.workers, force=True, progress=False)
        results[name] = res["runs"]
        paths[name] = [np.load(out / "traces" / f"E1_r2_s{s}.npz")["gt"][:, :2]
                       for s in range(args.seeds) if 2 in routes]
    summary = {drive: summarise(runs) for drive, runs in results.items()}
    doc = {"scenario": "E1", "people": SCENARIOS["E1"].people, "routes": routes, "seeds": args.seeds,
           "map": "gt", "steer_from": "estimate", "summary": summary,
           "runs": {d: [{k: r[k] for k in ("route", "seed", "goal_reached", "collision", "person_contacts",
                                            "person_contacts_moving", "person_contacts_by_robot",
                                            "min_clearance_m", "min_people_clearance_m",
                                            "duration_s", "path_length_m", "err_mean_m")} for r in runs]
                    for d, runs in results.items()}}
    target = Path(args.json)
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile("w", dir=target.parent, delete=False, suffix=".tmp") as f:
        json.dump(doc, f, indent=1, sort_keys=True)
    os.replace(f.name, target)
    if any(paths.values()):
        draw_drive_comparison(cedri_world(), paths, "E1 (8 people), route 2: ground-truth paths by mode",
                              Path(args.figure))
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
