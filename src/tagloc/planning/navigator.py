"""move_base in one class: costmaps, the global planner, DWA and recovery behaviours.

:class:`Navigator` is driven by events, like the Localizer: :meth:`Navigator.on_scan` marks and
clears the obstacle layer, :meth:`Navigator.command` is called at ``controller_frequency`` with the
pose to steer from (the robot's own estimate) and returns ``cmd_vel``. Its state machine is
move_base's:

* **Planning.** A* on the global costmap from the pose to the goal, through the ``via`` points
  not yet reached (the waypoints a route gives, as ``/robot_cedri`` sends them), again every
  ``1 / planner_frequency`` seconds, and at once when the plan crosses a cell the local costmap now
  says is blocked. No plan for ``planner_patience`` seconds starts the recoveries.
* **Controlling.** DWA on the local costmap. No valid trajectory for ``controller_patience``
  seconds, or less than ``oscillation_distance`` of motion in ``oscillation_timeout`` seconds,
  starts the recoveries.
* **Recovering.** move_base's sequence, with Nav2's back-up in place of the second rotation:
  clear the obstacle layer farther than ``conservative_reset_dist`` from the robot, rotate in place
  a full turn, clear farther than ``4 × circumscribed radius`` (the aggressive reset), back up
  ``backup_dist`` at ``backup_speed`` (only where the costmap behind is clear). A valid command resets
  the sequence; when it runs out the goal is aborted. Each recovery is counted and logged.

A via point counts as reached within ``waypoint_tolerance`` of it, or once the robot has gone past
it (beyond the line through it square to the leg leading to it, or nearer the next point than it
is, within ``PASSED_DISTANCE``);
:meth:`command` returns the indices reached.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from tagloc.config import check_range, config_from_mapping
from tagloc.errors import ConfigError, InputError
from tagloc.maps.grid import OccupancyGrid
from tagloc.planning.costmap import INSCRIBED_INFLATED_OBSTACLE, Costmap, CostmapConfig
from tagloc.planning.dwa import DWAPlanner, DWAPlannerConfig
from tagloc.planning.grid_planner import GlobalPlannerConfig, GridPlanner
from tagloc.planning.tracking import PeopleTracker, TrackerConfig, detect

log = logging.getLogger(__name__)

#: A via point the robot has gone past counts as reached within this distance of it [m].
PASSED_DISTANCE = 2.0
RECOVERIES = ("conservative_reset", "rotate_recovery", "aggressive_reset", "backup_recovery")


@dataclass(frozen=True)
class MoveBaseConfig:
    """move_base parameters (ROS names; our defaults where said).

    Attributes
    ----------
    planner_frequency : float
        Global re-planning rate [Hz] (ROS default 0, plan once; ours 1).
    planner_patience, controller_patience : float
        How long [s] the planner / controller may fail before recovering (ROS: 5, 15; ours 5, 5).
    oscillation_timeout, oscillation_distance : float
        Recover when the robot has not moved ``oscillation_distance`` [m] in ``oscillation_timeout``
        [s] (ROS: 0 = off, 0.5; ours 20, 0.5).
    recovery_behavior_enabled : bool
    conservative_reset_dist : float
        [m] (ROS 3.0).
    backup_dist, backup_speed : float
        Back-up recovery distance [m] and speed [m/s] (Nav2 BackUp's names).
    waypoint_tolerance : float
        Distance [m] at which a via point counts as reached (ours).
    """

    planner_frequency: float = 1.0
    planner_patience: float = 5.0
    controller_patience: float = 5.0
    oscillation_timeout: float = 20.0
    oscillation_distance: float = 0.5
    recovery_behavior_enabled: bool = True
    conservative_reset_dist: float = 3.0
    backup_dist: float = 0.3
    backup_speed: float = 0.1
    waypoint_tolerance: float = 0.5

    def __post_init__(self):
        for name in ("planner_frequency", "planner_patience", "controller_patience", "oscillation_timeout",
                     "oscillation_distance", "conservative_reset_dist", "backup_dist"):
            check_range(name, getattr(self, name), 0.0)
        check_range("backup_speed", self.backup_speed, 1e-3)
        check_range("waypoint_tolerance", self.waypoint_tolerance, 1e-3)


@dataclass(frozen=True)
class NavConfig:
    """The whole stack: move_base, the costmaps, the global and the local planner, the people tracker."""

    move_base: MoveBaseConfig = field(default_factory=MoveBaseConfig)
    costmap: CostmapConfig = field(default_factory=CostmapConfig)
    planner: GlobalPlannerConfig = field(default_factory=GlobalPlannerConfig)
    dwa: DWAPlannerConfig = field(default_factory=DWAPlannerConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)


def nav_config_from_mapping(values, source: str = "nav config", base: NavConfig | None = None) -> NavConfig:
    """A :class:`NavConfig` from a mapping with the sections ``move_base``, ``costmap``, ``planner``,
    ``dwa`` and ``tracker`` (each optional, keys as the dataclass fields; ``footprint`` a list of [x, y]) over ``base``
    (default: the defaults). Unknown sections or keys are ConfigErrors."""
    base = base or NavConfig()
    if not isinstance(values, Mapping):
        raise ConfigError(f"{source}: expected a mapping of sections, got {type(values).__name__}")
    unknown = sorted(set(values) - {f.name for f in dataclasses.fields(NavConfig)})
    if unknown:
        raise ConfigError(f"{source}: unknown section(s) {', '.join(map(str, unknown))} "
                          "(known: move_base, costmap, planner, dwa, tracker)")
    parts = {}
    for name, section in values.items():
        current = getattr(base, name)
        section = dict(section or {})
        if "footprint" in section:
            section["footprint"] = tuple(map(tuple, section["footprint"] or ()))
        parts[name] = config_from_mapping(type(current), {**dataclasses.asdict(current), **section},
                                          f"{source}: {name}")
    return dataclasses.replace(base, **parts)


@dataclass
class NavStats:
    """Counters and timings of one goal (CPU times [s] of this thread, so other processes do not count)."""

    plans: int = 0
    plan_failures: int = 0
    blocked_replans: int = 0
    recoveries: list = field(default_factory=list)
    local_step_s: list = field(default_factory=list)
    costmap_update_s: list = field(default_factory=list)
    tracking_s: list = field(default_factory=list)
    plan_s: list = field(default_factory=list)

    def recovery_counts(self) -> dict:
        return {name: sum(1 for _, n in self.recoveries if n == name) for name in RECOVERIES}


class Navigator:
    """Drive to a goal pose on a map.

    Parameters
    ----------
    grid : OccupancyGrid
        The map (the static layer).
    config : NavConfig
    laser_in_base : array_like, shape (3,)
        The laser's pose in base_link [m, rad].
    """

    def __init__(self, grid: OccupancyGrid, config: NavConfig = NavConfig(), laser_in_base=(0.0, 0.0, 0.0)):
        self.config = config
        self.costmap = Costmap(grid, config.costmap)
        cm = config.costmap
        self.planner = GridPlanner(grid.resolution, grid.origin, cm.inscribed_radius, config.planner)
        self.local_planner = DWAPlanner(config.dwa, cm.inscribed_radius, cm.padded_footprint)
        self.tracker = PeopleTracker(config.tracker)
        self.laser_in_base = np.asarray(laser_in_base, float)
        self.goal = None
        self.via = np.zeros((0, 2))
        self.next_via = 0
        self.plan = None
        self.state = "idle"
        self.stats = NavStats()

    # --- goal ---------------------------------------------------------------------------------------

    def set_goal(self, goal, via=None) -> None:
        """Drive to ``goal`` (3,) [m, rad, map frame] through the points ``via`` (K, 2) in order."""
        goal = np.asarray(goal, float)
        if goal.shape != (3,) or not np.isfinite(goal).all():
            raise InputError(f"goal must be three finite numbers (x, y, yaw), got {goal.tolist()}")
        self.goal = goal
        self.via = np.zeros((0, 2)) if via is None else np.asarray(via, float).reshape(-1, 2)
        self.next_via = 0
        self.plan = None
        self.state = "planning"
        self.stats = NavStats()
        self._recovery_index = 0
        self._recovery = None
        self._last_plan_t = -math.inf
        self._last_valid_plan_t = None
        self._last_valid_control_t = None
        self._osc_pose, self._osc_t = None, None
        self._plan_index = 0
        self._start_xy = None
        self.local_planner.reset()

    @property
    def done(self) -> bool:
        """True once the goal is reached or aborted."""
        return self.state in ("arrived", "aborted")

    # --- sensing ------------------------------------------------------------------------------------

    def on_scan(self, stamp: float, base_in_map, angles, ranges, range_min: float, range_max: float) -> None:
        """Mark and clear the obstacle layer with a LaserScan taken at ``base_in_map`` (3,), and track
        the people in it."""
        t0 = time.thread_time()
        b = np.asarray(base_in_map, float)
        lx, ly, lyaw = self.laser_in_base
        c, s = math.cos(b[2]), math.sin(b[2])
        laser = (b[0] + c * lx - s * ly, b[1] + s * lx + c * ly, b[2] + lyaw)
        self.costmap.update_scan(stamp, laser, angles, ranges, range_min, range_max)
        self.stats.costmap_update_s.append(time.thread_time() - t0)
        t1 = time.thread_time()
        tc = self.config.tracker
        r = np.asarray(ranges, float)
        returns = np.isfinite(r) & (r >= range_min) & (r < range_max) & (r <= tc.max_range)
        a = np.asarray(angles, float) + laser[2]
        ends = np.asarray(laser[:2]) + np.stack([np.cos(a), np.sin(a)], axis=-1) * np.where(returns, r, 0.0)[:, None]
        returns &= self.costmap.static_clearance(ends) > tc.static_clearance
        self.tracker.update(stamp, detect(laser[:2], ends, returns, tc))
        self.stats.tracking_s.append(time.thread_time() - t1)

    # --- control ------------------------------------------------------------------------------------

    def _make_plan(self, stamp: float, pose) -> bool:
        t0 = time.thread_time()
        costs = self.costmap.global_costs(stamp)
        points = [pose[:2], *self.via[self.next_via:], self.goal[:2]]
        legs = []
        for a, b in zip(points[:-1], points[1:], strict=True):
            leg = self.planner.plan(costs, a, b)
            if leg is None:
                break
            legs.append(leg if not legs else leg[1:])
        self.stats.plan_s.append(time.thread_time() - t0)
        self._last_plan_t = stamp
        if len(legs) < len(points) - 1:
            self.stats.plan_failures += 1
            return False
        self.stats.plans += 1
        self.plan = np.concatenate(legs)
        self._plan_index = 0
        self._last_valid_plan_t = stamp
        return True

    def _prune(self, xy) -> np.ndarray:
        """The plan from its point nearest the robot (searched a little ahead of the last one)."""
        lo = self._plan_index
        hi = min(len(self.plan), lo + 200)
        d = np.hypot(*(self.plan[lo:hi] - xy).T)
        self._plan_index = lo + int(np.argmin(d))
        return self.plan[self._plan_index:]

    def _local_plan(self, rest: np.ndarray, local) -> np.ndarray:
        """The plan's first stretch inside the local costmap (at least its first point)."""
        cost = local.lookup(rest)[0]
        outside = np.flatnonzero(cost == 255)
        end = int(outside[0]) if outside.size else len(rest)
        return rest[:max(end, 1)]

    def _reach_via(self, xy) -> list[int]:
        reached = []
        tol = self.config.move_base.waypoint_tolerance
        while self.next_via < len(self.via):
            p = self.via[self.next_via]
            prev = self.via[self.next_via - 1] if self.next_via > 0 else self._start_xy
            d = math.hypot(*(xy - p))
            nxt = self.via[self.next_via + 1] if self.next_via + 1 < len(self.via) else self.goal[:2]
            # Passed, not far from p (a detour around a person, or a cut corner, may keep the robot
            # farther than the tolerance from it): beyond the line through p square to the leg that
            # leads to it, or nearer the next point than p is.
            beyond = float(np.dot(xy - p, p - prev)) >= 0.0 or math.hypot(*(xy - nxt)) < math.hypot(*(p - nxt))
            passed = beyond and d <= PASSED_DISTANCE
            if d <= tol or passed:
                reached.append(self.next_via)
                self.next_via += 1
            else:
                break
        return reached

    def command(self, stamp: float, base_in_map, twist) -> tuple[float, float, list[int]]:
        """``cmd_vel`` for the pose ``base_in_map`` (3,) [map frame] and twist (v, ω) at ``stamp`` [s].

        Returns (v [m/s], ω [rad/s], indices of via points reached now). Zero once :attr:`done`.
        """
        if self.goal is None or self.done:
            return 0.0, 0.0, []
        mb = self.config.move_base
        pose = np.asarray(base_in_map, float)
        if self._start_xy is None:
            self._start_xy = pose[:2].copy()
        reached = self._reach_via(pose[:2])
        if self._last_valid_plan_t is None:
            self._last_valid_plan_t = stamp
            self._last_valid_control_t = stamp
            self._osc_pose, self._osc_t = pose[:2].copy(), stamp
        if self.state == "recovering":
            cmd = self._recover_step(stamp, pose)
            if cmd is not None:
                return cmd[0], cmd[1], reached
            self.state = "planning"
        t0 = time.thread_time()
        local = self.costmap.local(stamp, pose[:2])
        due = mb.planner_frequency > 0 and stamp - self._last_plan_t >= 1.0 / mb.planner_frequency
        if self.plan is None or due or reached:
            if not self._make_plan(stamp, pose) and self.plan is None:
                self.stats.local_step_s.append(time.thread_time() - t0)
                if stamp - self._last_valid_plan_t > mb.planner_patience:
                    return (*self._start_recovery(stamp, pose, "no plan"), reached)
                return 0.0, 0.0, reached
        rest = self._prune(pose[:2])
        plan = self._local_plan(rest, local)
        if len(plan) > 1 and np.any(local.lookup(plan[1:])[0] >= INSCRIBED_INFLATED_OBSTACLE):
            # Something stepped onto the plan: re-plan now around it.
            self.stats.blocked_replans += 1
            if self._make_plan(stamp, pose):
                plan = self._local_plan(self._prune(pose[:2]), local)
        # DWA follows the stretch in line of sight: its distances to the plan and to the local goal
        # are straight lines, which a wall in between (a plan turning back through a door) makes wrong.
        plan = plan[:max(local.first_hidden(pose[:2], plan), 1)]
        self.state = "controlling"
        v, w, status = self.local_planner.compute(pose, twist, local, plan, self.goal,
                                                  people=self.tracker.predict(stamp))
        self.stats.local_step_s.append(time.thread_time() - t0)
        if status == "arrived":
            self.state = "arrived"
            return 0.0, 0.0, reached + list(range(self.next_via, len(self.via)))
        if status != "blocked":
            self._last_valid_control_t = stamp
            self._recovery_index = 0
        if math.hypot(*(pose[:2] - self._osc_pose)) >= mb.oscillation_distance or status == "rotating":
            self._osc_pose, self._osc_t = pose[:2].copy(), stamp
        if stamp - self._last_valid_control_t > mb.controller_patience:
            return (*self._start_recovery(stamp, pose, "no valid control"), reached)
        if mb.oscillation_timeout > 0 and stamp - self._osc_t > mb.oscillation_timeout:
            return (*self._start_recovery(stamp, pose, "oscillating"), reached)
        return v, w, reached

    # --- recovery -----------------------------------------------------------------------------------

    def _start_recovery(self, stamp: float, pose, reason: str) -> tuple[float, float]:
        mb = self.config.move_base
        if not mb.recovery_behavior_enabled or self._recovery_index >= len(RECOVERIES):
            log.warning("navigation aborted at t=%.2f s (%s; recoveries exhausted)", stamp, reason)
            self.state = "aborted"
            return 0.0, 0.0
        name = RECOVERIES[self._recovery_index]
        self._recovery_index += 1
        self.stats.recoveries.append((stamp, name))
        log.info("recovery %s at t=%.2f s (%s)", name, stamp, reason)
        self.state = "recovering"
        self._recovery = {"name": name, "start": pose.copy(), "turned": 0.0, "yaw": float(pose[2]), "t": stamp}
        if name in ("conservative_reset", "aggressive_reset"):
            dist = mb.conservative_reset_dist if name == "conservative_reset" else \
                4.0 * self.config.costmap.circumscribed_radius
            self.costmap.clear(pose[:2], dist)
            self._recovery = None
        self._last_valid_control_t = self._osc_t = stamp
        self._last_valid_plan_t = stamp
        self._osc_pose = pose[:2].copy()
        self.plan = None
        return 0.0, 0.0

    def _recover_step(self, stamp: float, pose) -> tuple[float, float] | None:
        """The command of the running recovery, or None when it has finished."""
        rec = self._recovery
        if rec is None:
            return None
        dwa, mb = self.config.dwa, self.config.move_base
        # A behaviour that cannot finish (the robot does not move) gives up after twice its nominal time.
        rotating = rec["name"] == "rotate_recovery"
        nominal = 2 * math.pi / dwa.max_vel_theta if rotating else mb.backup_dist / mb.backup_speed
        if stamp - rec["t"] > 2.0 * nominal + 1.0:
            self._recovery = None
            return None
        if rec["name"] == "rotate_recovery":
            rec["turned"] += abs((pose[2] - rec["yaw"] + math.pi) % (2 * math.pi) - math.pi)
            rec["yaw"] = float(pose[2])
            if rec["turned"] >= 2 * math.pi - dwa.yaw_goal_tolerance:
                self._recovery = None
                return None
            return 0.0, dwa.max_vel_theta
        if math.hypot(*(pose[:2] - rec["start"][:2])) >= mb.backup_dist:
            self._recovery = None
            return None
        local = self.costmap.local(stamp, pose[:2])
        back = pose[:2] - 0.5 * mb.backup_dist * np.array([math.cos(pose[2]), math.sin(pose[2])])
        if local.lookup(back)[0] >= INSCRIBED_INFLATED_OBSTACLE:
            self._recovery = None
            return None
        return -mb.backup_speed, 0.0
