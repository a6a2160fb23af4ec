"""A building-sized map: load, likelihood field, free-cell index and global localization on 10813 × 6743 cells.

    python benchmarks/bigmap.py --json OUT.json [--particles 50000] [--seed 0]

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
- ``free_index_s``: building the filter (:class:`tagloc.filters.amcl.Amcl`) minus its
  likelihood field: the free-cell index for global localization and the particle storage;
- ``first_update_ms``: the first scan after ``global_localization`` with ``max_particles``
  particles (anchor and weigh), ``global_update_ms`` the median of the next updates (motion,
  weighing, KLD resampling) while the robot drives 10 m along a corridor, and
  ``updates_ms_particles`` the first eight as (ms, particles before the update);
- ``rss_peak_mb``: peak resident memory of the measuring process, and ``step_rss_peak_mb`` per step.

Times are wall clock on this machine, and ``cpu_s`` the CPU time of each step: the steps are
single-threaded, so on an idle core the wall time is the CPU time; on a loaded machine only the
CPU time is comparable. The bars are checked on both. Numba's kernels are loaded on a small map
first, outside the timings. The Nav2 and beluga figures are theirs, on their machines.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from tagloc.atomic import write_text_atomic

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
        updates.append((steps.wall.pop(f"update{k}") * 1e3, n))
    s = {"cells": int(grid.data.size), "height": grid.height, "width": grid.width, "resolution_m": grid.resolution,
         "free_cells": int(grid.free.sum()), "max_particles": particles, **steps.wall}
    # The free-cell index is the rest of the filter's constructor after its own likelihood field.
    s["free_index_s"] = s.pop("filter_init_s") - s["likelihood_field_s"]
    steps.cpu["free_index_s"] = steps.cpu.pop("filter_init_s") - steps.cpu["likelihood_field_s"]
    steps.rss_mb["free_index_s"] = steps.rss_mb.pop("filter_init_s")
    s["first_update_ms"], s["first_update_particles"] = updates[0]
    s["global_update_ms"] = float(np.median([u[0] for u in updates[1:]]))
    s["updates_ms_particles"] = updates[:8]
    s["particles_after"] = int(len(amcl.particles))
    s["cpu_s"] = {k: v for k, v in steps.cpu.items() if not k.startswith("update")}
    s["step_rss_peak_mb"] = {k: v for k, v in steps.rss_mb.items() if not k.startswith("update")}
    s["rss_peak_mb"] = max(steps.rss_mb.values())
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", required=True, help="write the results here")
    ap.add_argument("--particles", type=int, default=50000, help="max_particles of global localization")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--measure", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.measure:
        print(json.dumps(measure(Path(args.measure), args.particles, args.seed)))
        return
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        map_yaml = _make_map(Path(tmp), args.seed)
        draw_s = time.perf_counter() - t0
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).resolve().parents[1] / "src"),
                                                           os.environ.get("PYTHONPATH", "")]))
        proc = subprocess.run([sys.executable, __file__, "--json", args.json, "--particles", str(args.particles),
                               "--seed", str(args.seed), "--measure", str(map_yaml)],
                              env=env, capture_output=True, text=True, check=False)
        if proc.returncode:
            sys.exit(f"bigmap: the measuring process failed:\n{proc.stderr}")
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
    result = {"summary": summary, "bars": {"likelihood_field_s": BAR_LIKELIHOOD_FIELD_S, "rss_peak_mb": BAR_RSS_MB},
              "meets_bars": bars, "peers": PEERS, "cpu_count": os.cpu_count(),
              "command": " ".join(["python", "benchmarks/bigmap.py", *sys.argv[1:]])}
    for key, value in summary.items():
        if key in ("cpu_s", "step_rss_peak_mb", "updates_ms_particles"):
            continue
        cpu = summary["cpu_s"].get(key)
        text = f"{value:.3f}" if isinstance(value, float) else str(value)
        rss = summary["step_rss_peak_mb"].get(key)
        print(f"{key:<28} {text}" + (f"   (cpu {cpu:.3f} s, peak rss {rss:.0f} MB)" if cpu is not None else ""))
    print("updates (ms, particles):", ", ".join(f"{ms:.1f}/{n}" for ms, n in summary["updates_ms_particles"]))
    for key, ok in bars.items():
        print(f"bar {key:<24} {'met' if ok else 'MISSED'}")
    print(f"peers (theirs, their machines): Nav2 {PEERS['nav2_likelihood_field_s']} s, "
          f"beluga {PEERS['beluga_likelihood_field_s']} s; ratio ours/Nav2 "
          f"{summary['likelihood_field_s'] / PEERS['nav2_likelihood_field_s']:.2f}")
    write_text_atomic(args.json, json.dumps(result, indent=1, sort_keys=True))


if __name__ == "__main__":
    main()
