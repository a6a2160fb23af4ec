"""One experiment run: the simulated CeDRI robot driving a route, localized by AMCL and markers.

The robot drives closed loop on its own estimate (``drive="estimate"``, as the real robot
did: a lost filter sends it the wrong way, and that counts) or from ground truth
(``drive="truth"``, which isolates localization). Per run:

1. The simulator emits ground truth and odometry at 50 Hz and LiDAR scans at the preset's rate.
2. Every scan goes to :meth:`tagloc.filters.Amcl.update`, which applies ROS amcl's gates.
3. In marker scenarios the ceiling camera renders a frame at 10 Hz; the detector and
   :class:`~tagloc.markers.localize.MarkerLocalizer` turn it into a fix, and
   :class:`~tagloc.correction.MarkerCorrector` applies the scenario's trigger and policy
   (the filter is first moved to the frame's odometry, so the fix and the particles refer to
   the same instant). AMCL-only runs render a frame only at waypoints, to score AMCL against
   the marker fix there (the dissertation's real-robot metric, Tables 6.3/6.4).
4. The estimate the robot uses is the last filter estimate carried forward by odometry (the
   tf chain map→odom→base_link). It is scored against ground truth at 10 Hz.
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from tagloc.errors import ConfigError
from tagloc.experiments.metrics import first_converged, run_metrics
from tagloc.experiments.scenarios import Scenario
from tagloc.geometry import compose, inverse, wrap_angle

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


@dataclass(frozen=True)
class RunSpec:
    """One run: scenario, route (1–3), seed, driving mode, map, and an optional route cut.

    ``waypoints`` keeps only the first K nodes of the route (a short segment for tests).
    ``map_path`` None means the ground-truth map rasterised from the world.
    """

    scenario: Scenario
    route: int
    seed: int
    drive: str = "estimate"
    map_path: str | None = None
    waypoints: int | None = None

    def __post_init__(self):
        if self.drive not in ("estimate", "truth"):
            raise ConfigError(f"drive={self.drive!r} must be 'estimate' or 'truth'")

    @property
    def key(self) -> str:
        return f"{self.scenario.name}_r{self.route}_s{self.seed}"


def amcl_config(scenario: Scenario):
    """The AMCL parameters of every scenario: ROS names; documented in docs/experiments.md."""
    from tagloc.filters import AmclConfig

    tracking = scenario.init == "tracking"
    return AmclConfig(
        min_particles=500,
        max_particles=3000 if tracking else 10000,
        laser_model_type="likelihood_field",
        laser_max_beams=60,
        laser_sigma_hit=0.1,
        laser_z_hit=0.9,
        laser_z_rand=0.1,
        laser_likelihood_max_dist=2.0,
        laser_likelihood_surface=True,
        odom_model_type="diff-corrected",
        update_min_d=0.1,
        update_min_a=0.1,
        resample_interval=1,
        recovery_alpha_slow=0.0 if tracking else 0.001,
        recovery_alpha_fast=0.0 if tracking else 0.1,
        odom_alpha1=0.05,
        odom_alpha2=0.05,
        odom_alpha3=0.05,
        odom_alpha4=0.05,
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


def _localizer_database(world, scenario: Scenario):
    from tagloc.markers.database import MarkerDatabase

    db = world.marker_database()
    if scenario.misplaced_marker is None:
        return db
    moved = []
    for m in db:
        if m.id == scenario.misplaced_marker:
            dx, dy = MISPLACED_OFFSET
            m = dataclasses.replace(m, x=m.x + dx, y=m.y + dy, yaw=float(wrap_angle(m.yaw + MISPLACED_YAW)))
        moved.append(m)
    return MarkerDatabase(moved, source=f"{db.source} with marker {scenario.misplaced_marker} misplaced")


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
    from tagloc.correction.policies import PolicyConfig
    from tagloc.correction.triggers import CorrectorConfig, MarkerCorrector
    from tagloc.filters import Amcl
    from tagloc.markers.detection import DetectorConfig, MarkerDetector
    from tagloc.markers.localize import MarkerLocalizer, MarkerLocalizerConfig
    from tagloc.sim.camera import CeilingCamera
    from tagloc.sim.lidar import lidar_preset
    from tagloc.sim.people import PeopleConfig
    from tagloc.sim.robot import robot_preset
    from tagloc.sim.simulation import (
        GroundTruth,
        Odometry,
        Scan,
        SimConfig,
        Simulation,
        WaypointReached,
        start_pose,
    )

    scn = spec.scenario
    world = cedri_world()
    nodes = world.waypoints.route(str(spec.route))
    if spec.waypoints is not None:
        nodes = nodes[: max(2, spec.waypoints)]
    grid = load_experiment_map(spec.map_path)
    check_map_covers(grid, world, nodes)
    robot_cfg = robot_preset(scn.robot)
    lidar_cfg = lidar_preset(scn.lidar)
    route_length = world.waypoints.path_length(nodes)
    max_duration = TIME_LIMIT_FACTOR * route_length / (0.5 * robot_cfg.max_vel_x) + 30.0
    sim = Simulation(
        world,
        nodes,
        robot=robot_cfg,
        lidar=lidar_cfg,
        camera=None,
        people=PeopleConfig(count=scn.people),
        seed=_seed_for(spec),
        config=SimConfig(
            max_duration=max_duration, steer_from="estimate" if spec.drive == "estimate" else "ground_truth"
        ),
    )
    rng_filter, rng_correct, rng_camera = (np.random.default_rng(s) for s in _filter_seed(spec).spawn(3))
    amcl = Amcl(
        amcl_config(scn),
        grid,
        lidar_cfg.angles,
        tuple(lidar_cfg.laser_in_base),
        rng=rng_filter,
        range_min=lidar_cfg.range_min,
        range_max=lidar_cfg.range_max,
    )
    start = start_pose(world, nodes)
    if scn.init == "tracking":
        amcl.reset(start, np.diag([0.05**2, 0.05**2, math.radians(3.0) ** 2]))
    else:
        amcl.global_localization()

    cam_cfg = _camera_config(scn)
    camera = CeilingCamera(cam_cfg, markers=world.marker_database(), ceiling_height=world.ceiling_height)
    detector = MarkerDetector(DetectorConfig(dictionary=cam_cfg.dictionary), camera.camera)
    gates = {} if scn.gated else dict(max_viewing_angle=math.pi / 2, max_reprojection_error=1e9, edge_margin=0.0)
    localizer = MarkerLocalizer(
        MarkerLocalizerConfig(combine=scn.combine, **gates),
        camera.camera,
        cam_cfg.camera_in_base,
        _localizer_database(world, scn),
        detector=detector,
    )
    corrector = MarkerCorrector(
        CorrectorConfig(trigger=scn.trigger, policy=PolicyConfig(policy=scn.policy or "reset")), rng_correct
    )
    if scn.uses_markers:
        corrector.on_navigation_start()

    # tf: the estimate at the last filter change, and the odometry then.
    est = amcl.estimate()
    odom_in_map = est.pose.copy()
    odom_now = np.zeros(3)
    gt_now = start.copy()
    t_samples, est_samples, gt_samples, dist_samples, fixed_flags, cov_samples = [], [], [], [], [], []
    fixes: list[np.ndarray] = []
    marker_vs_amcl: list[float] = []
    travelled = 0.0
    next_sample = 0.0
    next_frame = 0.0
    fixed_since_sample = False
    kidnap_t = None
    kidnapped = not scn.kidnap
    first_fix_after_kidnap = None
    applied = 0
    misplaced_applied = 0
    last_scan = None
    teleport = np.zeros((0, 2))

    def publish():
        nonlocal est, odom_in_map
        est = amcl.estimate()
        odom_in_map = compose(est.pose, inverse(odom_now))
        sim.set_estimate(est.pose)

    def process_frame(t: float, waypoint: bool):
        nonlocal applied, misplaced_applied, fixed_since_sample, first_fix_after_kidnap
        image = camera.render(
            sim.base_in_map, rng_camera, turn_rate=sim.robot.w, accel=(sim.robot.accel, sim.robot.v * sim.robot.w)
        )
        observations, fix = localizer.locate(image, "camera frame")
        current = compose(odom_in_map, odom_now)
        if not scn.uses_markers:
            if waypoint and fix is not None:
                marker_vs_amcl.append(float(np.hypot(*(current[:2] - fix.base_in_map[:2]))))
            return
        if fix is not None:
            amcl.advance(odom_now)
            if scn.gated:
                scan_fit = None if last_scan is None else (lambda poses: amcl.scan_likelihood(poses, last_scan))
                fix = localizer.combine(corrector.screen(amcl, observations, scan_fit))
        event = corrector.on_frame(amcl, fix)
        if event.result is None:
            return
        marker_vs_amcl.append(float(np.hypot(*(current[:2] - fix.base_in_map[:2]))))
        if scn.policy == "reset":
            amcl.advance(odom_now)
        applied += 1
        if scn.misplaced_marker in event.marker_ids:
            misplaced_applied += 1
        if kidnap_t is not None and first_fix_after_kidnap is None:
            first_fix_after_kidnap = t
        fixes.append(np.asarray(fix.base_in_map, float))
        fixed_since_sample = True
        jumped = float(np.hypot(*(est.pose[:2] - fix.base_in_map[:2])))
        publish()
        if jumped > REPLAN_JUMP:
            # The estimate moved far (a kidnap recovered): re-plan from it, as /robot_cedri would.
            sim.set_route(world.waypoints.plan(est.pose[:2], nodes[-1]))

    for ev in sim.run():
        if isinstance(ev, GroundTruth):
            travelled += float(np.hypot(*(ev.base_in_map[:2] - gt_now[:2])))
            gt_now = ev.base_in_map
            if not kidnapped and travelled >= KIDNAP_AT_ROUTE_FRACTION * route_length:
                target = gt_now[:2] - KIDNAP_DISTANCE * np.array([math.cos(gt_now[2]), math.sin(gt_now[2])])
                if float(world.clearance(target)) > robot_cfg.footprint_radius + 0.15:
                    teleport = np.array([gt_now[:2], target])
                    sim.teleport([target[0], target[1], gt_now[2]])
                    gt_now = sim.base_in_map
                    kidnapped, kidnap_t = True, ev.stamp
            if ev.stamp + 1e-9 >= next_sample:
                next_sample += 1.0 / SAMPLE_RATE_HZ
                t_samples.append(ev.stamp)
                est_samples.append(compose(odom_in_map, odom_now))
                gt_samples.append(gt_now.copy())
                dist_samples.append(travelled)
                cov_samples.append(est.cov)
                fixed_flags.append(fixed_since_sample)
                fixed_since_sample = False
            if scn.uses_markers and ev.stamp + 1e-9 >= next_frame:
                next_frame += 1.0 / SAMPLE_RATE_HZ
                process_frame(ev.stamp, waypoint=False)
        elif isinstance(ev, Odometry):
            odom_now = ev.base_in_odom
        elif isinstance(ev, Scan):
            odom_now = ev.base_in_odom
            last_scan = ev.ranges
            if amcl.update(odom_now, ev.ranges):
                publish()
        elif isinstance(ev, WaypointReached):
            if scn.uses_markers:
                corrector.on_waypoint()
            else:
                process_frame(ev.stamp, waypoint=True)

    t = np.asarray(t_samples)
    est_arr = np.asarray(est_samples).reshape(-1, 3)
    gt_arr = np.asarray(gt_samples).reshape(-1, 3)
    dist = np.asarray(dist_samples)
    fixed = np.asarray(fixed_flags, bool)
    if scn.init == "tracking":
        start_idx = 0 if len(t) else None
    else:
        start_idx = first_converged(np.asarray(cov_samples).reshape(-1, 3, 3), fixed if scn.uses_markers else None)
    record = {
        "scenario": scn.name,
        "route": spec.route,
        "seed": spec.seed,
        "drive": spec.drive,
        "map": "gt" if spec.map_path is None else spec.map_path,
        **run_metrics(t, est_arr, gt_arr, start_idx, dist),
    }
    goal = world.waypoints.poses[world.waypoints.index(nodes[-1]), :2]
    summary = localizer.rejection_summary()
    rejections = {k: int(v) for k, v in summary.items() if k != "accepted"}
    rejections.update({k: int(corrector.held[k]) for k in ("flagged", "inconsistent")})
    err = np.hypot(*(est_arr[:, :2] - gt_arr[:, :2]).T) if len(t) else np.zeros(0)
    record.update(
        {
            "goal_reached": bool(sim.goal_reached and np.hypot(*(gt_now[:2] - goal)) < GOAL_TOLERANCE),
            "duration_s": float(sim.time),
            "path_length_m": float(travelled),
            "route_length_m": float(route_length),
            "collision": bool(sim.collision_ticks > 0),
            "min_clearance_m": float(sim.min_clearance),
            "corrections_accepted": int(applied),
            "corrections_rejected": int(sum(rejections.values())),
            "markers_accepted": int(summary["accepted"]),
            "rejections": rejections,
            "marker_vs_amcl_err_mean_m": float(np.mean(marker_vs_amcl)) if marker_vs_amcl else None,
            "marker_vs_amcl_err_max_m": float(np.max(marker_vs_amcl)) if marker_vs_amcl else None,
        }
    )
    if scn.misplaced_marker is not None:
        record["misplaced_marker"] = scn.misplaced_marker
        record["misplaced_marker_flagged"] = bool(corrector.monitor.is_flagged(scn.misplaced_marker))
        record["misplaced_marker_fixes_applied"] = int(misplaced_applied)
    if scn.kidnap:
        record.update(_kidnap_metrics(t, err, kidnap_t, first_fix_after_kidnap))
    traces = {"t": t, "est": est_arr, "gt": gt_arr, "distance": dist, "fixes": np.asarray(fixes).reshape(-1, 3),
              "teleport": teleport}
    return record, traces


def _kidnap_metrics(t, err, kidnap_t, first_fix_t) -> dict:
    """Recovery after the teleport: the first time the error is back below 0.1 m for good."""
    out = {"kidnap_t_s": kidnap_t, "kidnap_first_fix_t_s": first_fix_t, "recovered_after_s": None,
           "recovered_after_fix_s": None}
    if kidnap_t is None or not len(t):
        return out
    after = t >= kidnap_t
    bad = np.flatnonzero(after & (err >= 0.1))
    if not bad.size:
        back = float(t[after][0])
    elif bad[-1] + 1 < len(t):
        back = float(t[bad[-1] + 1])
    else:
        return out
    out["recovered_after_s"] = back - kidnap_t
    if first_fix_t is not None:
        out["recovered_after_fix_s"] = max(0.0, back - first_fix_t)
    return out
