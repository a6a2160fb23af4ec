"""The navigation benchmark (``tagloc nav bench``, issue 14 part 6).

Random start/goal pairs over the free space of ``cedri``, each driven by the navigation stack
(``--drive nav``) on the Localizer's estimate with the ceiling markers (scenario S2+: ``fuse+inject``
on every frame), among 0, 5 and 10 people, as :func:`tagloc.experiments.runner.run_one` runs a
scenario. People are ``walking`` per count walking the corridors, and ``standing`` more standing
still in them (some in the robot's way). The walkers are ``pedestrians``: ``reactive`` (default:
they slow, stop and step aside for a robot ahead of them, ``PeopleConfig.reactive``) or ``blind``
(they walk their way, into the robot).

Pairs: points drawn uniformly over the building, kept when their clearance to every wall and
obstacle is at least ``FREE_CLEARANCE``, at least ``MIN_PAIR_DISTANCE`` apart, and connected for the
robot; yaw uniform. The **shortest path** of a pair is A* on the static costmap with
``cost_factor = 0`` (octile length through cells the robot's centre may take), shortened by
pulling the string (from each kept point, the following points are skipped while the straight
segment to them keeps the inscribed radius from the map's lethal cells): a close upper bound of the true
shortest path.

Per run: ``success`` (the stack arrived, ground truth within ``GOAL_TOLERANCE`` of the goal),
``static_collision`` (a bump into a wall, door or cabinet), ``person_contact`` (the footprint touched
a person at any time; also counted when the robot is at rest and a person walks into it, as the
issue defines a hit), ``person_contacts_by_robot`` (contacts that started with the robot closing
the gap faster than the person: it drove into them), ``path_ratio`` (the driven length over the
shortest path, successful runs),
``time_to_goal_s``, ``recoveries``, the median local step and costmap update [ms] of the navigator
(thread CPU time), and ``cpu_share`` (the navigator's CPU time over the whole run's: simulator,
Localizer and navigator in one thread).
"""

from __future__ import annotations

import math
import time

import numpy as np

from tagloc.atomic import save_figure_atomic
from tagloc.errors import InputError

#: Start and goal points keep at least this clearance to the walls [m].
FREE_CLEARANCE = 0.45
#: Start and goal are at least this far apart [m].
MIN_PAIR_DISTANCE = 3.0
#: People counts of the benchmark (the issue's).
PEOPLE = (0, 5, 10)
#: The issue's bars.
BARS = {"success_rate": {0: 0.98, 10: 0.95}, "static_collision_rate": 0.0, "person_contact_rate": 0.01,
        "path_ratio_median": 1.15, "local_step_ms_median": 5.0, "costmap_update_ms_median": 2.0}


def _string_pull(clearance, path: np.ndarray, radius: float) -> np.ndarray:
    """Shorten the polyline ``path`` (K, 2): from each kept point go on to the next point while the
    straight segment to it keeps ``radius`` from every wall (``clearance`` (N, 2) → (N,) [m], sampled
    every 2 cm)."""

    def clear(a, b) -> bool:
        n = max(2, int(math.ceil(np.hypot(*(b - a)) / 0.02)) + 1)
        return float(clearance(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)).min()) >= radius

    out, i = [path[0]], 0
    while i < len(path) - 1:
        j = i + 1
        while j + 1 < len(path) and clear(path[i], path[j + 1]):
            j += 1
        out.append(path[j])
        i = j
    return np.asarray(out)


def sample_pairs(world, grid, count: int, rng: np.random.Generator, inscribed_radius: float = 0.26) -> list[dict]:
    """``count`` start/goal pairs: ``start``, ``goal`` (3,) [m, rad] and ``shortest_m`` (see the module doc)."""
    from tagloc.planning.costmap import Costmap, CostmapConfig
    from tagloc.planning.grid_planner import GlobalPlannerConfig, GridPlanner

    cm = Costmap(grid, CostmapConfig(robot_radius=inscribed_radius - CostmapConfig().footprint_padding))
    planner = GridPlanner(grid.resolution, grid.origin, cm.config.inscribed_radius,
                          GlobalPlannerConfig(cost_factor=0.0))
    x0, x1, y0, y1 = world.bounds
    pairs = []
    for _ in range(200 * count):
        if len(pairs) == count:
            break
        xy = np.column_stack([rng.uniform(x0, x1, 2), rng.uniform(y0, y1, 2)])
        yaw = rng.uniform(-math.pi, math.pi, 2)
        if not world.contains(xy).all() or world.clearance(xy).min() < FREE_CLEARANCE:
            continue
        if np.hypot(*(xy[1] - xy[0])) < MIN_PAIR_DISTANCE:
            continue
        path = planner.plan(cm.static_costs, xy[0], xy[1])
        if path is None:
            continue
        pulled = _string_pull(cm.static_clearance, np.vstack([xy[0], path, xy[1]]), inscribed_radius)
        pairs.append({"start": [*xy[0], yaw[0]], "goal": [*xy[1], yaw[1]],
                      "shortest_m": float(np.sum(np.hypot(*np.diff(pulled, axis=0).T)))})
    if len(pairs) < count:
        raise InputError(f"found only {len(pairs)} of {count} start/goal pairs in the free space")
    return pairs


def run_pair(item: dict) -> tuple[dict, np.ndarray]:
    """One run of the benchmark (``item``: pair, people counts, seed); returns its record and ground-truth path."""
    from tagloc.experiments.runner import RunSpec, run_one
    from tagloc.experiments.scenarios import SCENARIOS

    spec = RunSpec(SCENARIOS["S2+"], route=0, seed=item["seed"], drive="nav", start=tuple(item["start"]),
                   goal=tuple(item["goal"]), people=item["walking"], standing=item["standing"],
                   pedestrians=item["pedestrians"])
    t0 = time.thread_time()
    rec, traces = run_one(spec)
    cpu = time.thread_time() - t0
    out = {
        "pair": item["pair"], "people": item["people"], "pedestrians": item["pedestrians"],
        "walking": item["walking"], "standing": item["standing"],
        "seed": item["seed"], "start": item["start"], "goal": item["goal"], "shortest_m": item["shortest_m"],
        "success": bool(rec["goal_reached"]), "nav_state": rec["nav_state"],
        "static_collision": bool(rec["collision"]), "min_clearance_m": rec["min_clearance_m"],
        "person_contacts": rec["person_contacts"], "person_contacts_moving": rec["person_contacts_moving"],
        "person_contacts_by_robot": rec["person_contacts_by_robot"],
        "min_people_clearance_m": rec["min_people_clearance_m"],
        "path_length_m": rec["path_length_m"], "path_ratio": rec["path_length_m"] / item["shortest_m"],
        "time_to_goal_s": rec["duration_s"], "recoveries": rec["recoveries"],
        "recovery_counts": rec["recovery_counts"], "blocked_replans": rec["nav_blocked_replans"],
        "local_step_ms_median": rec["local_step_ms_median"],
        "costmap_update_ms_median": rec["costmap_update_ms_median"],
        "tracking_ms_median": rec["tracking_ms_median"],
        "nav_cpu_s": rec["nav_cpu_s"], "run_cpu_s": cpu, "cpu_share": rec["nav_cpu_s"] / max(cpu, 1e-9),
        "err_mean_m": rec["err_mean_m"], "err_p95_m": rec["err_p95_m"], "err_max_m": rec["err_max_m"],
    }
    return out, traces["gt"][:, :2]


def summarise(runs: list[dict], people: int) -> dict:
    """The summary record of one people count (keys as the issue lists them)."""
    rs = [r for r in runs if r["people"] == people]
    ok = [r for r in rs if r["success"]]

    def median(key, rows):
        vals = [r[key] for r in rows if r[key] is not None]
        return float(np.median(vals)) if vals else None

    return {
        "people": people,
        "runs": len(rs),
        "success_rate": float(np.mean([r["success"] for r in rs])),
        "static_collision_rate": float(np.mean([r["static_collision"] for r in rs])),
        "person_contact_rate": float(np.mean([r["person_contacts"] > 0 for r in rs])),
        "person_contact_moving_rate": float(np.mean([r["person_contacts_moving"] > 0 for r in rs])),
        "person_contact_by_robot_rate": float(np.mean([r["person_contacts_by_robot"] > 0 for r in rs])),
        "path_ratio_median": median("path_ratio", ok),
        "time_to_goal_median_s": median("time_to_goal_s", ok),
        "recoveries": int(sum(r["recoveries"] for r in rs)),
        "local_step_ms_median": median("local_step_ms_median", rs),
        "costmap_update_ms_median": median("costmap_update_ms_median", rs),
        "cpu_share": float(sum(r["nav_cpu_s"] for r in rs) / max(sum(r["run_cpu_s"] for r in rs), 1e-9)),
    }


def check_bars(summary: list[dict]) -> dict:
    """Each bar of the issue met or not, per people count (success) or over all counts."""
    out = {}
    for s in summary:
        want = BARS["success_rate"].get(s["people"])
        if want is not None:
            out[f"success_rate@{s['people']}"] = s["success_rate"] >= want
    for key in ("static_collision_rate", "person_contact_rate", "path_ratio_median", "local_step_ms_median",
                "costmap_update_ms_median"):
        values = [s[key] for s in summary if s[key] is not None]
        out[key] = bool(values) and max(values) <= BARS[key]
    return out


def draw_paths(world, runs: list[dict], paths: list[np.ndarray], out) -> None:
    """All ground-truth paths on the floor plan, one colour per people count; goals as crosses."""
    import matplotlib.pyplot as plt

    from tagloc.experiments.plots import _figure_for_world, draw_floor_plan

    colours = {0: "#2ca02c", 5: "#1f77b4", 10: "#d62728"}
    fig, ax = _figure_for_world(world)
    draw_floor_plan(ax, world)
    seen = set()
    for r, xy in zip(runs, paths, strict=True):
        n = r["people"]
        ax.plot(xy[:, 0], xy[:, 1], color=colours.get(n, "black"), lw=0.8, alpha=0.6, zorder=10,
                label=None if n in seen else f"{n} people")
        seen.add(n)
        if not r["success"]:
            ax.plot(*xy[-1], "kx", ms=6, zorder=12)
    for r in runs:
        ax.plot(r["goal"][0], r["goal"][1], "+", color="black", ms=5, zorder=11)
    ax.set_title("tagloc nav bench: ground-truth paths (+ goals, x runs that did not arrive)")
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    save_figure_atomic(fig, out, dpi=110)
    plt.close(fig)


def run_nav_bench(pairs: int = 100, seed: int = 0, people=PEOPLE, standing_share: float = 0.2,
                  workers: int = 1, progress=None, pedestrians: str = "reactive",
                  only=None) -> tuple[dict, list[np.ndarray]]:
    """Run the benchmark; returns the result document and the runs' ground-truth paths (in ``runs`` order).

    ``only`` (pair indices, optional) runs just those of the ``pairs`` drawn, with the same start,
    goal and seed as in the full benchmark (to look at one run alone); the document lists them in
    ``only`` and its summary is over them.

    ``standing_share`` of each people count stand still (rounded), the rest walk, ``pedestrians``
    (``"reactive"`` or ``"blind"``, :class:`tagloc.sim.people.PeopleConfig` ``reactive``) to the robot.
    ``workers`` > 1 runs the pairs on a local Dask cluster. ``progress`` is called with each finished
    run's record.

    Ctrl-C stops the remaining runs: the document then has ``interrupted: true`` and is made of the
    pairs finished with every people count (``pairs_done``; the runs of unfinished pairs are left out
    of the summary and the runs, so every count is measured on the same pairs).
    """
    from tagloc.experiments.runner import PEDESTRIANS, cedri_world, load_experiment_map

    if pairs < 1:
        raise InputError(f"--pairs must be >= 1, got {pairs}")
    if pedestrians not in PEDESTRIANS:
        raise InputError(f"--pedestrians must be one of {', '.join(PEDESTRIANS)}, got {pedestrians!r}")
    selected = list(range(pairs)) if only is None else sorted(set(int(k) for k in only))
    if not selected or selected[0] < 0 or selected[-1] >= pairs:
        raise InputError(f"--only must name pairs in 0..{pairs - 1}, got {only}")
    world = cedri_world()
    grid = load_experiment_map(None)
    chosen = sample_pairs(world, grid, pairs, np.random.default_rng(seed))
    items = []
    for k in selected:
        pair = chosen[k]
        for n in people:
            standing = int(round(standing_share * n))
            items.append({**pair, "pair": k, "people": n, "walking": n - standing, "standing": standing,
                          "seed": seed * 100000 + k, "pedestrians": pedestrians})
    results = []
    t0 = time.time()
    interrupted = False
    try:
        if workers > 1:
            from tagloc.experiments.engine import dask_client, run_tasks

            with dask_client(workers=workers, progress=False) as client:
                keys = [f"nav-{i['pair']}-{i['people']}" for i in items]
                for _, res in run_tasks(client, run_pair, items, keys):
                    results.append(res)
                    if progress:
                        progress(res[0])
        else:
            for item in items:
                results.append(run_pair(item))
                if progress:
                    progress(results[-1][0])
    except KeyboardInterrupt:
        interrupted = True
    done = [k for k in selected if sum(r["pair"] == k for r, _ in results) == len(people)]
    results = sorted((r for r in results if r[0]["pair"] in set(done)), key=lambda r: (r[0]["pair"], r[0]["people"]))
    runs = [r for r, _ in results]
    summary = [summarise(runs, n) for n in people]
    doc = {"world": "cedri", "scenario": "S2+", "drive": "nav", "pairs": pairs, "pairs_done": len(done),
           "only": None if only is None else selected, "interrupted": interrupted, "seed": seed,
           "people": list(people), "standing_share": standing_share, "pedestrians": pedestrians,
           "wall_s": time.time() - t0,
           "bars": {k: ({str(n): b for n, b in v.items()} if isinstance(v, dict) else v) for k, v in BARS.items()},
           "summary": summary, "bars_met": check_bars(summary), "runs": runs}
    return doc, [p for _, p in results]
