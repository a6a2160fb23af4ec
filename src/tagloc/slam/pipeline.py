"""``map_log``: a log file in, a map, a trajectory and run statistics out (what ``tagloc map`` calls)."""

from __future__ import annotations

import json
import time
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import yaml

from tagloc.config import config_from_mapping
from tagloc.errors import ConfigError, FormatError, InputError
from tagloc.io.carmen import read_carmen
from tagloc.io.tum import write_tum
from tagloc.maps import save_map
from tagloc.slam.config import SlamConfig
from tagloc.slam.mapper import SlamResult, run_slam

OUTPUTS = ("map.yaml", "map.pgm", "trajectory.tum", "stats.json")


def preset_names() -> list[str]:
    """Names of the parameter presets shipped in ``tagloc/data/slam``."""
    folder = resources.files("tagloc") / "data" / "slam"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))


def _yaml_mapping(text: str, source: str) -> dict:
    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: not valid YAML: {str(exc).splitlines()[0]}") from None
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
            text = path.read_text()
        except OSError as exc:
            raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
        values.update(_yaml_mapping(text, str(path)))
        source = str(path)
    values.update(overrides or {})
    return config_from_mapping(SlamConfig, values, source)


def map_log(log_path: str | Path, out_dir: str | Path, config: SlamConfig | None = None, force: bool = False,
            progress: bool = False) -> tuple[SlamResult, dict]:
    """Run SLAM on a CARMEN log and write ``map.yaml``/``map.pgm``, ``trajectory.tum`` and ``stats.json``.

    The trajectory holds base_link in map at every scan, stamped with the scan's FLASER
    ``ipc_timestamp``. ``stats.json`` has ``wall_s`` (reading + SLAM + writing) and
    ``realtime_factor`` (log duration / wall time). Existing outputs are an error unless ``force``.
    """
    t0 = time.perf_counter()
    log_path = Path(log_path)
    out_dir = Path(out_dir)
    existing = [name for name in OUTPUTS if (out_dir / name).exists()]
    if existing and not force:
        raise InputError(f"{out_dir}: would overwrite {', '.join(existing)} (use --force)")
    name = log_path.name
    if not (name.endswith(".clf") or name.endswith(".clf.bz2") or name.endswith(".clf.gz")):
        raise FormatError(f"{log_path}: unsupported log format (expected a CARMEN .clf, .clf.bz2 or .clf.gz)")
    log = read_carmen(log_path)
    if len(log) < 2:
        raise FormatError(f"{log_path}: needs at least 2 scans, got {len(log)}")
    cfg = config or SlamConfig()
    result = run_slam(log.scan_times, log.ranges, log.angles, log.valid, log.odom_poses, log.laser_in_base, cfg,
                      progress=progress)
    out_dir.mkdir(parents=True, exist_ok=True)
    save_map(result.grid, out_dir / "map.yaml")
    write_tum(out_dir / "trajectory.tum", result.times, result.poses,
              header=f"base_link in map from {log_path.name}; stamps = FLASER ipc_timestamp")
    wall = time.perf_counter() - t0
    stats = {
        "log": str(log_path),
        "duration_s": log.duration,
        "wall_s": wall,
        "realtime_factor": log.duration / wall if wall > 0 else float("inf"),
        **result.stats,
        "config": {k: v for k, v in cfg.__dict__.items()},
    }
    (out_dir / "stats.json").write_text(json.dumps(stats, indent=2) + "\n")
    return result, stats
