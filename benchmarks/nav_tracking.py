"""Does the navigation stack's people tracker see the people near the robot, and how well?

Drives routes 1–3 of ``cedri`` with ``--drive nav`` among 10 blind walkers (steering from ground
truth, no camera: only the LiDAR and the stack run). At every scan, each person within 4 m of the
laser whose centre's beam returns on them (in the field of view and not hidden) is scored against
the nearest track of :class:`tagloc.planning.tracking.PeopleTracker`: tracked when it lies within
0.3 m; then its position error, and, for people walking faster than 0.3 m/s, the error of the
tracked velocity against the true one (their positions one scan apart).

    python benchmarks/nav_tracking.py [--max-range 6.0] [--out docs/results/nav_tracking.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from tagloc.atomic import write_text_atomic
from tagloc.planning.tracking import TrackerConfig
from tagloc.sim.lidar import lidar_preset
from tagloc.sim.people import PeopleConfig
from tagloc.sim.robot import robot_preset
from tagloc.sim.simulation import Scan, SimConfig, Simulation, nav_config_for
from tagloc.sim.world import load_world

NEAR = 4.0
TRACKED = 0.3


def score_run(world, route: str, seed: int, max_range: float) -> np.ndarray:
    """Rows (K, 4): distance [m], position error [m], velocity error [m/s], true speed [m/s]."""
    robot, lidar = robot_preset("magni"), lidar_preset("ust10lx")
    nav = nav_config_for(robot)
    nav = dataclasses.replace(nav, tracker=dataclasses.replace(TrackerConfig(), max_range=max_range))
    sim = Simulation(world, world.waypoints.route(route), robot=robot, lidar=lidar, people=PeopleConfig(count=10),
                     seed=seed, config=SimConfig(drive="nav", steer_from="ground_truth"), nav=nav)
    lx, ly, lyaw = lidar.laser_in_base
    rows, prev = [], None
    for ev in sim.run():
        if not isinstance(ev, Scan):
            continue
        circles = sim.people.circles().copy()
        if prev is not None:
            vel = (circles[:, :2] - prev[1][:, :2]) / (ev.stamp - prev[0])
            x, y, yaw = ev.base_in_map
            laser = np.array([x + math.cos(yaw) * lx - math.sin(yaw) * ly, y + math.sin(yaw) * lx + math.cos(yaw) * ly])
            tracks = sim.navigator.tracker.predict(ev.stamp)
            for k, (px, py, pr) in enumerate(circles):
                d = math.hypot(px - laser[0], py - laser[1])
                if d > NEAR:
                    continue
                bearing = (math.atan2(py - laser[1], px - laser[0]) - yaw - lyaw + math.pi) % (2 * math.pi) - math.pi
                i = int(np.argmin(np.abs(lidar.angles - bearing)))
                if abs(lidar.angles[i] - bearing) > 0.01 or abs(ev.ranges[i] - (d - pr)) > 0.1:
                    continue  # out of the field of view, or hidden
                if len(tracks):
                    j = int(np.argmin(np.hypot(tracks[:, 0] - px, tracks[:, 1] - py)))
                    rows.append((d, math.hypot(tracks[j, 0] - px, tracks[j, 1] - py),
                                 float(np.hypot(*(tracks[j, 2:4] - vel[k]))), float(np.hypot(*vel[k]))))
                else:
                    rows.append((d, math.inf, math.inf, float(np.hypot(*vel[k]))))
        prev = (ev.stamp, circles)
    return np.asarray(rows, float).reshape(-1, 4)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--max-range", type=float, default=TrackerConfig().max_range, help="the tracker's max_range [m]")
    p.add_argument("--out", default=None, help="write the figures here as JSON")
    args = p.parse_args()
    world = load_world("cedri")
    rows = np.vstack([score_run(world, route, seed, args.max_range) for seed, route in enumerate(("1", "2", "3"))])
    tracked = rows[rows[:, 1] < TRACKED]
    walking = tracked[tracked[:, 3] > 0.3]
    out = {
        "max_range_m": args.max_range,
        "visible_person_scans": len(rows),
        "tracked_share": float(np.mean(rows[:, 1] < TRACKED)),
        "position_error_median_m": float(np.median(tracked[:, 1])),
        "position_error_p95_m": float(np.percentile(tracked[:, 1], 95)),
        "velocity_error_median_mps": float(np.median(walking[:, 2])),
        "velocity_error_p95_mps": float(np.percentile(walking[:, 2], 95)),
    }
    print(json.dumps(out, indent=1))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(args.out, json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
