"""The fault matrix (issue 16, part 3): faults injected between the simulator and the Localizer.

A fault scenario (``F1`` ... ``F9`` and their ``-amcl`` twins, :mod:`tagloc.experiments.scenarios`)
drives its route out and back :data:`LOOPS` times, and its fault starts :data:`FAULT_AT` seconds
of robot time into the run. :class:`FaultInjector` stands between the simulator and the
Localizer in :mod:`tagloc.experiments.runner`; the simulated world itself changes only for
``furniture_moved`` (:func:`move_cabinet`) and the rendered markers only for ``marker_removed``.

======================  ============================================================
``lidar_dropout``       no scans for ``fault_s`` seconds
``camera_dropout``      no frames for ``fault_s`` seconds
``odom_jump``           the odometry jumps :data:`ODOM_JUMP_M` forward, once
``odom_scale``          odometry increments scaled by :data:`ODOM_SCALE` (x, y) for ``fault_s``
``clock_jump``          every stamp from then on is :data:`CLOCK_JUMP_S` off (a clock reset)
``marker_removed``      the marker nearest the route's middle is not rendered (the database
                        still has it), for the whole run
``lights_off``          no frames within :data:`LIGHTS_OFF_RADIUS_M` of the route's middle
``furniture_moved``     the cabinet nearest the route stands :data:`FURNITURE_SHIFT_M` along its
                        long side from where the map has it, for the whole run
======================  ============================================================

Each run records ``fault_max_err_m`` (from the fault's start), ``recovered_after_s`` (from the
fault's end until the error stays below 0.1 m; None: never) and ``recovered_after_fix_s`` (the
same from the first fix applied after the fault's end, the issue's "next marker sighting").
:func:`fault_summary` takes the worst over a scenario's runs and checks the issue's bar.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from tagloc.geometry import compose, inverse, relative

#: Robot time [s] at which every fault starts.
FAULT_AT = 10.0
#: A fault scenario drives its route out and back this many times (:func:`loop_route`).
LOOPS = 2
ODOM_JUMP_M = 0.5
ODOM_SCALE = 1.2
CLOCK_JUMP_S = -100.0
LIGHTS_OFF_RADIUS_M = 4.0
FURNITURE_SHIFT_M = 1.0
#: The kinds of fault (module docstring).
FAULT_KINDS = ("lidar_dropout", "camera_dropout", "odom_jump", "odom_scale", "clock_jump", "marker_removed",
               "lights_off", "furniture_moved")
_ODOM_FAULTS = ("odom_jump", "odom_scale")
#: The issue's bar with markers: every run back below 0.1 m within this many seconds of the next
#: applied fix, and the goal reached in at least this share of the runs.
BAR_RECOVER_S = 5.0
BAR_GOAL_RATE = 0.95


def loop_route(nodes: list[int], repeats: int) -> list[int]:
    """``nodes`` out and back ``repeats`` times: [a, b, c, b, a, b, c, b, a, ...]."""
    back = nodes[-2::-1]
    route = list(nodes)
    for _ in range(repeats):
        route += back + nodes[1:]
    return route


def route_middle(world, nodes: list[int]) -> np.ndarray:
    """The (x, y) [m] of the route's middle node, where ``marker_removed`` and ``lights_off`` act."""
    graph = world.waypoints
    return graph.poses[graph.index(nodes[len(nodes) // 2]), :2]


class FaultInjector:
    """What a fault does to the events the Localizer gets (an identity without a fault).

    Parameters
    ----------
    kind : str or None
        One of :data:`FAULT_KINDS`, or None.
    length : float
        The fault's duration [s] (dropouts and ``odom_scale``).
    middle : ndarray, shape (2,)
        The route's middle [m, map frame] (``lights_off``).
    """

    def __init__(self, kind: str | None, length: float, middle):
        self.kind, self.start, self.end = kind, FAULT_AT, FAULT_AT + length
        self.middle = np.asarray(middle, float)
        self._reported = self._last_true = None
        self._jumped = False
        self._odom_in_reported = np.zeros(3)  # reported odometry = this ∘ true odometry

    def stamp(self, t: float) -> float:
        """The stamp [s] the Localizer sees for an event at robot time ``t``."""
        return t + CLOCK_JUMP_S if self.kind == "clock_jump" and t >= self.start else t

    def odom(self, t: float, true) -> np.ndarray:
        """The odometry (3,) the Localizer gets at robot time ``t`` for the true odometry ``true``.

        ``true`` itself, untouched, unless the fault is ``odom_jump`` or ``odom_scale``.
        """
        if self.kind not in _ODOM_FAULTS:
            return true
        true = np.asarray(true, float)
        if self._reported is None:
            self._reported = true.copy()
        else:
            delta = relative(self._last_true, true)
            if self.kind == "odom_scale" and self.start <= t < self.end:
                delta = delta * [ODOM_SCALE, ODOM_SCALE, 1.0]
            self._reported = compose(self._reported, delta)
        if self.kind == "odom_jump" and t >= self.start and not self._jumped:
            self._reported, self._jumped = compose(self._reported, [ODOM_JUMP_M, 0.0, 0.0]), True
        self._last_true = true
        self._odom_in_reported = compose(self._reported, inverse(true))
        return self._reported.copy()

    def scan_odom(self, true) -> np.ndarray:
        """The odometry (3,) the Localizer gets with a scan whose true odometry is ``true``."""
        if self.kind not in _ODOM_FAULTS:
            return true
        return compose(self._odom_in_reported, np.asarray(true, float))

    def drops_scan(self, t: float) -> bool:
        return self.kind == "lidar_dropout" and self.start <= t < self.end

    def drops_frame(self, t: float, base_in_map) -> bool:
        """True when no frame reaches the Localizer at robot time ``t`` with the robot at ``base_in_map``."""
        if self.kind == "camera_dropout":
            return self.start <= t < self.end
        if self.kind == "lights_off":
            return t >= self.start and math.hypot(*(np.asarray(base_in_map)[:2] - self.middle)) < LIGHTS_OFF_RADIUS_M
        return False


def recovery(t, err, start: float, fix_t: float | None, threshold: float = 0.1):
    """Seconds from ``start`` (and from ``fix_t``) until ``err`` stays below ``threshold`` [m].

    Parameters
    ----------
    t, err : ndarray, shape (K,)
        Sample times [s] and position errors [m].
    start : float
        When to count from [s].
    fix_t : float or None
        The first applied fix after ``start`` [s].

    Returns
    -------
    (float or None, float or None)
        From ``start`` and from ``fix_t`` (never negative); None for never (or no samples after
        ``start``, or no ``fix_t``).
    """
    t, err = np.asarray(t, float), np.asarray(err, float)
    after = t >= start
    if not after.any():
        return None, None
    bad = np.flatnonzero(after & (err >= threshold))
    if not bad.size:
        back = float(t[after][0])
    elif bad[-1] + 1 < len(t):
        back = float(t[bad[-1] + 1])
    else:
        return None, None
    return back - start, None if fix_t is None else max(0.0, back - fix_t)


def fault_metrics(t, err, injector: FaultInjector, first_fix_t: float | None) -> dict:
    """A fault run's figures (module docstring) from its 10 Hz samples ``t`` [s] and errors ``err`` [m]."""
    t, err = np.asarray(t, float), np.asarray(err, float)
    after = t >= injector.start
    rec, rec_fix = recovery(t, err, injector.end, first_fix_t)
    return {"fault": injector.kind, "fault_t_s": injector.start, "fault_end_s": injector.end,
            "fault_first_fix_t_s": first_fix_t,
            "fault_max_err_m": float(err[after].max()) if after.any() else None,
            "recovered_after_s": rec, "recovered_after_fix_s": rec_fix}


def fault_summary(runs: list[dict]) -> dict:
    """Per fault scenario (``F1``, ``F1-amcl``, ...): runs, worst figures, goal rate and the bar.

    ``max_err_m`` is the largest ``fault_max_err_m`` over the runs and ``recovered_after_s`` /
    ``recovered_after_fix_s`` the longest (None when a run never recovered). ``meets_bar`` (runs
    with markers only, those with ``fixes_applied`` counted) needs every run back within
    :data:`BAR_RECOVER_S` of the next fix and a goal rate of at least :data:`BAR_GOAL_RATE`.
    """
    groups: dict[str, list[dict]] = {}
    for r in runs:
        if r.get("fault") is not None:
            groups.setdefault(r["scenario"], []).append(r)

    def worst(rows, key):
        values = [r[key] for r in rows]
        return None if any(v is None for v in values) else max(values)

    out = {}
    for name, rows in groups.items():
        goal_rate = sum(bool(r["goal_reached"]) for r in rows) / len(rows)
        row = {"fault": rows[0]["fault"], "runs": len(rows), "max_err_m": max(r["fault_max_err_m"] for r in rows),
               "recovered_after_s": worst(rows, "recovered_after_s"), "goal_rate": goal_rate}
        if not name.endswith("-amcl"):
            fix = worst(rows, "recovered_after_fix_s")
            row["recovered_after_fix_s"] = fix
            row["meets_bar"] = fix is not None and fix <= BAR_RECOVER_S and goal_rate >= BAR_GOAL_RATE
        out[name] = row
    return out


def move_cabinet(world, nodes: list[int], shift: float = FURNITURE_SHIFT_M):
    """``world`` with its cabinet nearest the route through ``nodes`` moved ``shift`` [m] along its long side.

    The direction (+ or −) is the first that keeps every corner inside the outline and clear of the
    other obstacles. Returns the new world and the cabinet's name; a map made from the old world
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
