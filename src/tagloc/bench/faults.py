"""A fault matrix for :class:`tagloc.localizer.Localizer` in the simulator (issue 16, part 3).

Each fault is injected between the simulator and the Localizer, ``FAULT_AT`` seconds into a
CeDRI route driven out and back ``LOOPS`` times, while the robot steers from its own estimate
(a lost filter sends it the wrong way). With markers the config is the S2+ scenario's
(``fuse+inject`` on every 10 Hz frame); the ``-amcl`` twin renders no frames.

====  =====================================================================
F1    LiDAR dropout, 2 s (no scans)
F2    LiDAR dropout, 10 s
F3    camera dropout, 30 s (no frames)
F4    wheel slip: the odometry jumps 0.5 m forward
F5    wheel slip: odometry scale error +20 % for 5 s
F6    clock jump: every stamp from then on is 100 s earlier (a clock reset)
F7    a marker removed: the one nearest the route's middle is not rendered
F8    lights off: no marker detections within 4 m of the route's middle
F9    furniture moved after mapping: the cabinet nearest the route stands 1 m along its long
      side from where the map has it, for the whole run (:func:`move_cabinet`)
====  =====================================================================

Per run: ``max_err_m`` after the fault starts, ``recovered_after_s`` (from the fault's end
until the error is below 0.1 m for good; None if never), ``recovered_after_fix_s`` (the same,
from the first applied fix after the fault's end), and ``goal_reached`` (within 0.5 m).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from tagloc.bench.soak import loop_route

#: Robot time [s] at which every fault starts.
FAULT_AT = 10.0
#: The route is driven out and back this many times (:func:`tagloc.bench.soak.loop_route`).
LOOPS = 2
#: Recovery threshold [m] and goal tolerance [m].
RECOVERED_M = 0.1
GOAL_TOLERANCE = 0.5
#: name: (kind, duration [s]).
FAULTS = {
    "F1": ("lidar_dropout", 2.0), "F2": ("lidar_dropout", 10.0), "F3": ("camera_dropout", 30.0),
    "F4": ("odom_jump", 0.0), "F5": ("odom_scale", 5.0), "F6": ("clock_jump", 0.0),
    "F7": ("marker_removed", 0.0), "F8": ("lights_off", 0.0), "F9": ("furniture_moved", 0.0),
}
#: The issue's bar with markers: recovered within this many seconds of the next applied fix, and the goal
#: reached in at least this share of the runs.
BAR_RECOVER_S = 5.0
BAR_GOAL_RATE = 0.95
#: How far [m] F9 moves the cabinet.
FURNITURE_SHIFT_M = 1.0


def recovery(t, err, start: float, fix_t: float | None) -> tuple[float | None, float | None]:
    """Seconds from ``start`` (and from ``fix_t``) until ``err`` stays below RECOVERED_M; None if never."""
    after = t >= start
    if not after.any():
        return None, None
    bad = np.flatnonzero(after & (err >= RECOVERED_M))
    if not bad.size:
        back = float(t[after][0])
    elif bad[-1] + 1 < len(t):
        back = float(t[bad[-1] + 1])
    else:
        return None, None
    return back - start, None if fix_t is None else max(0.0, back - fix_t)


def summarize(runs: list[dict]) -> dict:
    """Per fault and twin (``F1``, ``F1-amcl``, ...): runs, worst figures, goal rate and the bar.

    ``max_err_m`` is the largest over the runs and ``recovered_after_s`` / ``recovered_after_fix_s``
    the longest (None when a run never recovered). ``meets_bar`` (runs with markers only) needs every
    run recovered within :data:`BAR_RECOVER_S` of the next fix and a goal rate of at least
    :data:`BAR_GOAL_RATE`.
    """
    groups: dict[str, list[dict]] = {}
    for r in runs:
        groups.setdefault(r["fault"] + ("" if r["markers"] else "-amcl"), []).append(r)

    def worst(rows, key):
        values = [r[key] for r in rows]
        return None if any(v is None for v in values) else max(values)

    out = {}
    for name, rows in groups.items():
        goal_rate = sum(r["goal_reached"] for r in rows) / len(rows)
        row = {"runs": len(rows), "max_err_m": max(r["max_err_m"] for r in rows),
               "recovered_after_s": worst(rows, "recovered_after_s"), "goal_rate": goal_rate}
        if rows[0]["markers"]:
            fix = worst(rows, "recovered_after_fix_s")
            row["recovered_after_fix_s"] = fix
            row["meets_bar"] = fix is not None and fix <= BAR_RECOVER_S and goal_rate >= BAR_GOAL_RATE
        out[name] = row
    return out


def move_cabinet(world, nodes: list[int], shift: float = FURNITURE_SHIFT_M):
    """``world`` with its cabinet nearest the route through ``nodes`` moved ``shift`` [m] along its long side.

    The direction (+ or −) is the first that keeps every corner inside the outline and clear of the
    other obstacles. Returns the new world and the cabinet's name; the map made from the old world
    still has the cabinet where it was.
    """
    from tagloc.sim.world import OBSTACLE, point_segment_distance, points_in_polygon, polyline_segments

    graph = world.waypoints
    path = polyline_segments(graph.poses[[graph.index(i) for i in nodes], :2], False)
    cabinets = [o for o in world.obstacles if o.kind == "cabinet"]
    ob = min(cabinets, key=lambda o: point_segment_distance(o.polygon, path).min())
    edges = np.diff(np.vstack([ob.polygon, ob.polygon[:1]]), axis=0)
    axis = edges[np.argmax(np.hypot(*edges.T))]
    axis = axis / np.hypot(*axis)
    others = [o for o in world.obstacles if o is not ob]
    for sign in (1.0, -1.0):
        moved = ob.polygon + sign * shift * axis
        inner = moved.mean(axis=0) + 0.99 * (moved - moved.mean(axis=0))  # corners on a wall count as inside
        if points_in_polygon(inner, world.outline).all() and not any(
                points_in_polygon(inner, o.polygon).any() or points_in_polygon(o.polygon, moved).any()
                for o in others):
            break
    else:
        raise ValueError(f"cabinet {ob.name} cannot move {shift} m along its long side")
    old = polyline_segments(ob.polygon, True)
    segments = world.segments.copy()
    hit = (world.segment_kind == OBSTACLE) & (segments[:, None, :] == old[None]).all(axis=2).any(axis=1)
    segments[hit] += np.tile(sign * shift * axis, 2)
    obstacles = tuple(dataclasses.replace(o, polygon=moved) if o is ob else o for o in world.obstacles)
    return dataclasses.replace(world, segments=np.ascontiguousarray(segments), obstacles=obstacles), ob.name


def run_fault(fault: str, markers: bool, route: int = 1, seed: int = 0, particles: int = 1000) -> dict:
    """One run of ``fault`` (a key of :data:`FAULTS`) with or without markers (module docstring)."""
    from tagloc.experiments.runner import cedri_world, localizer_config
    from tagloc.experiments.scenarios import SCENARIOS
    from tagloc.geometry import compose, relative
    from tagloc.localizer import LaserSpec, Localizer
    from tagloc.markers.camera import camera_preset
    from tagloc.markers.database import MarkerDatabase
    from tagloc.sim.camera import CeilingCamera, CeilingCameraConfig
    from tagloc.sim.lidar import lidar_preset
    from tagloc.sim.simulation import GroundTruth, Odometry, Scan, SimConfig, Simulation, start_pose
    from tagloc.sim.world import rasterize

    kind, length = FAULTS[fault]
    world = cedri_world()
    graph = world.waypoints
    nodes = loop_route(graph.route(str(route)), LOOPS)
    middle = graph.poses[graph.index(nodes[len(nodes) // 2]), :2]
    lidar = lidar_preset("ust10lx")
    camera_cfg = CeilingCameraConfig(camera="d435i_480", rate_hz=10.0)
    db = world.marker_database()
    rendered = db
    if kind == "marker_removed":
        gone = min(db, key=lambda m: math.hypot(m.x - middle[0], m.y - middle[1])).id
        rendered = MarkerDatabase([m for m in db if m.id != gone], source=f"{db.source} without marker {gone}")
    camera = CeilingCamera(camera_cfg, markers=rendered, ceiling_height=world.ceiling_height)
    duration = 4.0 * graph.path_length(nodes) / 0.5 + 30.0
    sim_world, moved = move_cabinet(world, nodes) if kind == "furniture_moved" else (world, None)
    sim = Simulation(sim_world, nodes, lidar=lidar, seed=seed, config=SimConfig(max_duration=duration,
                                                                             steer_from="estimate"))
    cfg = localizer_config(SCENARIOS["S2+"], camera_cfg.dictionary)
    cfg = dataclasses.replace(cfg, amcl=dataclasses.replace(cfg.amcl, min_particles=particles,
                                                            max_particles=particles))
    loc = Localizer(cfg, rasterize(world, 0.05), LaserSpec(lidar.angles, lidar.range_min, lidar.range_max,
                                                           tuple(lidar.laser_in_base)),
                    markers=db, camera=camera_preset(camera_cfg.camera), camera_in_base=camera_cfg.camera_in_base,
                    rng=np.random.default_rng(seed))
    loc.set_pose(start_pose(world, nodes), np.diag([0.05**2, 0.05**2, math.radians(3.0) ** 2]))
    loc.on_navigation_start()
    rng_camera = np.random.default_rng(seed + 1)
    end = FAULT_AT + length
    reported, last_true, jumped = None, None, False  # the odometry the Localizer is given
    gt = start_pose(world, nodes)
    t_s, err_s = [], []
    fix_after = None
    next_frame = 0.0
    for ev in sim.run():
        t = ev.stamp
        shift = -100.0 if kind == "clock_jump" and t >= FAULT_AT else 0.0
        if isinstance(ev, GroundTruth):
            gt = ev.base_in_map
        elif isinstance(ev, Odometry):
            true = ev.base_in_odom
            if reported is None:
                reported = true.copy()
            else:
                delta = relative(last_true, true)
                if kind == "odom_scale" and FAULT_AT <= t < end:
                    delta = delta * [1.2, 1.2, 1.0]
                reported = compose(reported, delta)
            if kind == "odom_jump" and t >= FAULT_AT and not jumped:
                reported, jumped = compose(reported, [0.5, 0.0, 0.0]), True
            last_true = true
            loc.on_odom(t + shift, reported)
            est = loc.base_in_map()
            t_s.append(t)
            err_s.append(float(np.hypot(*(est[:2] - gt[:2]))))
            if markers and t + 1e-9 >= next_frame:
                next_frame += 0.1
                dark = kind == "lights_off" and t >= FAULT_AT and math.hypot(*(gt[:2] - middle)) < 4.0
                blind = kind == "camera_dropout" and FAULT_AT <= t < end
                if not (dark or blind):
                    robot = sim.robot
                    image = camera.render(gt, rng_camera, turn_rate=robot.w, accel=(robot.accel, robot.v * robot.w))
                    out = loc.on_image(t + shift, image)
                    if out is not None and out.fate == "applied":
                        sim.set_estimate(loc.base_in_map())
                        if fix_after is None and t >= end:
                            fix_after = t
        elif isinstance(ev, Scan):
            if kind == "lidar_dropout" and FAULT_AT <= ev.stamp < end:
                continue
            if loc.on_scan(ev.stamp + shift, ev.ranges):
                sim.set_estimate(loc.base_in_map())
    t_a, err_a = np.asarray(t_s), np.asarray(err_s)
    rec, rec_fix = recovery(t_a, err_a, end, fix_after)
    goal = graph.poses[graph.index(nodes[-1]), :2]
    after = t_a >= FAULT_AT
    return {"fault": fault, "kind": kind, "markers": markers, "route": route, "seed": seed,
            "max_err_m": float(err_a[after].max()) if after.any() else None,
            "recovered_after_s": rec, "recovered_after_fix_s": rec_fix,
            "goal_reached": bool(sim.goal_reached and np.hypot(*(sim.base_in_map[:2] - goal)) < GOAL_TOLERANCE),
            "duration_s": float(sim.time), "cabinet_moved": moved, "status_drops": loc.status().drops,
            "fixes_applied": loc.status().fixes_applied}

