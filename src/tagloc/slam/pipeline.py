"""``map_log``: a log in (CARMEN or simulator run), a map, a trajectory and run statistics out (``tagloc map``)."""

from __future__ import annotations

import json
import time
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from tagloc.config import config_from_mapping
from tagloc.errors import ConfigError, FormatError, InputError
from tagloc.geometry import compose, wrap_angle
from tagloc.io.carmen import read_carmen
from tagloc.io.tum import write_tum
from tagloc.maps import save_map
from tagloc.slam.align import align_to_markers, transform_grid
from tagloc.slam.config import SlamConfig
from tagloc.slam.mapper import SlamResult, run_slam
from tagloc.slam.simrun import is_sim_run, marker_database, marker_sightings, sim_scans, wall_errors
from tagloc.yamlio import parse_yaml

OUTPUTS = ("map.yaml", "map.pgm", "trajectory.tum", "stats.json")


def preset_names() -> list[str]:
    """Names of the parameter presets shipped in ``tagloc/data/slam``."""
    folder = resources.files("tagloc") / "data" / "slam"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))


def _yaml_mapping(text: str, source: str) -> dict:
    data = parse_yaml(text, source, ConfigError) or {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: expected a mapping of SLAM parameters")
    return dict(data)


def slam_config(preset: str = "default", config_path: str | Path | None = None,
                overrides: Mapping[str, Any] | None = None) -> SlamConfig:
    """SlamConfig from a preset, then the keys of ``config_path``, then ``overrides`` (later wins)."""
    if preset not in preset_names():
        raise ConfigError(f"unknown SLAM preset {preset!r}; choose one of {', '.join(preset_names())}")
    res = resources.files("tagloc") / "data" / "slam" / f"{preset}.yaml"
    values = _yaml_mapping(res.read_text(), f"preset {preset}")
    source = f"preset {preset}"
    if config_path is not None:
        path = Path(config_path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
        except UnicodeDecodeError as exc:
            raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start})") from None
        values.update(_yaml_mapping(text, str(path)))
        source = str(path)
    values.update(overrides or {})
    return config_from_mapping(SlamConfig, values, source)


def map_log(log_path: str | Path, out_dir: str | Path, config: SlamConfig | None = None, force: bool = False,
            progress: bool = False) -> tuple[SlamResult, dict]:
    """Run SLAM on a log and write ``map.yaml``/``map.pgm``, ``trajectory.tum`` and ``stats.json``.

    ``log_path`` is a CARMEN log (``.clf``, ``.clf.bz2``, ``.clf.gz``) or a simulator run directory
    (``tagloc simulate --out``). The trajectory holds base_link in map at every scan, stamped with
    the scan time (for CARMEN the FLASER ``ipc_timestamp``). ``stats.json`` has ``wall_s``
    (reading + SLAM + writing) and ``realtime_factor`` (log duration / wall time). For a simulator
    run whose camera sighted at least two markers, map and trajectory are aligned to the marker
    frame (:func:`tagloc.slam.align.align_to_markers`) and ``stats.json`` reports the alignment
    and the errors against the run's ground truth. Existing outputs are an error unless ``force``.
    """
    t0 = time.perf_counter()
    log_path = Path(log_path)
    out_dir = Path(out_dir)
    existing = [name for name in OUTPUTS if (out_dir / name).exists()]
    if existing and not force:
        raise InputError(f"{out_dir}: would overwrite {', '.join(existing)} (use --force)")
    cfg = config or SlamConfig()
    extra: dict = {}
    if log_path.is_dir() and is_sim_run(log_path):
        from tagloc.sim.log import load_run

        run = load_run(log_path)
        scans = sim_scans(run)
        times, ranges, angles, valid = scans.times, scans.ranges, scans.angles, scans.valid
        odom, laser_in_base, duration = scans.odom_poses, scans.laser_in_base, scans.duration
        header = f"base_link in map from simulator run {log_path.name}; stamps = scan stamps"
    else:
        name = log_path.name
        if not (name.endswith(".clf") or name.endswith(".clf.bz2") or name.endswith(".clf.gz")):
            raise FormatError(f"{log_path}: unsupported log format (expected a CARMEN .clf, .clf.bz2 or .clf.gz, "
                              "or a simulator run directory)")
        run = None
        log = read_carmen(log_path)
        if len(log) < 2:
            raise FormatError(f"{log_path}: needs at least 2 scans, got {len(log)}")
        times, ranges, angles, valid = log.scan_times, log.ranges, log.angles, log.valid
        odom, laser_in_base, duration = log.odom_poses, log.laser_in_base, log.duration
        header = f"base_link in map from {log_path.name}; stamps = FLASER ipc_timestamp"
    result = run_slam(times, ranges, angles, valid, odom, laser_in_base, cfg, progress=progress)
    if run is not None:
        extra = _align_sim_run(run, scans, result, progress)
    out_dir.mkdir(parents=True, exist_ok=True)
    save_map(result.grid, out_dir / "map.yaml")
    write_tum(out_dir / "trajectory.tum", result.times, result.poses, header=header)
    wall = time.perf_counter() - t0
    stats = {
        "log": str(log_path),
        "duration_s": duration,
        "wall_s": wall,
        "realtime_factor": duration / wall if wall > 0 else float("inf"),
        **result.stats,
        **extra,
        "config": dict(cfg.__dict__),
    }
    (out_dir / "stats.json").write_text(json.dumps(stats, indent=2) + "\n")
    return result, stats


def _align_sim_run(run, scans, result: SlamResult, progress: bool) -> dict:
    """Align ``result`` (in place) to the marker frame and measure it against the run's ground truth."""
    from tagloc.sim.world import load_world

    ids, xy, seen = marker_sightings(run, result.times, result.poses, scans.odom_poses, progress)
    out: dict = {"marker_frames": seen}
    db = marker_database(run.meta)
    if len(set(ids.tolist())) >= 2:
        al = align_to_markers(ids, xy, {m.id: (m.x, m.y) for m in db})
        result.poses = compose(al.slam_in_markers, result.poses)
        result.grid = transform_grid(result.grid, al.slam_in_markers)
        aligned = {i: compose(al.slam_in_markers, np.append(xy[ids == i].mean(axis=0), 0.0))[:2]
                   for i in al.marker_ids}
        out["alignment"] = {
            "slam_in_markers": [float(v) for v in al.slam_in_markers],
            "rms_residual_m": al.rms_residual,
            "marker_ids": list(al.marker_ids),
            "sightings": [int(v) for v in al.sightings],
            "marker0_offset_m": float(np.hypot(*(aligned[0] - [db[0].x, db[0].y]))) if 0 in aligned else None,
        }
        err = result.poses - scans.truth
        out["trajectory_rms_m"] = float(np.sqrt(np.mean(err[:, 0] ** 2 + err[:, 1] ** 2)))
        out["trajectory_yaw_rms_deg"] = float(np.degrees(np.sqrt(np.mean(wrap_angle(err[:, 2]) ** 2))))
        world = load_world(run.meta["world"])
        out["walls"] = wall_errors(result.grid, world.segments)
    else:
        out["alignment"] = None
    return out
