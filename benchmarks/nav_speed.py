"""CPU time of the navigation stack's hot steps on the CeDRI map, against the issue's bars.

* costmap update from one scan: mark + clear with a UST-10LX scan (1081 beams) and inflate the
  6 m × 6 m local window at 5 cm (``Costmap.update_scan`` + ``Costmap.local``); bar ≤ 2 ms;
* local planner step: one ``DWAPlanner.compute`` on that window (20 Hz control); bar ≤ 5 ms;
* global plan: A* over the whole map from one end of route 2 to the other.

Times are this thread's CPU time (``time.thread_time``), medians over the poses of route 2 with 10
people in view, so other processes on a shared machine do not count.

    python benchmarks/nav_speed.py [--out docs/results/nav_speed.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from tagloc.planning.navigator import Navigator  # noqa: E402
from tagloc.sim.lidar import Lidar, lidar_preset  # noqa: E402
from tagloc.sim.people import People, PeopleConfig  # noqa: E402
from tagloc.sim.robot import robot_preset  # noqa: E402
from tagloc.sim.simulation import nav_config_for  # noqa: E402
from tagloc.sim.world import load_world, rasterize  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=None)
    args = p.parse_args()
    world = load_world("cedri")
    grid = rasterize(world, 0.05)
    cfg = nav_config_for(robot_preset("magni"))
    nav = Navigator(grid, cfg)
    lidar_cfg = lidar_preset("ust10lx")
    lidar = Lidar(lidar_cfg, world)
    rng = np.random.default_rng(5)
    people = People(PeopleConfig(count=10), world, rng)
    graph = world.waypoints
    nodes = graph.route("2")
    pts = graph.poses[[graph.index(i) for i in nodes], :2]
    poses = []
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        yaw = np.arctan2(*(b - a)[::-1])
        for t in np.linspace(0.0, 1.0, 8, endpoint=False):
            poses.append([*(a + t * (b - a)), yaw])
    goal = np.array([*pts[-1], 0.0])
    nav.set_goal(goal)
    nav._make_plan(0.0, np.array(poses[0]))  # loads the compiled kernels
    t0 = time.thread_time()
    plan_ok = nav._make_plan(0.0, np.array(poses[0]))
    plan_s = time.thread_time() - t0
    update, step = [], []
    for k, pose in enumerate(poses):
        stamp = 0.05 * k
        people.advance(0.05)
        ranges = lidar.scan(pose, rng, people.circles())
        c0 = time.thread_time()
        nav.costmap.update_scan(stamp, pose, lidar_cfg.angles, ranges, lidar_cfg.range_min, lidar_cfg.range_max)
        local = nav.costmap.local(stamp, pose[:2])
        c1 = time.thread_time()
        rest = nav._prune(np.asarray(pose[:2]))
        nav.local_planner.compute(pose, (0.8, 0.0), local, nav._local_plan(rest, local), goal)
        c2 = time.thread_time()
        update.append(c1 - c0)
        step.append(c2 - c1)
    summary = {
        "costmap_update_ms_median": float(np.median(update) * 1e3),
        "costmap_update_ms_p95": float(np.percentile(update, 95) * 1e3),
        "local_step_ms_median": float(np.median(step) * 1e3),
        "local_step_ms_p95": float(np.percentile(step, 95) * 1e3),
        "global_plan_ms": float(plan_s * 1e3) if plan_ok else None,
        "samples": len(poses),
        "window_m": [cfg.costmap.width, cfg.costmap.height],
        "resolution_m": grid.resolution,
        "beams": int(lidar_cfg.num_beams),
        "python": platform.python_version(),
    }
    print(json.dumps(summary, indent=1))
    if args.out:
        target = Path(args.out)
        target.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile("w", dir=target.parent, delete=False, suffix=".tmp") as f:
            json.dump(summary, f, indent=1, sort_keys=True)
        os.replace(f.name, target)


if __name__ == "__main__":
    main()
