"""A soak of :class:`tagloc.localizer.Localizer` (``tagloc bench soak``, issue 16 part 4).

The simulated CeDRI robot drives one route back and forth (out, then back along the same
nodes, again and again) for hours of robot time, with people walking and the ceiling markers
in view, through one Localizer: odometry at 50 Hz, 1081-beam UST-10LX scans at 40 Hz and
640×480 frames at ``camera_hz`` (our policy, ``fuse+inject`` on every frame). The robot steers
from ground truth, so a lost filter cannot end the run early. Per window of ``window_s``
seconds of robot time it records:

- ``rss_mb``: the process's resident memory at the window's end (``/proc/self/statm``; the
  simulator included, so an upper bound on the Localizer's);
- ``p50_ms`` / ``p99_ms`` / ``max_ms``: the wall time of the Localizer calls of the window (all
  kinds), which on a shared machine includes waiting for a core;
- ``cpu_p50_ms`` / ``cpu_p99_ms`` / ``cpu_max_ms``: the CPU time of the same calls
  (``time.process_time_ns`` around each call: all threads of the process, so OpenCV's workers
  count too), which does not include waiting for a core;
- ``err_mean_m`` / ``err_max_m``: the distance from the estimate to ground truth at each scan;
- the laser updates, applied fixes and drops of the window;
- ``loadavg``: the machine's 1, 5 and 15 minute load averages at the window's end (the cores
  may be shared, which shows in the latency);
- ``probe_cpu_ms``: the median CPU time of a fixed piece of work, :meth:`Localizer.detect
  <tagloc.localizer.Localizer.detect>` on the same frame (the run's first frame with a marker),
  timed every :data:`PROBE_EVERY_S` of robot time. It changes nothing, and it only slows down when
  the machine does (other jobs on the cores, their caches and memory bus), so ``cpu_p99_rel``,
  ``cpu_p99_ms`` over it, is the Localizer's CPU p99 in units of the machine's speed of the moment:
  the figure to judge flat latency by on a shared machine;
- ``state_items``: the size of the Localizer's state at the window's end (:func:`state_items`), a
  count that does not depend on the machine at all: a list or history that grows with the time run
  shows in it.

``summary`` has ``rss_growth`` (RSS at the end of the last window over that at the end of the
first, minus 1), ``p99_ms``, ``cpu_p99_ms``, ``probe_cpu_ms``, ``cpu_p99_rel``, ``load_1min``,
``state_items`` and ``err_mean_m`` (one value per window), the flatness of the three p99 series
(:func:`flatness`: ``p99_flatness``, ``cpu_p99_flatness`` and ``cpu_p99_rel_flatness``), and the
totals.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections import Counter, deque

import numpy as np

from tagloc.errors import InputError
from tagloc.experiments.faults import loop_route

#: The issue's bar on memory growth after the first window.
RSS_GROWTH_BAR = 0.05
#: Robot time [s] between two timings of the probe (``probe_cpu_ms``).
PROBE_EVERY_S = 5.0


def current_rss_mb() -> float:
    """Resident memory of this process now [MiB] (Linux ``/proc/self/statm``)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def state_items(obj) -> int:
    """How much state ``obj`` holds: the lengths of all containers reachable from it, summed.

    Walks the attributes of tagloc objects and the items of lists, tuples, sets, dicts and deques
    (each object once); a numpy array counts its size, a container its length. Objects of other
    packages (OpenCV's detector, numpy's generator) are not entered.
    """
    seen: set[int] = set()
    stack = [obj]
    total = 0
    while stack:
        o = stack.pop()
        if id(o) in seen:
            continue
        seen.add(id(o))
        if isinstance(o, np.ndarray):
            total += o.size
        elif isinstance(o, (list, tuple, set, frozenset, deque)):
            total += len(o)
            stack.extend(o)
        elif isinstance(o, dict):
            total += len(o)
            stack.extend(o.keys())
            stack.extend(o.values())
        elif type(o).__module__.startswith("tagloc."):
            stack.extend(getattr(o, "__dict__", {}).values())
            stack.extend(getattr(o, s) for s in getattr(type(o), "__slots__", ()) if hasattr(o, s))
    return total


def flatness(p99_ms: list[float], window_s: float) -> dict:
    """How flat a per-window p99 series is.

    Parameters
    ----------
    p99_ms : list of float, length W >= 1
        One p99 [ms] per window, in order.
    window_s : float
        The window length [s] of robot time.

    Returns
    -------
    dict
        ``last_over_first``: the last window's p99 over the first's; ``slope_per_h``: the
        least-squares slope of p99 against the window's end time, as a fraction of the mean p99
        per hour of robot time (0 for one window); ``max_over_min``: the largest p99 over the
        smallest.
    """
    v = np.asarray(p99_ms, float)
    t_h = window_s * np.arange(1, v.size + 1) / 3600.0
    slope = float(np.polyfit(t_h, v, 1)[0]) / float(v.mean()) if v.size > 1 else 0.0
    return {"last_over_first": float(v[-1] / v[0]), "slope_per_h": slope, "max_over_min": float(v.max() / v.min())}


def _percentiles(prefix: str, v: np.ndarray) -> dict:
    return {f"{prefix}p50_ms": float(np.percentile(v, 50)) if v.size else None,
            f"{prefix}p99_ms": float(np.percentile(v, 99)) if v.size else None,
            f"{prefix}max_ms": float(v.max()) if v.size else None}


def _window_record(t_end, rss, lat, cpu, probe, state, errors, updates, fixes, drops) -> dict:
    v = np.asarray(lat, float)
    cpu_p = _percentiles("cpu_", np.asarray(cpu, float))
    probe_ms = float(np.median(probe)) if probe else None
    rel = cpu_p["cpu_p99_ms"] / probe_ms if probe_ms and cpu_p["cpu_p99_ms"] is not None else None
    return {"t_end_s": float(t_end), "rss_mb": rss, "loadavg": list(os.getloadavg()), "events": int(v.size),
            **_percentiles("", v), **cpu_p, "probe_cpu_ms": probe_ms, "probes": len(probe), "cpu_p99_rel": rel,
            "state_items": int(state),
            "err_mean_m": float(np.mean(errors)) if errors else None,
            "err_max_m": float(np.max(errors)) if errors else None,
            "laser_updates": int(updates), "fixes": dict(fixes), "drops": dict(drops)}


def run_soak(hours: float = 2.0, route: int = 1, particles: int = 1000, people: int = 4, camera_hz: float = 10.0,
             window_s: float = 600.0, seed: int = 0, progress: bool = True, json_path=None) -> dict:
    """Drive ``hours`` of robot time through one Localizer and measure it per window (module docstring).

    With ``json_path`` the result so far is written there (atomically) after every window, so an
    interrupted soak keeps its complete windows. A last window shorter than half of ``window_s``
    is not reported.
    """
    import json

    from tagloc.atomic import write_text_atomic as write_atomic
    from tagloc.bench.localizer import s2plus_localizer
    from tagloc.experiments.runner import cedri_world
    from tagloc.sim.camera import CeilingCameraConfig
    from tagloc.sim.lidar import lidar_preset
    from tagloc.sim.people import PeopleConfig
    from tagloc.sim.robot import RobotConfig
    from tagloc.sim.simulation import CameraFrame, Odometry, Scan, SimConfig, Simulation

    if not (hours > 0 and window_s > 0):
        raise InputError(f"hours={hours} and window_s={window_s} must be > 0")
    duration = 3600.0 * hours
    world = cedri_world()
    nodes = world.waypoints.route(str(route))
    leg_s = world.waypoints.path_length(nodes) / RobotConfig().max_vel_x  # at top speed: enough legs for sure
    route_nodes = loop_route(nodes, int(math.ceil(duration / (2.0 * leg_s))) + 1)
    lidar = lidar_preset("ust10lx")
    camera_cfg = CeilingCameraConfig(camera="d435i_480", rate_hz=camera_hz)
    sim = Simulation(world, route_nodes, lidar=lidar, camera=camera_cfg, people=PeopleConfig(count=people), seed=seed,
                     config=SimConfig(max_duration=duration, steer_from="ground_truth"))
    loc = s2plus_localizer(world, route_nodes, lidar, camera_cfg, particles, seed)
    config = {"hours": hours, "route": route, "route_nodes": len(route_nodes), "particles": particles,
              "people": people, "camera_hz": camera_hz, "window_s": window_s, "seed": seed, "lidar": "ust10lx",
              "lidar_hz": lidar.rate_hz, "odom_hz": 50.0, "scenario": "S2+", "steer_from": "ground_truth"}
    windows = []
    lat: list[float] = []
    cpu: list[float] = []
    probe: list[float] = []
    probe_image = None
    next_probe = 0.0
    errors: list[float] = []
    base = loc.status()
    next_window = window_s
    wall0 = time.perf_counter()

    def result() -> dict:
        return {"config": config, "summary": _summary(windows, loc, sim, time.perf_counter() - wall0, window_s),
                "windows": windows}

    def close(t_end):
        nonlocal lat, cpu, probe, errors, base
        s = loc.status()
        fixes = Counter(s.fixes)
        fixes.subtract(base.fixes)
        drops = Counter(s.drops)
        drops.subtract(base.drops)
        windows.append(_window_record(t_end, current_rss_mb(), lat, cpu, probe, state_items(loc), errors,
                                      s.laser_updates - base.laser_updates, +fixes, +drops))
        lat, cpu, probe, errors, base = [], [], [], [], s
        if json_path is not None:
            write_atomic(json_path, json.dumps(result(), indent=1) + "\n")
        if progress:
            w = windows[-1]
            print(f"bench soak: {t_end:6.0f} s robot time, {time.perf_counter() - wall0:6.0f} s wall, "
                  f"RSS {w['rss_mb']:.0f} MB, p99 {w['p99_ms']:.2f} ms (CPU {w['cpu_p99_ms']:.2f} ms = "
                  f"{w['cpu_p99_rel'] or math.nan:.2f} probes), load {w['loadavg'][0]:.1f}, "
                  f"error {w['err_mean_m']:.3f} m",
                  file=sys.stderr)

    for ev in sim.run():
        if ev.stamp >= next_window:
            close(next_window)
            next_window += window_s
            if next_window > duration + 1e-9:
                break
        if isinstance(ev, Odometry):
            call, args = loc.on_odom, (ev.stamp, ev.base_in_odom)
        elif isinstance(ev, Scan):
            call, args = loc.on_scan, (ev.stamp, ev.ranges)
        elif isinstance(ev, CameraFrame):
            call, args = loc.on_image, (ev.stamp, ev.image)
        else:
            continue
        c0, t0 = time.process_time_ns(), time.perf_counter_ns()
        out = call(*args)
        t1, c1 = time.perf_counter_ns(), time.process_time_ns()
        lat.append(1e-6 * (t1 - t0))
        cpu.append(1e-6 * (c1 - c0))
        if probe_image is None and isinstance(ev, CameraFrame) and out is not None:
            probe_image = ev.image.copy()  # on_image returned a FixOutcome: a marker was detected
        if probe_image is not None and ev.stamp >= next_probe:
            next_probe = ev.stamp + PROBE_EVERY_S
            c0 = time.process_time_ns()
            loc.detect(probe_image)
            probe.append(1e-6 * (time.process_time_ns() - c0))
        if isinstance(ev, Scan):
            errors.append(float(np.hypot(*(loc.base_in_map()[:2] - ev.base_in_map[:2]))))
    if next_window <= duration + 1e-9 and (float(sim.time) - (next_window - window_s) >= 0.5 * window_s
                                           or not windows):
        close(float(sim.time))
    return result()


def _summary(windows, loc, sim, wall, window_s) -> dict:
    """The soak's summary (module docstring) from its windows so far."""
    first, last = windows[0]["rss_mb"], windows[-1]["rss_mb"]
    status = loc.status()
    events = sum(w["events"] for w in windows)
    robot_time = windows[-1]["t_end_s"]
    rel = [w["cpu_p99_rel"] for w in windows]
    return {
        "robot_time_s": robot_time, "wall_s": wall, "windows": len(windows),
        "rss_first_mb": first, "rss_last_mb": last, "rss_growth": last / first - 1.0,
        "p99_ms": [w["p99_ms"] for w in windows], "cpu_p99_ms": [w["cpu_p99_ms"] for w in windows],
        "probe_cpu_ms": [w["probe_cpu_ms"] for w in windows], "cpu_p99_rel": rel,
        "load_1min": [w["loadavg"][0] for w in windows], "state_items": [w["state_items"] for w in windows],
        "p99_flatness": flatness([w["p99_ms"] for w in windows], window_s),
        "cpu_p99_flatness": flatness([w["cpu_p99_ms"] for w in windows], window_s),
        "cpu_p99_rel_flatness": flatness(rel, window_s) if None not in rel else None,
        "err_mean_m": [w["err_mean_m"] for w in windows],
        "err_max_m": max(w["err_max_m"] for w in windows if w["err_max_m"] is not None),
        "events": events, "events_per_robot_s": events / robot_time, "events_per_wall_s": events / wall,
        "laser_updates": status.laser_updates, "fixes": status.fixes, "drops": status.drops,
        "collision": bool(sim.collision_ticks > 0), "bar_rss_growth": RSS_GROWTH_BAR,
        "meets_rss_bar": last / first - 1.0 < RSS_GROWTH_BAR,
    }

