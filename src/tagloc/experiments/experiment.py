"""Many runs: scenarios × routes × seeds, as Dask tasks, with the outputs under one directory.

Layout of ``--out DIR``:

- ``results.json``: ``summary`` (one record per scenario and route, aggregated over seeds),
  ``runs`` (one record per run), ``gains``, ``faults`` (per fault scenario over all its runs:
  :func:`tagloc.experiments.faults.fault_summary`), ``setup`` (what was run), and ``interrupted``.
- ``runs/<scenario>_r<route>_s<seed>.json``: each run's record, written as soon as it ends, so
  that an interrupted experiment keeps what it finished.
- ``traj/<scenario>_r<route>_s<seed>_{est,gt}.tum``: trajectories in TUM format (10 Hz).
- ``traces/<scenario>_r<route>_s<seed>.npz``: the same at full precision, plus the marker fixes.
- ``report.md`` and ``figures/*.png``: written by :mod:`tagloc.experiments.report`.

Nothing in ``results.json`` depends on the wall clock or on which worker ran what, so the same
seeds give the same file, byte for byte, on any cluster and with any number of workers.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np

from tagloc.atomic import atomic_path
from tagloc.atomic import write_text_atomic as write_atomic
from tagloc.errors import ConfigError
from tagloc.experiments.engine import dask_client, run_tasks
from tagloc.experiments.faults import fault_summary
from tagloc.experiments.metrics import aggregate, gain
from tagloc.experiments.runner import RunSpec, run_one
from tagloc.experiments.scenarios import FAULT_MATRIX, SCENARIOS, Scenario
from tagloc.filters.amcl import AmclConfig
from tagloc.io.tum import write_tum

#: (markers, AMCL-only) pairs whose Gain (eq. 6.1) is reported.
GAIN_PAIRS = (
    ("S2", "S1"), ("S4", "S3"), ("S2+", "S1"), ("S4+", "S3"),
    ("E1", "E1-amcl"), ("E2", "E2-amcl"), ("E3", "E3-amcl"), ("E4", "E4-amcl"), ("E5", "E5-amcl"),
    *((f"F{k}", f"F{k}-amcl") for k in range(1, len(FAULT_MATRIX) + 1)),
)


#: The mapping run behind ``--map slam``: the simulator's coverage tour, with the camera on.
MAPPING_SEED = 0
SLAM_PRESET = "sim"


def build_slam_map(out: Path, progress: bool = True) -> tuple[Path, dict]:
    """Map the simulated CeDRI hallways as the dissertation did, from the robot's own sensors.

    Simulates the ``mapping`` route (seed :data:`MAPPING_SEED`, LiDAR, odometry and the ceiling
    camera) into ``out/mapping_run``, runs ``tagloc map`` on it (preset :data:`SLAM_PRESET`) into
    ``out/slam_map``, whose graph holds the marker sightings anchored on the run's markers (the
    map comes out in the marker frame), and returns the map YAML and a summary of how good the map
    is (sighted markers against their poses, wall errors against the world).
    """
    from tagloc.experiments.mapping import map_log, slam_config
    from tagloc.sim.camera import CeilingCameraConfig
    from tagloc.sim.log import simulate

    run_dir, map_dir = out / "mapping_run", out / "slam_map"
    if progress:
        print("building the map: simulated mapping run, then tagloc map (SLAM with the markers in the graph)",
              file=sys.stderr)
    simulate(run_dir, "cedri", route="mapping", seed=MAPPING_SEED, camera=CeilingCameraConfig(), progress=progress)
    _, stats = map_log(run_dir, map_dir, slam_config(SLAM_PRESET), progress=progress)
    sighted = stats.get("sighted") or {}
    quality = {
        "source": f"tagloc map --preset {SLAM_PRESET} on tagloc simulate --route mapping --seed {MAPPING_SEED}",
        "marker0_offset_m": sighted.get("marker0_offset_m"),
        "alignment_rms_m": sighted.get("rms_m"),
        "markers_sighted": len(sighted.get("marker_ids", [])),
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


def save_run(out: Path, spec: RunSpec, record: dict, traces: dict) -> None:
    """Write one run's record, trajectories and traces under ``out`` (each file atomically)."""
    key = spec.key
    _atomic(out / "traces" / f"{key}.npz", lambda p: np.savez_compressed(p, **traces))
    for which in ("est", "gt"):
        _atomic(out / "traj" / f"{key}_{which}.tum", lambda p, w=which: write_tum(p, traces["t"], traces[w]))
    write_atomic(out / "runs" / f"{key}.json", json.dumps(record, indent=1, sort_keys=True))


def _atomic(path: Path, write) -> None:
    """``write(tmp)`` to a temporary path beside ``path``, renamed to ``path`` (:mod:`tagloc.atomic`)."""
    with atomic_path(path) as tmp:
        write(tmp)


def run_task(task: tuple[RunSpec, AmclConfig | None]) -> tuple[dict, dict]:
    """One Dask task: :func:`~tagloc.experiments.runner.run_one` of ``spec``, with ``amcl`` (when not
    None) as the AMCL parameters of its Localizer instead of the scenario preset's."""
    spec, amcl = task
    return run_one(spec if amcl is None else dataclasses.replace(spec, amcl=amcl))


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
    drive: str = "graph",
    steer_from: str = "estimate",
    pedestrians: str = "blind",
    map_path: str | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    force: bool = False,
    waypoints: int | None = None,
    amcl: AmclConfig | None = None,
    progress: bool = True,
    record: bool = False,
) -> dict:
    """Run every (scenario, route, seed) and write the outputs under ``out``.

    ``map_path``: None for the world's ground-truth map, ``"slam"`` to build the map from a
    simulated mapping run first (:func:`build_slam_map`, into ``out/map``), or a map_server YAML.
    The runs are Dask tasks (:mod:`tagloc.experiments.engine`): on the scheduler at ``scheduler``, or
    on a local cluster of ``workers`` processes (None: one per core). Workers on other machines must
    see ``out`` (for ``--map slam``) or the map file at the same path. ``amcl``: the AMCL parameters of
    every run (e.g. the ``best.yaml`` of ``tagloc tune``), None for each scenario's preset; the marker
    settings stay the scenario's. ``record``: each run also writes ``runs/<key>.mcap`` as it goes (the
    channels of :mod:`tagloc.io.runview`).

    Returns the content of ``results.json``. Ctrl-C stops the remaining runs; the finished ones
    are kept and the results are written with ``interrupted: true``.
    """
    from tqdm import tqdm

    if seeds < 1:
        raise ConfigError(f"--seeds must be >= 1, got {seeds}")
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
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
        RunSpec(s, r, seed, drive=drive, steer_from=steer_from, map_path=map_path, waypoints=waypoints,
                pedestrians=pedestrians)
        for r in routes
        for s in scenarios
        for seed in range(seeds)
    ]
    if record:
        specs = [dataclasses.replace(s, record=str((out / "runs" / f"{s.key}.mcap").resolve())) for s in specs]
    records: list[dict] = []
    interrupted = False
    bar = tqdm(total=len(specs), desc="runs", unit="run", disable=not progress, file=sys.stderr)
    try:
        with dask_client(scheduler, workers, progress) as client:
            tasks = [(spec, amcl) for spec in specs]
            for (spec, _), (record, traces) in run_tasks(client, run_task, tasks, [s.key for s in specs]):
                save_run(out, spec, record, traces)
                records.append(record)
                bar.set_postfix_str(spec.key)
                bar.update()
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
            "steer_from": steer_from,
            "pedestrians": pedestrians,
            "map": map_label,
            "map_quality": map_quality,
            "route_waypoints": waypoints,
            "amcl": None if amcl is None else asdict(amcl),
        },
        "interrupted": interrupted,
        "summary": summary,
        "gains": gains(summary),
        "faults": fault_summary(records),
        "runs": records,
    }
    write_atomic(out / "results.json", json.dumps(results, indent=1, sort_keys=True))
    return results
