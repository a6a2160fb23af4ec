"""The real-time budget of :class:`tagloc.localizer.Localizer` (``tagloc bench localizer``).

A simulated CeDRI run is replayed through the Localizer at the robot's own rates: odometry at
50 Hz, 1081-beam UST-10LX scans at 40 Hz and 640×480 ceiling frames at 10 Hz, with a fixed
particle count and our marker policy (``fuse+inject`` on every frame). Only the Localizer's
calls are timed: the simulator renders and ray-casts between them, untimed.

- ``cpu_share``: CPU seconds (all threads, ``time.process_time``) spent in Localizer calls per
  second of robot time, i.e. the share of one core it needs.
- ``latency_ms``: wall time of each call, per event type (``odom``, ``scan``, ``image``).
- ``rss_peak_mb``: the process's peak resident memory, simulator included (an upper bound).
"""

from __future__ import annotations

import dataclasses
import math
import resource
import sys
import time

import numpy as np

#: The issue's bar and target for ``cpu_share`` on this machine (a Raspberry Pi 4 is 3-4x slower).
CPU_SHARE_BAR = 0.25
CPU_SHARE_TARGET = 0.10
#: Target for any event's p99 latency [ms].
P99_TARGET_MS = 25.0


def _percentiles(values_ms: list[float]) -> dict:
    v = np.asarray(values_ms, float)
    if not v.size:
        return {"count": 0, "p50": None, "p99": None, "max": None}
    return {"count": int(v.size), "p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)),
            "max": float(v.max())}


def s2plus_localizer(world, route_nodes, lidar, camera_cfg, particles: int, seed: int):
    """The Localizer the benchmarks time: scenario S2+'s config at a fixed particle count, on the
    world's ground-truth raster, started at the route's first node and asked for a fix."""
    from tagloc.experiments.runner import localizer_config
    from tagloc.experiments.scenarios import SCENARIOS
    from tagloc.localizer import LaserSpec, Localizer
    from tagloc.markers.camera import camera_preset
    from tagloc.sim.simulation import start_pose
    from tagloc.sim.world import rasterize

    cfg = localizer_config(SCENARIOS["S2+"], camera_cfg.dictionary)
    cfg = dataclasses.replace(cfg, amcl=dataclasses.replace(cfg.amcl, min_particles=particles,
                                                            max_particles=particles))
    loc = Localizer(cfg, rasterize(world, 0.05), LaserSpec(lidar.angles, lidar.range_min, lidar.range_max,
                                                           tuple(lidar.laser_in_base)),
                    markers=world.marker_database(), camera=camera_preset(camera_cfg.camera),
                    camera_in_base=camera_cfg.camera_in_base, rng=np.random.default_rng(seed))
    loc.set_pose(start_pose(world, route_nodes), np.diag([0.05**2, 0.05**2, math.radians(3.0) ** 2]))
    loc.on_navigation_start()
    return loc


def run_localizer_bench(route: int = 1, particles: int = 2000, duration: float | None = None, seed: int = 0,
                        progress: bool = True) -> dict:
    """Replay one simulated route through the Localizer and time every call (module docstring)."""
    from tagloc.experiments.runner import cedri_world
    from tagloc.sim.camera import CeilingCameraConfig
    from tagloc.sim.lidar import lidar_preset
    from tagloc.sim.simulation import CameraFrame, Odometry, Scan, SimConfig, Simulation

    world = cedri_world()
    nodes = world.waypoints.route(str(route))
    lidar = lidar_preset("ust10lx")
    camera_cfg = CeilingCameraConfig(camera="d435i_480", rate_hz=10.0)
    max_duration = duration if duration is not None else 600.0
    sim = Simulation(world, nodes, lidar=lidar, camera=camera_cfg, seed=seed,
                     config=SimConfig(max_duration=max_duration, steer_from="ground_truth"))
    loc = s2plus_localizer(world, nodes, lidar, camera_cfg, particles, seed)
    lat: dict[str, list[float]] = {"odom": [], "scan": [], "image": []}
    cpu = 0.0
    errors = []
    next_report = 10.0
    for ev in sim.run():
        if isinstance(ev, Odometry):
            kind, call = "odom", (lambda e=ev: loc.on_odom(e.stamp, e.base_in_odom))
        elif isinstance(ev, Scan):
            kind, call = "scan", (lambda e=ev: loc.on_scan(e.stamp, e.ranges))
        elif isinstance(ev, CameraFrame):
            kind, call = "image", (lambda e=ev: loc.on_image(e.stamp, e.image))
        else:
            continue
        c0, w0 = time.process_time(), time.perf_counter()
        call()
        w1, c1 = time.perf_counter(), time.process_time()
        cpu += c1 - c0
        lat[kind].append(1e3 * (w1 - w0))
        if kind == "scan":
            errors.append(float(np.hypot(*(loc.base_in_map()[:2] - ev.base_in_map[:2]))))
        if progress and ev.stamp >= next_report:
            next_report += 10.0
            print(f"bench localizer: {ev.stamp:5.0f} s of robot time, cpu share so far {cpu / ev.stamp:.3f}",
                  file=sys.stderr)
    robot_time = float(sim.time)
    status = loc.status()
    summary = {
        "cpu_share": cpu / robot_time,
        "latency_ms": {k: _percentiles(v) for k, v in lat.items()},
        "rss_peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "robot_time_s": robot_time,
        "cpu_s": cpu,
        "laser_updates": status.laser_updates,
        "fixes": status.fixes,
        "err_mean_m": float(np.mean(errors)) if errors else None,
        "err_max_m": float(np.max(errors)) if errors else None,
    }
    p99 = max((s["p99"] for s in summary["latency_ms"].values() if s["p99"] is not None), default=0.0)
    summary.update({"bar_cpu_share": CPU_SHARE_BAR, "target_cpu_share": CPU_SHARE_TARGET,
                    "target_p99_ms": P99_TARGET_MS, "meets_bar": summary["cpu_share"] < CPU_SHARE_BAR,
                    "meets_target": summary["cpu_share"] < CPU_SHARE_TARGET and p99 < P99_TARGET_MS})
    config = {"route": route, "particles": particles, "seed": seed, "lidar": "ust10lx", "beams": int(lidar.angles.size),
              "lidar_hz": lidar.rate_hz, "odom_hz": 50.0, "camera": camera_cfg.camera, "camera_hz": camera_cfg.rate_hz,
              "scenario": "S2+", "map": "ground-truth raster, 0.05 m"}
    return {"config": config, "summary": summary}
