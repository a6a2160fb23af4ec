"""``tagloc map`` on a recording: the scans and their odometry from a bag or MCAP file, mapped by graph SLAM.

The outputs are those of :func:`tagloc.slam.pipeline.map_log` for a CARMEN log: ``map.yaml`` +
``map.pgm``, ``trajectory.tum`` (base_link in map at every scan, stamped with the scan's header
stamp) and ``stats.json``, which also holds the reader's counters (``reader``: reordered and late
messages, odometry jumps, scans without odometry).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from tagloc.errors import FormatError, InputError
from tagloc.io.recordings import read_laser_log
from tagloc.io.tum import write_tum
from tagloc.maps import save_map

OUTPUTS = ("map.yaml", "map.pgm", "trajectory.tum", "stats.json")


def map_recording(path: str | Path, out_dir: str | Path, config, topics=None, force: bool = False,
                  progress: bool = False):
    """Run SLAM (``config``: a :class:`tagloc.slam.config.SlamConfig`) on a recording; returns ``(result, stats)``."""
    from tagloc.slam.mapper import run_slam

    t0 = time.perf_counter()
    path, out_dir = Path(path), Path(out_dir)
    existing = [name for name in OUTPUTS if (out_dir / name).exists()]
    if existing and not force:
        raise InputError(f"{out_dir}: would overwrite {', '.join(existing)} (use --force)")
    log = read_laser_log(path, topics)
    if len(log) < 2:
        raise FormatError(f"{path}: needs at least 2 scans with odometry, got {len(log)}")
    same = bool((log.angles == log.angles[0]).all())
    result = run_slam(log.scan_times, log.ranges, log.angles[0] if same else log.angles, log.valid,
                      log.odom_poses, log.laser_in_base, config, progress=progress)
    out_dir.mkdir(parents=True, exist_ok=True)
    save_map(result.grid, out_dir / "map.yaml")
    write_tum(out_dir / "trajectory.tum", result.times, result.poses,
              header=f"base_link in map from {path.name}; stamps = LaserScan header stamps")
    wall = time.perf_counter() - t0
    stats = {"log": str(path), "duration_s": log.duration, "wall_s": wall,
             "realtime_factor": log.duration / wall if wall > 0 else float("inf"), **result.stats,
             "reader": log.stats.as_dict(), "config": dict(config.__dict__)}
    (out_dir / "stats.json").write_text(json.dumps(stats, indent=2) + "\n")
    return result, stats
