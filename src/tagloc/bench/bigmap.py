"""``tagloc bench bigmap``: load, likelihood field, free-cell index and global localization on 10813 × 6743 cells.

    tagloc bench bigmap --json OUT.json [--particles 50000] [--seed 0]

The grid is the size users reported for Nav2 (PR #4941: 13.4 s to build amcl's likelihood field)
and beluga (issue #468: 22 s): 10813 × 6743 cells at 5 cm, 73 M cells, 540 m × 337 m. Walls,
corridors, rooms and doors are drawn procedurally from ``--seed``, written as a map_server PGM,
and then every step is timed in a fresh Python process, so that ``rss_peak_mb`` is that of the
steps (loading the map onwards) and not of drawing it:

- ``load_s``: ``tagloc.maps.load_map`` of the YAML + PGM;
- ``distance_field_s`` / ``surface_distance_field_s``: the distance field to the nearest obstacle
  (``laser_likelihood_max_dist`` cap) and its surface variant;
- ``likelihood_field_s`` / ``likelihood_field_surface_s``: the whole likelihood-field build (the
  distance field and the per-cell table the scan weighting reads), what Nav2 and beluga timed;
- ``free_index_s``: the free-cell index for global localization
  (:func:`tagloc.filters.resampling.free_cell_index`), and ``filter_init_s`` the whole filter's
  constructor (:class:`tagloc.filters.amcl.Amcl`: its likelihood field, that index, the particle storage);
- ``first_update_ms``: the first scan after ``global_localization`` with ``max_particles``
  particles (anchor and weigh), ``global_update_ms`` the median of the next updates (motion,
  weighing, KLD resampling) while the robot drives 10 m along a corridor, and
  ``updates_ms_particles`` the first eight as (ms, particles before the update);
- ``rss_peak_mb``: peak resident memory of the measuring process, and ``step_rss_peak_mb`` per step.

The summary also says how many updates kept all ``max_particles`` (``updates_at_max``) and the
median update time while they did (``global_update_at_max_ms``), the cost of global localization
before the particles gather; ``first_update_cpu_ms`` and ``global_update_at_max_cpu_ms`` are the
same in CPU time.

Times are wall clock on this machine, and ``cpu_s`` the CPU time of each step: the steps are
single-threaded, so on an idle core the wall time is the CPU time; on a loaded machine only the
CPU time is comparable. The bars are checked on both. Numba's kernels are loaded on a small map
first, outside the timings. The Nav2 and beluga figures are theirs, on their machines.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HEIGHT, WIDTH, RESOLUTION = 6743, 10813, 0.05
#: Wall thickness [cells], corridor width [cells], door width [cells].
WALL, CORRIDOR, DOOR = 4, 40, 18
#: The bars of the issue: a third of Nav2's 13.4 s, and 2 GB.
BAR_LIKELIHOOD_FIELD_S = 4.5
BAR_RSS_MB = 2048.0
PEERS = {"nav2_likelihood_field_s": 13.4, "beluga_likelihood_field_s": 22.0}


def building(rng: np.random.Generator, height: int = HEIGHT, width: int = WIDTH) -> np.ndarray:
    """Occupancy (H, W) int8 of a procedural building floor: an unknown 1 m margin, outer walls, a grid of
    corridors, and between them rows of rooms of random widths, each with a door to the corridor."""
    data = np.full((height, width), -1, np.int8)
    m = 20
    data[m:-m, m:-m] = 100
    data[m + WALL:-m - WALL, m + WALL:-m - WALL] = 0
    inner_h, inner_w = height - 2 * (m + WALL), width - 2 * (m + WALL)
    block_h, block_w = 240, 400  # 12 m × 20 m blocks between corridors
    rows = range(m + WALL + CORRIDOR, m + WALL + inner_h - block_h, block_h + CORRIDOR)
    cols = range(m + WALL + CORRIDOR, m + WALL + inner_w - block_w, block_w + CORRIDOR)
    for r0 in rows:
        for c0 in cols:
            r1, c1 = r0 + block_h, c0 + block_w
            data[r0:r1, c0:c1] = 100
            mid = (r0 + r1) // 2
            c = c0
            while c < c1 - WALL:
                room_w = int(rng.integers(60, 160))
                ce = min(c + room_w, c1)
                for lo, hi, door_row in ((r0 + WALL, mid - WALL // 2, r0), (mid + WALL // 2, r1 - WALL, r1 - WALL)):
                    data[lo:hi, c + WALL:ce - WALL] = 0
                    d = int(rng.integers(c + WALL, max(c + WALL + 1, ce - WALL - DOOR)))
                    data[door_row:door_row + WALL, d:d + DOOR] = 0
                c = ce - WALL
    return data


def _make_map(out: Path, seed: int) -> Path:
    from tagloc.maps import OccupancyGrid, save_map

    grid = OccupancyGrid(building(np.random.default_rng(seed)), RESOLUTION, (0.0, 0.0, 0.0))
    return save_map(grid, out / "bigmap.yaml")


class _Steps:
    """Wall time, CPU time (less sensitive to other jobs) and peak RSS of each measured step.

    The peak is the kernel's high-water mark (``VmHWM``), reset before each step through
    ``/proc/self/clear_refs``, so each step's peak includes what the process already holds (the map).
    """

    def __init__(self):
        self.wall: dict = {}
        self.cpu: dict = {}
        self.rss_mb: dict = {}

    def __call__(self, key: str, fn):
        Path("/proc/self/clear_refs").write_text("5")
        t0, c0 = time.perf_counter(), time.process_time()
        value = fn()
        self.wall[key], self.cpu[key] = time.perf_counter() - t0, time.process_time() - c0
        status = Path("/proc/self/status").read_text()
        self.rss_mb[key] = int(status.split("VmHWM:")[1].split()[0]) / 1024.0
        return value


def measure(map_yaml: Path, particles: int, seed: int) -> dict:
    """Time every step on the map (see the module docstring); returns the summary."""
    from tagloc.filters.amcl import Amcl, AmclConfig
    from tagloc.filters.resampling import free_cell_index
    from tagloc.maps import OccupancyGrid, distance_field, load_map
    from tagloc.maps.raycast import raycast
    from tagloc.models.lidar import LaserSetup
    from tagloc.models.likelihood import LikelihoodFieldModel, surface_distance_field
    from tagloc.sim.lidar import lidar_preset

    lidar = lidar_preset("ust10lx")
    cfg = AmclConfig(min_particles=500, max_particles=particles, laser_max_beams=60, laser_sigma_hit=0.1,
                     laser_z_hit=0.9, laser_z_rand=0.1, update_min_d=0.1, update_min_a=0.1, resample_interval=1)
    laser = LaserSetup(lidar.angles, (0.0, 0.0, 0.0), lidar.range_min, lidar.range_max, cfg.laser_max_beams)
    field = dict(z_hit=cfg.laser_z_hit, z_rand=cfg.laser_z_rand, sigma_hit=cfg.laser_sigma_hit,
                 likelihood_max_dist=cfg.laser_likelihood_max_dist)
    max_dist = cfg.laser_likelihood_max_dist

    def field_steps(grid):
        return {"distance_field_s": lambda: distance_field(grid, max_dist),
                "surface_distance_field_s": lambda: surface_distance_field(grid, max_dist),
                "likelihood_field_surface_s": lambda: LikelihoodFieldModel(grid, laser, **field, surface=True),
                "likelihood_field_s": lambda: LikelihoodFieldModel(grid, laser, **field)}

    # Numba loads its compiled kernels once per process: do that on a small map, outside the timings.
    small = OccupancyGrid(building(np.random.default_rng(seed), 400, 600), RESOLUTION)
    for step in field_steps(small).values():
        step()
    steps = _Steps()
    grid = steps("load_s", lambda: load_map(map_yaml))
    for key, step in field_steps(grid).items():
        steps(key, step)
    rng = np.random.default_rng(seed)
    steps("free_index_s", lambda: free_cell_index(grid.free))
    amcl = steps("filter_init_s", lambda: Amcl(cfg, grid, lidar.angles, rng=rng, range_min=lidar.range_min,
                                               range_max=lidar.range_max))
    steps("global_localization_s", amcl.global_localization)
    # Drive 10 m along the first corridor (y at its centre), scans ray cast in the map.
    y = (20 + WALL + CORRIDOR / 2) * RESOLUTION
    updates = []
    for k, x in enumerate(np.arange(30.0, 40.0, 0.15)):
        ranges = raycast(grid, x, y, lidar.angles, lidar.range_max)
        ranges[~np.isfinite(ranges)] = lidar.range_max
        n = len(amcl.particles)
        steps(f"update{k}", lambda r=ranges, x=x: amcl.update(np.array([x, 0.0, 0.0]), r))
        updates.append((steps.wall.pop(f"update{k}") * 1e3, n, steps.cpu.pop(f"update{k}") * 1e3))
    s = {"cells": int(grid.data.size), "height": grid.height, "width": grid.width, "resolution_m": grid.resolution,
         "free_cells": int(grid.free.sum()), "max_particles": particles, **steps.wall}
    s["first_update_ms"], s["first_update_particles"], s["first_update_cpu_ms"] = updates[0]
    s["global_update_ms"] = float(np.median([u[0] for u in updates[1:]]))
    at_max = [(ms, cpu) for ms, n, cpu in updates if n == particles]
    s["updates_at_max"] = len(at_max)
    s["global_update_at_max_ms"] = float(np.median([ms for ms, _ in at_max]))
    s["global_update_at_max_cpu_ms"] = float(np.median([cpu for _, cpu in at_max]))
    s["updates_ms_particles"] = [(ms, n) for ms, n, _ in updates[:8]]
    s["particles_after"] = int(len(amcl.particles))
    s["cpu_s"] = {k: v for k, v in steps.cpu.items() if not k.startswith("update")}
    s["step_rss_peak_mb"] = {k: v for k, v in steps.rss_mb.items() if not k.startswith("update")}
    s["rss_peak_mb"] = max(steps.rss_mb.values())
    return s


def run_benchmark(particles: int = 50000, seed: int = 0) -> dict:
    """Draw the map, measure it in a fresh process (``python -m tagloc.bench.bigmap MAP``), check the bars.

    Returns ``{"summary", "bars", "meets_bars", "peers", "cpu_count"}``.
    """
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        map_yaml = _make_map(Path(tmp), seed)
        draw_s = time.perf_counter() - t0
        proc = subprocess.run([sys.executable, "-m", "tagloc.bench.bigmap", str(map_yaml), str(particles), str(seed)],
                              capture_output=True, text=True, check=False)
        if proc.returncode:
            raise RuntimeError(f"bigmap: the measuring process failed:\n{proc.stderr}")
        summary = json.loads(proc.stdout.strip().splitlines()[-1])
    summary["draw_s"] = draw_s
    rss = summary["step_rss_peak_mb"]
    cpu = summary["cpu_s"]
    bars = {"likelihood_field_s": summary["likelihood_field_s"] <= BAR_LIKELIHOOD_FIELD_S,
            "likelihood_field_cpu_s": cpu["likelihood_field_s"] <= BAR_LIKELIHOOD_FIELD_S,
            "likelihood_field_surface_cpu_s": cpu["likelihood_field_surface_s"] <= BAR_LIKELIHOOD_FIELD_S,
            "likelihood_field_surface_s": summary["likelihood_field_surface_s"] <= BAR_LIKELIHOOD_FIELD_S,
            "likelihood_field_rss_mb": max(rss["load_s"], rss["likelihood_field_s"],
                                           rss["likelihood_field_surface_s"]) <= BAR_RSS_MB,
            "rss_peak_mb": summary["rss_peak_mb"] <= BAR_RSS_MB}
    return {"summary": summary, "bars": {"likelihood_field_s": BAR_LIKELIHOOD_FIELD_S, "rss_peak_mb": BAR_RSS_MB},
            "meets_bars": bars, "peers": PEERS, "cpu_count": os.cpu_count()}


def report_lines(result: dict) -> list[str]:
    """The printed report: every figure (with its CPU time and peak RSS), the updates, the bars, the peers."""
    summary = result["summary"]
    lines = []
    for key, value in summary.items():
        if key in ("cpu_s", "step_rss_peak_mb", "updates_ms_particles"):
            continue
        cpu = summary["cpu_s"].get(key)
        text = f"{value:.3f}" if isinstance(value, float) else str(value)
        rss = summary["step_rss_peak_mb"].get(key)
        lines.append(f"{key:<28} {text}" + (f"   (cpu {cpu:.3f} s, peak rss {rss:.0f} MB)" if cpu is not None else ""))
    lines.append("updates (ms, particles): " + ", ".join(f"{ms:.1f}/{n}" for ms, n in summary["updates_ms_particles"]))
    lines += [f"bar {key:<30} {'met' if ok else 'MISSED'}" for key, ok in result["meets_bars"].items()]
    peers = result["peers"]
    lines.append(f"peers (theirs, their machines): Nav2 {peers['nav2_likelihood_field_s']} s, "
                 f"beluga {peers['beluga_likelihood_field_s']} s; ratio ours/Nav2 "
                 f"{summary['likelihood_field_s'] / peers['nav2_likelihood_field_s']:.2f}")
    return lines


if __name__ == "__main__":  # the measuring process of run_benchmark: MAP_YAML PARTICLES SEED
    print(json.dumps(measure(Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]))))
