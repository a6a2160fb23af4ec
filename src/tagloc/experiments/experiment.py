"""Many runs: scenarios × routes × seeds, in parallel, with the outputs under one directory.

Layout of ``--out DIR``:

- ``results.json``: ``summary`` (one record per scenario and route, aggregated over seeds),
  ``runs`` (one record per run), ``gains``, ``setup`` (what was run), and ``interrupted``.
- ``runs/<scenario>_r<route>_s<seed>.json``: each run's record, written as soon as it ends, so
  that an interrupted experiment keeps what it finished.
- ``traj/<scenario>_r<route>_s<seed>_{est,gt}.tum``: trajectories in TUM format (10 Hz).
- ``traces/<scenario>_r<route>_s<seed>.npz``: the same at full precision, plus the marker fixes.
- ``report.md`` and ``figures/*.png``: written by :mod:`tagloc.experiments.report`.

Nothing in ``results.json`` depends on the wall clock, so the same seeds give the same file.
"""

from __future__ import annotations

import json
import multiprocessing
import shutil
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np

from tagloc.errors import ConfigError
from tagloc.experiments.metrics import aggregate, gain
from tagloc.experiments.runner import RunSpec, run_one
from tagloc.experiments.scenarios import SCENARIOS, Scenario
from tagloc.io.tum import write_tum

#: (markers, AMCL-only) pairs whose Gain (eq. 6.1) is reported.
GAIN_PAIRS = (
    ("S2", "S1"), ("S4", "S3"), ("S2+", "S1"), ("S4+", "S3"),
    ("E1", "E1-amcl"), ("E2", "E2-amcl"), ("E3", "E3-amcl"), ("E4", "E4-amcl"), ("E5", "E5-amcl"),
)


#: The mapping run behind ``--map slam``: the simulator's coverage tour, with the camera on.
MAPPING_SEED = 0
SLAM_PRESET = "sim"


def build_slam_map(out: Path, progress: bool = True) -> tuple[Path, dict]:
    """Map the simulated CeDRI hallways as the dissertation did, from the robot's own sensors.

    Simulates the ``mapping`` route (seed :data:`MAPPING_SEED`, LiDAR, odometry and the ceiling
    camera) into ``out/mapping_run``, runs ``tagloc map`` on it (preset :data:`SLAM_PRESET`) into
    ``out/slam_map``, which aligns the map to the marker frame, and returns the map YAML and a
    summary of how good the map is (alignment residual, wall errors against the world).
    """
    from tagloc.experiments.mapping import map_log, slam_config
    from tagloc.sim.camera import CeilingCameraConfig
    from tagloc.sim.log import simulate

    run_dir, map_dir = out / "mapping_run", out / "slam_map"
    if progress:
        print("building the map: simulated mapping run, then tagloc map (SLAM + marker-frame alignment)",
              file=sys.stderr)
    simulate(run_dir, "cedri", route="mapping", seed=MAPPING_SEED, camera=CeilingCameraConfig(), progress=progress)
    _, stats = map_log(run_dir, map_dir, slam_config(SLAM_PRESET), progress=progress)
    align = stats.get("alignment") or {}
    quality = {
        "source": f"tagloc map --preset {SLAM_PRESET} on tagloc simulate --route mapping --seed {MAPPING_SEED}",
        "marker0_offset_m": align.get("marker0_offset_m"),
        "alignment_rms_m": align.get("rms_residual_m"),
        "markers_sighted": len(align.get("marker_ids", [])),
        "trajectory_rms_m": stats.get("trajectory_rms_m"),
        "wall_rms_m": (stats.get("walls") or {}).get("wall_rms_m"),
    }
    return map_dir / "map.yaml", quality


def prepare_out(out: Path, force: bool) -> None:
    """Create ``out``; ConfigError if it exists and is not empty, unless ``force``."""
    if out.exists() and any(out.iterdir()):
        if not force:
            raise ConfigError(f"{out} exists and is not empty (use --force to overwrite it)")
        shutil.rmtree(out)
    for sub in ("runs", "traj", "traces", "figures"):
        (out / sub).mkdir(parents=True, exist_ok=True)


def _run_and_save(args: tuple[RunSpec, str]) -> dict:
    spec, out = args
    record, traces = run_one(spec)
    out_dir = Path(out)
    np.savez_compressed(out_dir / "traces" / f"{spec.key}.npz", **traces)
    write_tum(out_dir / "traj" / f"{spec.key}_est.tum", traces["t"], traces["est"])
    write_tum(out_dir / "traj" / f"{spec.key}_gt.tum", traces["t"], traces["gt"])
    (out_dir / "runs" / f"{spec.key}.json").write_text(json.dumps(record, indent=1, sort_keys=True))
    return record


def gains(summary: list[dict]) -> list[dict]:
    """Gain of each markers scenario over its AMCL-only twin, per route."""
    by = {(s["scenario"], s["route"]): s for s in summary}
    out = []
    for ours, base in GAIN_PAIRS:
        for route in sorted({s["route"] for s in summary}):
            a, b = by.get((base, route)), by.get((ours, route))
            if a and b:
                out.append({"scenario": ours, "baseline": base, "route": route,
                            "gain_pct": gain(a["err_mean_m"], b["err_mean_m"])})
    return out


def run_experiment(
    scenarios: list[Scenario],
    routes: list[int],
    seeds: int,
    out: str | Path,
    *,
    drive: str = "estimate",
    map_path: str | None = None,
    jobs: int = 1,
    force: bool = False,
    waypoints: int | None = None,
    progress: bool = True,
) -> dict:
    """Run every (scenario, route, seed) and write the outputs under ``out``.

    ``map_path``: None for the world's ground-truth map, ``"slam"`` to build the map from a
    simulated mapping run first (:func:`build_slam_map`, into ``out/map``), or a map_server YAML.

    Returns the content of ``results.json``. Ctrl-C stops the remaining runs; the finished ones
    are kept and the results are written with ``interrupted: true``.
    """
    from tqdm import tqdm

    if seeds < 1:
        raise ConfigError(f"--seeds must be >= 1, got {seeds}")
    if jobs < 1:
        raise ConfigError(f"--jobs must be >= 1, got {jobs}")
    from tagloc.experiments.runner import cedri_world, check_map_covers, load_experiment_map

    out = Path(out)
    map_quality = None
    if map_path == "slam":
        prepare_out(out, force)
        map_file, map_quality = build_slam_map(out / "map", progress)
        map_path = str(map_file)
    grid = load_experiment_map(map_path)
    for r in routes:
        check_map_covers(grid, cedri_world(), cedri_world().waypoints.route(str(r)))
    if map_quality is None:
        prepare_out(out, force)
    specs = [
        RunSpec(s, r, seed, drive=drive, map_path=map_path, waypoints=waypoints)
        for r in routes
        for s in scenarios
        for seed in range(seeds)
    ]
    records: list[dict] = []
    interrupted = False
    bar = tqdm(total=len(specs), desc="runs", unit="run", disable=not progress, file=sys.stderr)
    tasks = [(spec, str(out)) for spec in specs]
    try:
        if jobs == 1:
            for task in tasks:
                records.append(_run_and_save(task))
                bar.set_postfix_str(task[0].key)
                bar.update()
        else:
            with multiprocessing.get_context("forkserver").Pool(jobs) as pool:
                try:
                    for rec in pool.imap_unordered(_run_and_save, tasks):
                        records.append(rec)
                        bar.set_postfix_str(f"{rec['scenario']}_r{rec['route']}_s{rec['seed']}")
                        bar.update()
                except KeyboardInterrupt:
                    pool.terminate()
                    raise
    except KeyboardInterrupt:
        interrupted = True
        print(f"\ninterrupted: keeping the {len(records)} finished run(s) of {len(specs)}", file=sys.stderr)
    finally:
        bar.close()
    map_label = "gt" if map_path is None else ("slam" if map_quality else str(map_path))
    for rec in records:
        rec["map"] = map_label
    order = {name: k for k, name in enumerate(SCENARIOS)}
    records.sort(key=lambda r: (r["route"], order[r["scenario"]], r["seed"]))
    summary = sorted(aggregate(records), key=lambda s: (s["route"], order[s["scenario"]]))
    results = {
        "setup": {
            "scenarios": [asdict(s) for s in scenarios],
            "routes": routes,
            "seeds": seeds,
            "drive": drive,
            "map": map_label,
            "map_quality": map_quality,
            "route_waypoints": waypoints,
        },
        "interrupted": interrupted,
        "summary": summary,
        "gains": gains(summary),
        "runs": records,
    }
    (out / "results.json").write_text(json.dumps(results, indent=1, sort_keys=True))
    return results
