"""How much faster than real time the simulator runs, on one core.

Drives route 2 of ``cedri`` (the longest of the three) from ground truth with the UST-10LX at
40 Hz (1081 beams), odometry at 50 Hz on a 200 Hz physics clock, and the ceiling camera at
10 Hz: none, 640×480 and 1920×1080; plus a run with 10 people. Prints a table and writes JSON
with the factor by wall time and by this process's CPU time (fairer on a shared machine).

    python benchmarks/sim_speed.py [--route 2] [--out benchmarks/results/sim_speed.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402

from tagloc.atomic import write_text_atomic
from tagloc.sim.camera import CeilingCameraConfig  # noqa: E402
from tagloc.sim.lidar import lidar_preset  # noqa: E402
from tagloc.sim.people import PeopleConfig  # noqa: E402
from tagloc.sim.robot import robot_preset  # noqa: E402
from tagloc.sim.simulation import Simulation  # noqa: E402
from tagloc.sim.world import load_world  # noqa: E402

CASES = {
    "lidar40+odom50": dict(camera=None, people=0),
    "lidar40+odom50+camera640x480": dict(camera="d435i_480", people=0),
    "lidar40+odom50+camera1920x1080": dict(camera="d435i_1080", people=0),
    "lidar40+odom50+camera640x480+10people": dict(camera="d435i_480", people=10),
}


def run_case(world, nodes, camera, people, seed=0) -> dict:
    cam = CeilingCameraConfig(camera=camera) if camera else None
    sim = Simulation(
        world, nodes, robot_preset("magni"), lidar_preset("ust10lx"), cam, PeopleConfig(count=people), seed
    )
    counts: dict[str, int] = {}
    start, cpu_start = time.perf_counter(), time.process_time()
    for ev in sim.run():
        counts[type(ev).__name__] = counts.get(type(ev).__name__, 0) + 1
    wall = time.perf_counter() - start
    cpu = time.process_time() - cpu_start
    return {
        "sim_seconds": sim.time,
        "wall_seconds": wall,
        "cpu_seconds": cpu,
        "realtime_factor": sim.time / wall,
        "realtime_factor_cpu": sim.time / cpu,
        "events": dict(sorted(counts.items())),
        "goal_reached": sim.goal_reached,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--route", default="2")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "sim_speed.json")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    world = load_world("cedri")
    nodes = world.waypoints.route(args.route)
    run_case(world, world.waypoints.route("0:1"), "d435i_480", 1)  # compile numba kernels, warm caches
    results = {}
    print(f"{'case':42s} {'sim s':>7s} {'wall s':>7s} {'cpu s':>7s} {'× real (wall)':>14s} {'× real (cpu)':>13s}")
    for name, case in CASES.items():
        r = run_case(world, nodes, **case)
        results[name] = r
        print(
            f"{name:42s} {r['sim_seconds']:7.1f} {r['wall_seconds']:7.2f} {r['cpu_seconds']:7.2f} "
            f"{r['realtime_factor']:14.1f} {r['realtime_factor_cpu']:13.1f}"
        )
    report = {
        "benchmark": "sim_speed",
        "world": "cedri",
        "route": args.route,
        "threads": 1,
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
        "results": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out, json.dumps(report, indent=2, sort_keys=True) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
