"""One experiment run: the simulated CeDRI robot driving a route, localized by AMCL and markers.

The robot steers closed loop from its own estimate (``steer_from="estimate"``, as the real robot
did: a lost filter sends it the wrong way, and that counts) or from ground truth
(``steer_from="truth"``, which isolates localization). What drives it is ``drive``: ``graph``, pure
pursuit along the route's waypoints (the dissertation's runs), or ``nav``, the move_base-like
navigation stack of :mod:`tagloc.planning.navigator` on the localization map (costmaps from the
scans, A* through the route's waypoints, DWA, recoveries). Per run:

1. The simulator emits ground truth and odometry at 50 Hz and LiDAR scans at the preset's rate.
2. Odometry and scans go to :class:`tagloc.localizer.Localizer`, which applies ROS amcl's gates.
3. In marker scenarios the ceiling camera renders a frame at 10 Hz and the Localizer detects,
   solves, gates and corrects with the scenario's trigger and policy. AMCL-only runs render a
   frame only at waypoints, where the Localizer's fix (never applied) scores AMCL against the
   marker fix there (the dissertation's real-robot metric, Tables 6.3/6.4).
4. The estimate the robot uses is the Localizer's map→odom∘odom→base_link. It is scored against
   ground truth at 10 Hz.

A fault scenario (``F<k>``) puts a :class:`tagloc.experiments.faults.FaultInjector` between the
simulator and the Localizer: it drops scans or frames, changes the odometry or shifts the stamps.
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from tagloc.errors import ConfigError
from tagloc.experiments.faults import FaultInjector, fault_metrics, loop_route, move_cabinet, recovery, route_middle
from tagloc.experiments.metrics import first_converged, run_metrics
from tagloc.experiments.scenarios import Scenario
from tagloc.filters.amcl import AmclConfig
from tagloc.geometry import wrap_angle

#: Scoring and camera rate [Hz].
SAMPLE_RATE_HZ = 10.0
#: Kidnapping (E2): the robot is carried this far back along its heading [m] ...
KIDNAP_DISTANCE = 3.0
#: ... once it has driven this share of the route.
KIDNAP_AT_ROUTE_FRACTION = 0.5
#: Misplaced marker (E3): database entry offset [m] and yaw error [rad].
MISPLACED_OFFSET = (0.3, 0.0)
MISPLACED_YAW = math.radians(10.0)
#: A run gives up after this many times the route's nominal driving time.
TIME_LIMIT_FACTOR = 4.0
#: A correction that moves the estimate farther than this [m] re-plans the route from it.
REPLAN_JUMP = 1.0
#: The goal counts as reached when ground truth ends within this of the goal node [m].
GOAL_TOLERANCE = 0.5
#: How simulated pedestrians treat the robot (``RunSpec.pedestrians``).
PEDESTRIANS = ("blind", "reactive")


@dataclass(frozen=True)
class RunSpec:
    """One run: scenario, route (1–3), seed, what drives (``graph``, ``nav``), the pose it steers
    from (``estimate``, ``truth``), map, and an optional route cut.

    ``waypoints`` keeps only the first K nodes of the route (a short segment for tests).
    ``map_path`` None means the ground-truth map rasterised from the world. ``markers_path`` is
    a marker database file the Localizer uses instead of the world's true markers (a survey).
    ``amcl`` replaces the AMCL parameters of the scenario's preset (a tuned config).
    ``start`` and ``goal`` (x, y, yaw) make a point-to-point run with ``drive="nav"`` (``tagloc nav
    bench``): the robot starts at ``start`` and the stack drives it to ``goal``, any free pose; the
    route then only names the waypoint events. ``people`` (walking) and ``standing`` replace the
    scenario's people; ``pedestrians`` is ``"blind"`` (they walk their way, into the robot) or
    ``"reactive"`` (they slow, stop and step aside for it: ``PeopleConfig.reactive``). ``record`` is
    an MCAP file to write the run to as it goes (the channels of
    :mod:`tagloc.io.runview`).
    """

    scenario: Scenario
    route: int
    seed: int
    drive: str = "graph"
    steer_from: str = "estimate"
    map_path: str | None = None
    waypoints: int | None = None
    markers_path: str | None = None
    amcl: AmclConfig | None = None
    start: tuple | None = None
    goal: tuple | None = None
    people: int | None = None
    standing: int = 0
    pedestrians: str = "blind"
    record: str | None = None

    def __post_init__(self):
        if self.drive not in ("graph", "nav"):
            raise ConfigError(f"drive={self.drive!r} must be 'graph' or 'nav'")
        if self.steer_from not in ("estimate", "truth"):
            raise ConfigError(f"steer_from={self.steer_from!r} must be 'estimate' or 'truth'")
        if (self.start is None) != (self.goal is None):
            raise ConfigError("a point-to-point run needs both start and goal")
        if self.goal is not None and self.drive != "nav":
            raise ConfigError("a point-to-point run (start, goal) needs drive='nav'")
        if self.pedestrians not in PEDESTRIANS:
            raise ConfigError(f"pedestrians={self.pedestrians!r} must be 'blind' or 'reactive'")

    @property
    def key(self) -> str:
        return f"{self.scenario.name}_r{self.route}_s{self.seed}"


def localizer_config(scenario: Scenario, dictionary: str, amcl: AmclConfig | None = None):
    """The Localizer's config of a scenario: the tuned CeDRI preset (``tagloc/data/localizer``) with
    the scenario's marker policy, trigger, combination and gates. AMCL-only scenarios keep the
    markers, on trigger ``request`` with no request, to score AMCL against the fixes."""
    from tagloc.localizer import LocalizerConfig, preset_path

    cfg = LocalizerConfig.from_yaml(preset_path(f"cedri_{scenario.init}"))
    if amcl is not None:
        cfg = dataclasses.replace(cfg, amcl=amcl)
    gates = {} if scenario.gated else dict(max_viewing_angle=math.pi / 2, max_reprojection_error=1e9, edge_margin=0.0)
    corrector = cfg.corrector
    return dataclasses.replace(
        cfg,
        markers=dataclasses.replace(cfg.markers, combine=scenario.combine, **gates),
        detector=dataclasses.replace(cfg.detector, dictionary=dictionary),
        corrector=dataclasses.replace(
            corrector,
            trigger=scenario.trigger if scenario.uses_markers else "request",
            screen=scenario.gated,
            policy=dataclasses.replace(corrector.policy, policy=scenario.policy or "reset"),
        ),
    )


@lru_cache(maxsize=1)
def cedri_world():
    """The built-in ``cedri`` world every experiment runs in (loaded once per process)."""
    from tagloc.sim.world import load_world

    return load_world("cedri")


@lru_cache(maxsize=4)
def load_experiment_map(map_path: str | None):
    """The map localization runs on: the world's ground-truth raster, or a map_server file."""
    from tagloc.maps import load_map
    from tagloc.sim.world import rasterize

    return rasterize(cedri_world(), 0.05) if map_path is None else load_map(map_path)


def check_map_covers(grid, world, route_nodes) -> None:
    """ConfigError unless every waypoint of the route lies in a free cell of ``grid``."""
    graph = world.waypoints
    xy = graph.poses[[graph.index(i) for i in route_nodes], :2]
    rows, cols = grid.world_to_cell(xy)
    inside = grid.in_bounds(rows, cols)
    ok = inside.copy()
    ok[inside] = grid.free[rows[inside], cols[inside]]
    if not ok.all():
        bad = [int(route_nodes[k]) for k in np.flatnonzero(~ok)]
        raise ConfigError(f"the map does not cover the route: waypoint(s) {bad} are not free cells of the map")


def _camera_config(scenario: Scenario):
    from tagloc.sim.camera import CeilingCameraConfig

    if scenario.camera_realism == "bad":
        return CeilingCameraConfig.realistic(
            noise_std=8.0, blur_sigma=1.2, vignetting=0.5, lighting_gradient=0.4, exposure_std=0.3
        )
    return CeilingCameraConfig()


def _localizer_database(world, scenario: Scenario, markers_path: str | None = None):
    from tagloc.markers.database import MarkerDatabase, load_marker_db

    db = world.marker_database() if markers_path is None else load_marker_db(markers_path)
    if scenario.misplaced_marker is None:
        return db
    moved = []
    for m in db:
        if m.id == scenario.misplaced_marker:
            dx, dy = MISPLACED_OFFSET
            m = dataclasses.replace(m, x=m.x + dx, y=m.y + dy, yaw=float(wrap_angle(m.yaw + MISPLACED_YAW)))
        moved.append(m)
    return MarkerDatabase(moved, source=f"{db.source} with marker {scenario.misplaced_marker} misplaced")


def _rendered_markers(world, scenario: Scenario, nodes: list[int]):
    """The markers the ceiling camera renders: the world's, without the removed one (``marker_removed``)."""
    from tagloc.markers.database import MarkerDatabase

    db = world.marker_database()
    if scenario.fault != "marker_removed":
        return db
    middle = route_middle(world, nodes)
    gone = min(db, key=lambda m: math.hypot(m.x - middle[0], m.y - middle[1])).id
    return MarkerDatabase([m for m in db if m.id != gone], source=f"{db.source} without marker {gone}")


def _seed_for(spec: RunSpec) -> int:
    """Seed of the simulated world: the same for a scenario and its twin, and across methods."""
    return spec.seed * 1000 + spec.route


def _filter_seed(spec: RunSpec) -> np.random.SeedSequence:
    return np.random.SeedSequence([spec.seed, spec.route, zlib.crc32(spec.scenario.name.encode())])


def run_one(spec: RunSpec) -> tuple[dict, dict]:
    """Run one scenario on one route with one seed.

    Returns
    -------
    record : dict
        The per-run metrics (keys documented in docs/experiments.md).
    traces : dict of ndarray
        ``t`` (K,), ``est`` (K, 3), ``gt`` (K, 3), ``distance`` (K,) at 10 Hz, ``fixes``
        (F, 3) of applied marker fixes, and ``teleport`` (2, 2): from and to of a kidnap (empty
        without one).
    """
    scn = spec.scenario
    run = _Run(spec)
    try:
        _drive(run, scn)
    finally:
        if run.view is not None:
            run.view.close()
    return run.results()


def _drive(run, scn) -> None:
    from tagloc.sim.simulation import GroundTruth, Odometry, Scan, WaypointReached

    sim, loc, fault = run.sim, run.loc, run.fault
    for ev in sim.run():
        if isinstance(ev, GroundTruth):
            run.on_truth(ev)
        elif isinstance(ev, Odometry):
            # The simulator emits odometry right after ground truth of the same tick: score and
            # render here, so that the estimate and the frame see this tick's odometry.
            loc.on_odom(fault.stamp(ev.stamp), fault.odom(ev.stamp, ev.base_in_odom))
            run.sample(ev.stamp)
            if scn.uses_markers and ev.stamp + 1e-9 >= run.next_frame:
                run.next_frame += 1.0 / SAMPLE_RATE_HZ
                run.on_frame(ev.stamp, waypoint=False)
        elif isinstance(ev, Scan):
            if fault.drops_scan(ev.stamp):
                continue
            odom = fault.scan_odom(ev.base_in_odom)
            if loc.on_scan(fault.stamp(ev.stamp), ev.ranges, base_in_odom=odom):
                sim.set_estimate(loc.base_in_map(odom))
                if run.view is not None:
                    run.record_update(ev, odom)
        elif isinstance(ev, WaypointReached):
            run.on_waypoint_reached(ev.node_id)
            if scn.uses_markers:
                loc.on_waypoint()
            else:
                run.on_frame(ev.stamp, waypoint=True)


def replan(graph, xy, nodes: list[int], reached: int, resume: bool) -> list[int]:
    """The route from the node nearest ``xy`` (2,) [m]: to the goal ``nodes[-1]``, or, with ``resume``,
    through the first node not yet reached (``nodes[reached]``) and on along the rest of ``nodes``."""
    rest = nodes[reached:]
    if not resume or len(rest) < 2:
        return graph.plan(xy, nodes[-1])
    return graph.plan(xy, rest[0]) + rest[1:]


class _Run:
    """The state of one run around the Localizer: the simulator, the scoring samples, the kidnapping."""

    def __init__(self, spec: RunSpec):
        from tagloc.localizer import LaserSpec, Localizer
        from tagloc.sim.camera import CeilingCamera
        from tagloc.sim.lidar import lidar_preset
        from tagloc.sim.people import PeopleConfig
        from tagloc.sim.robot import robot_preset
        from tagloc.sim.simulation import SimConfig, Simulation, start_pose

        self.spec = spec
        scn = spec.scenario
        self.world = world = cedri_world()
        if spec.goal is None:
            nodes = world.waypoints.route(str(spec.route))
            nodes = nodes if spec.waypoints is None else nodes[: max(2, spec.waypoints)]
            nodes = loop_route(nodes, scn.loops)
        else:
            nodes = [world.waypoints.nearest(np.asarray(spec.goal, float)[:2])]
        self.nodes = nodes
        self.reached = 0  # how many of ``nodes`` the robot has reached, in order
        grid = load_experiment_map(spec.map_path)
        check_map_covers(grid, world, nodes)
        self.robot_cfg = robot_preset(scn.robot)
        lidar_cfg = lidar_preset(scn.lidar)
        if spec.goal is None:
            self.route_length = world.waypoints.path_length(nodes)
            start = start_pose(world, nodes)
            self.goal_xy = world.waypoints.poses[world.waypoints.index(nodes[-1]), :2]
        else:
            start, self.goal_xy = np.asarray(spec.start, float), np.asarray(spec.goal, float)[:2]
            # The straight line; the detour a corridor makes is allowed for by twice that in the time limit.
            self.route_length = float(np.hypot(*(self.goal_xy - start[:2])))
        max_duration = (TIME_LIMIT_FACTOR * self.route_length * (1 if spec.goal is None else 2)
                        / (0.5 * self.robot_cfg.max_vel_x) + 30.0)
        steer = "estimate" if spec.steer_from == "estimate" else "ground_truth"
        people = PeopleConfig(count=scn.people if spec.people is None else spec.people, standing=spec.standing,
                              reactive=spec.pedestrians == "reactive")
        self.fault = FaultInjector(scn.fault, scn.fault_s, route_middle(world, nodes))
        # The moved cabinet is in the simulated world only: the map (and self.world) keep it where it was.
        sim_world = move_cabinet(world, nodes)[0] if scn.fault == "furniture_moved" else world
        self.sim = Simulation(sim_world, nodes, robot=self.robot_cfg, lidar=lidar_cfg, camera=None,
                              people=people, seed=_seed_for(spec),
                              config=SimConfig(max_duration=max_duration, steer_from=steer, drive=spec.drive),
                              nav_map=grid, start=None if spec.goal is None else start, goal=spec.goal)
        rng_filter, rng_camera = (np.random.default_rng(s) for s in _filter_seed(spec).spawn(2))
        cam_cfg = _camera_config(scn)
        self.camera = CeilingCamera(cam_cfg, markers=_rendered_markers(world, scn, nodes),
                                    ceiling_height=world.ceiling_height)
        self.rng_camera = rng_camera
        self.laser = laser = LaserSpec(lidar_cfg.angles, lidar_cfg.range_min, lidar_cfg.range_max,
                                       tuple(lidar_cfg.laser_in_base))
        database = _localizer_database(world, scn, spec.markers_path)
        self.loc = loc = Localizer(localizer_config(scn, cam_cfg.dictionary, spec.amcl), grid, laser,
                                   markers=database,
                                   camera=self.camera.camera,
                                   camera_in_base=cam_cfg.camera_in_base, rng=rng_filter)
        if scn.init == "tracking":
            loc.set_pose(start, np.diag([0.05**2, 0.05**2, math.radians(3.0) ** 2]))
        else:
            loc.global_localization()
        if scn.uses_markers:
            loc.on_navigation_start()
        self.gt_now = start.copy()
        self.samples: dict[str, list] = {k: [] for k in ("t", "est", "gt", "distance", "fixed", "cov")}
        self.fixes: list[np.ndarray] = []
        self.marker_vs_amcl: list[float] = []
        self.travelled = 0.0
        self.next_sample = self.next_frame = 0.0
        self.fixed_since_sample = False
        self.kidnapped, self.kidnap_t, self.first_fix_after_kidnap = not scn.kidnap, None, None
        self.first_fix_after_fault = None
        self.misplaced_applied = 0
        self.teleport = np.zeros((0, 2))
        self.view = None
        if spec.record is not None:
            from tagloc.io.runview import RunView

            self.view = RunView(spec.record)
            self.view.map(0.0, grid)
            self.view.markers(0.0, database)
            self.last_image = -math.inf

    def record_update(self, ev, base_in_odom) -> None:
        """A filter update (scan ``ev``, with the odometry ``base_in_odom`` the Localizer got) to the recording."""
        from tagloc.io.runview import scan_points_in_base

        lz = self.laser
        valid = (ev.ranges >= lz.range_min) & (ev.ranges < lz.range_max)
        self.view.localizer_update(ev.stamp, self.loc, base_in_odom,
                                   scan_points_in_base(ev.ranges, lz.angles, valid, lz.laser_in_base))

    def on_truth(self, ev) -> None:
        """Ground truth: distance travelled, and the kidnapping."""
        sim = self.sim
        self.travelled += float(np.hypot(*(ev.base_in_map[:2] - self.gt_now[:2])))
        self.gt_now = ev.base_in_map
        if not self.kidnapped and self.travelled >= KIDNAP_AT_ROUTE_FRACTION * self.route_length:
            gt = self.gt_now
            target = gt[:2] - KIDNAP_DISTANCE * np.array([math.cos(gt[2]), math.sin(gt[2])])
            if float(self.world.clearance(target)) > self.robot_cfg.footprint_radius + 0.15:
                self.teleport = np.array([gt[:2], target])
                sim.teleport([target[0], target[1], gt[2]])
                self.gt_now = sim.base_in_map
                self.kidnapped, self.kidnap_t = True, ev.stamp

    def sample(self, stamp: float) -> None:
        """The 10 Hz scoring sample: the Localizer's pose now against ground truth."""
        if stamp + 1e-9 >= self.next_sample:
            self.next_sample += 1.0 / SAMPLE_RATE_HZ
            if self.view is not None:
                self.view.ground_truth(stamp, self.gt_now)
            for key, value in (("t", stamp), ("est", self.loc.base_in_map()), ("gt", self.gt_now.copy()),
                               ("distance", self.travelled), ("cov", self.loc.estimate().cov),
                               ("fixed", self.fixed_since_sample)):
                self.samples[key].append(value)
            self.fixed_since_sample = False

    def on_frame(self, stamp: float, waypoint: bool) -> None:
        """Render a ceiling frame and hand it to the Localizer; score AMCL against the fix."""
        sim, loc, scn = self.sim, self.loc, self.spec.scenario
        if self.fault.drops_frame(stamp, sim.base_in_map):
            return
        robot = sim.robot
        image = self.camera.render(sim.base_in_map, self.rng_camera, turn_rate=robot.w,
                                   accel=(robot.accel, robot.v * robot.w))
        detections = loc.detect(image)  # on_image in two halves, so that the recording shows these
        out = loc.on_detections(self.fault.stamp(stamp), detections)
        if self.view is not None:
            if stamp - self.last_image >= 1.0:
                self.last_image = stamp
                self.view.image(stamp, image, markers=[(d.id, d.corners) for d in detections])
            if out is not None:
                self.view.fix(stamp, out.fate, out.base_in_map)
        if out is None or out.base_in_map is None:
            return
        if out.fate == "applied" or (waypoint and not scn.uses_markers):
            self.marker_vs_amcl.append(float(np.hypot(*(out.estimate_before[:2] - out.base_in_map[:2]))))
        if out.fate != "applied":
            return
        if scn.misplaced_marker in out.marker_ids:
            self.misplaced_applied += 1
        if self.kidnap_t is not None and self.first_fix_after_kidnap is None:
            self.first_fix_after_kidnap = stamp
        if scn.fault is not None and self.first_fix_after_fault is None and stamp >= self.fault.end:
            self.first_fix_after_fault = stamp
        self.fixes.append(out.base_in_map)
        self.fixed_since_sample = True
        now = loc.base_in_map()
        sim.set_estimate(now)
        if self.spec.goal is None and float(np.hypot(*(now[:2] - out.estimate_before[:2]))) > REPLAN_JUMP:
            # The estimate moved far: re-plan from it, as /robot_cedri would (the navigation stack of a
            # point-to-point run re-plans from its pose by itself). After a kidnap (E2) the route goes
            # to the goal, as in the dissertation; after a fault it resumes at the first node not yet
            # reached, so that a looped route is still driven whole.
            sim.set_route(replan(self.world.waypoints, now[:2], self.nodes, self.reached, scn.fault is not None))

    def on_waypoint_reached(self, node_id: int) -> None:
        """Advance the route's progress to ``node_id`` when it is one of its next few nodes (a follower
        may pass a node without reporting it)."""
        ahead = self.nodes[self.reached:self.reached + 3]
        if node_id in ahead:
            self.reached += ahead.index(node_id) + 1

    def results(self) -> tuple[dict, dict]:
        spec, scn, sim, loc = self.spec, self.spec.scenario, self.sim, self.loc
        s = self.samples
        t = np.asarray(s["t"])
        est_arr = np.asarray(s["est"]).reshape(-1, 3)
        gt_arr = np.asarray(s["gt"]).reshape(-1, 3)
        fixed = np.asarray(s["fixed"], bool)
        if scn.init == "tracking":
            start_idx = 0 if len(t) else None
        else:
            start_idx = first_converged(np.asarray(s["cov"]).reshape(-1, 3, 3), fixed if scn.uses_markers else None)
        record = {"scenario": scn.name, "route": spec.route, "seed": spec.seed, "drive": spec.drive,
                  "steer_from": spec.steer_from, "pedestrians": spec.pedestrians,
                  "map": "gt" if spec.map_path is None else spec.map_path,
                  **run_metrics(t, est_arr, gt_arr, start_idx, np.asarray(s["distance"]))}
        goal = self.goal_xy
        summary = loc.marker_localizer.rejection_summary()
        rejections = {k: int(v) for k, v in summary.items() if k != "accepted"}
        rejections.update({k: int(loc.corrector.held[k]) for k in ("flagged", "inconsistent")})
        status = loc.status()
        applied = status.fixes_applied if scn.uses_markers else 0
        err = np.hypot(*(est_arr[:, :2] - gt_arr[:, :2]).T) if len(t) else np.zeros(0)
        mva = self.marker_vs_amcl
        record.update({
            "goal_reached": bool(sim.goal_reached and np.hypot(*(self.gt_now[:2] - goal)) < GOAL_TOLERANCE),
            "duration_s": float(sim.time),
            "path_length_m": float(self.travelled),
            "route_length_m": float(self.route_length),
            "collision": bool(sim.collision_ticks > 0),
            "min_clearance_m": float(sim.min_clearance),
            "min_people_clearance_m": float(sim.min_people_clearance) if len(sim.people.circles()) else None,
            "person_contacts": int(sim.person_contacts),
            "person_contacts_moving": int(sim.person_contacts_moving),
            "person_contacts_by_robot": int(sim.person_contacts_by_robot),
            "laser_updates": int(status.laser_updates),
            "fixes_applied": int(applied),
            "corrections_accepted": int(applied),
            "corrections_rejected": int(sum(rejections.values())),
            "markers_accepted": int(summary["accepted"]),
            "rejections": rejections,
            "marker_vs_amcl_err_mean_m": float(np.mean(mva)) if mva else None,
            "marker_vs_amcl_err_max_m": float(np.max(mva)) if mva else None,
        })
        if sim.navigator is not None:
            record.update(_nav_metrics(sim.navigator))
        if scn.misplaced_marker is not None:
            record["misplaced_marker"] = scn.misplaced_marker
            record["misplaced_marker_flagged"] = bool(loc.corrector.monitor.is_flagged(scn.misplaced_marker))
            record["misplaced_marker_fixes_applied"] = int(self.misplaced_applied)
        if scn.kidnap:
            record.update(_kidnap_metrics(t, err, self.kidnap_t, self.first_fix_after_kidnap))
        if scn.fault is not None:
            record.update(fault_metrics(t, err, self.fault, self.first_fix_after_fault))
            record["drops"] = {k: int(v) for k, v in sorted(status.drops.items())}
        traces = {"t": t, "est": est_arr, "gt": gt_arr, "distance": np.asarray(s["distance"]),
                  "fixes": np.asarray(self.fixes).reshape(-1, 3), "teleport": self.teleport}
        return record, traces


def _nav_metrics(nav) -> dict:
    """The navigation stack's counters: plans, re-plans, recoveries and its CPU times [ms]."""
    st = nav.stats
    return {"nav_state": nav.state, "nav_plans": st.plans, "nav_blocked_replans": st.blocked_replans,
            "recoveries": len(st.recoveries), "recovery_counts": st.recovery_counts(),
            "local_step_ms_median": float(np.median(st.local_step_s) * 1e3) if st.local_step_s else None,
            "costmap_update_ms_median": float(np.median(st.costmap_update_s) * 1e3) if st.costmap_update_s else None,
            "tracking_ms_median": float(np.median(st.tracking_s) * 1e3) if st.tracking_s else None,
            "nav_cpu_s": float(sum(st.local_step_s) + sum(st.costmap_update_s) + sum(st.tracking_s))}


def _kidnap_metrics(t, err, kidnap_t, first_fix_t) -> dict:
    """Recovery after the teleport: the first time the error is back below 0.1 m for good."""
    rec, rec_fix = (None, None) if kidnap_t is None else recovery(t, err, kidnap_t, first_fix_t)
    return {"kidnap_t_s": kidnap_t, "kidnap_first_fix_t_s": first_fix_t, "recovered_after_s": rec,
            "recovered_after_fix_s": rec_fix}
