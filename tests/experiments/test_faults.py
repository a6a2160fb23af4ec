"""The fault matrix (F1-F9): each fault is really applied, its measures, and one short F-run end to end.

The full matrix (162 runs): ``tagloc experiment --scenarios F1,F1-amcl,...,F9,F9-amcl --seeds 3``.
"""

import math

import numpy as np
import pytest

from tagloc.errors import ConfigError
from tagloc.experiments.experiment import run_experiment
from tagloc.experiments.faults import (
    CLOCK_JUMP_S,
    FAULT_AT,
    LIGHTS_OFF_RADIUS_M,
    FaultInjector,
    fault_summary,
    loop_route,
    move_cabinet,
    recovery,
)
from tagloc.experiments.report import write_report
from tagloc.experiments.runner import RunSpec, _rendered_markers, _Run, cedri_world, replan
from tagloc.experiments.scenarios import SCENARIOS, Scenario
from tagloc.geometry import compose, relative
from tagloc.sim.lidar import Lidar, lidar_preset
from tagloc.sim.simulation import Odometry, Scan


def _events(name: str, until: float):
    """The runner's set-up of scenario ``name`` on route 1 (seed 0) and its simulator's events up to ``until`` [s]."""
    run = _Run(RunSpec(SCENARIOS[name], 1, 0))
    events = []
    for ev in run.sim.run():
        if ev.stamp > until:
            break
        events.append(ev)
    return run, events


@pytest.fixture(scope="module")
def f1():
    return _events("F1", FAULT_AT + 6.0)


def test_the_matrix_is_f1_to_f9_with_twins():
    names = [n for n in SCENARIOS if n.startswith("F")]
    assert names == [f"F{k}{t}" for k in range(1, 10) for t in ("", "-amcl")]
    assert SCENARIOS["F2"].fault == "lidar_dropout" and SCENARIOS["F2"].fault_s == 10.0
    assert SCENARIOS["F5-amcl"].fault == "odom_scale" and not SCENARIOS["F5-amcl"].uses_markers
    assert SCENARIOS["F9"].uses_markers and SCENARIOS["F9"].loops == 2
    with pytest.raises(ConfigError, match="unknown fault 'rain'"):
        Scenario("X", fault="rain")


def test_lidar_dropout_removes_exactly_2_s_of_scans(f1):
    run, events = f1
    assert run.nodes == loop_route(cedri_world().waypoints.route("1"), 2)
    stamps = np.array([ev.stamp for ev in events if isinstance(ev, Scan)])
    kept = stamps[[not run.fault.drops_scan(t) for t in stamps]]
    assert len(stamps) - len(kept) == 80  # 2 s of a 40 Hz LiDAR
    gap = np.diff(kept).max()
    assert gap == pytest.approx(2.0 + 1 / 40, abs=0.021)  # within a 50 Hz physics tick
    assert kept[np.argmax(np.diff(kept))] < FAULT_AT <= kept[np.argmax(np.diff(kept)) + 1] - 2.0
    f2 = FaultInjector("lidar_dropout", 10.0, [0, 0])
    assert f2.drops_scan(19.99) and not f2.drops_scan(20.0) and not f2.drops_scan(9.99)


def _odometry(run, events):
    t = np.array([ev.stamp for ev in events if isinstance(ev, Odometry)])
    true = np.array([ev.base_in_odom for ev in events if isinstance(ev, Odometry)])
    reported = np.array([run.fault.odom(s, p) for s, p in zip(t, true, strict=True)])
    return t, true, reported


def test_odometry_jumps_0_5_m_forward_once():
    run, events = _events("F4", FAULT_AT + 1.0)
    t, true, reported = _odometry(run, events)
    k = int(np.flatnonzero(t >= FAULT_AT)[0])
    np.testing.assert_allclose(reported[:k], true[:k])
    steps_true, steps_reported = relative(true[:-1], true[1:]), relative(reported[:-1], reported[1:])
    np.testing.assert_allclose(steps_reported[k - 1], compose(steps_true[k - 1], [0.5, 0.0, 0.0]), atol=1e-12)
    others = np.arange(len(steps_true)) != k - 1
    np.testing.assert_allclose(steps_reported[others], steps_true[others], atol=1e-12)
    assert np.hypot(*(reported[-1, :2] - true[-1, :2])) == pytest.approx(0.5, abs=0.02)
    # A scan between two odometry messages gets the same jump
    scan = next(ev for ev in events if isinstance(ev, Scan) and ev.stamp > t[-2])
    np.testing.assert_allclose(relative(reported[-1], run.fault.scan_odom(scan.base_in_odom)),
                               relative(true[-1], scan.base_in_odom), atol=1e-12)


def test_odometry_scale_is_1_2_for_5_s():
    run, events = _events("F5-amcl", FAULT_AT + 8.0)
    t, true, reported = _odometry(run, events)
    step = lambda p: np.hypot(*np.diff(p[:, :2], axis=0).T)  # noqa: E731
    during = (t[1:] >= FAULT_AT) & (t[1:] < FAULT_AT + 5.0)
    assert step(true)[during].sum() > 1.0  # the robot is driving
    np.testing.assert_allclose(step(reported)[during], 1.2 * step(true)[during], atol=1e-9)
    np.testing.assert_allclose(step(reported)[~during], step(true)[~during], atol=1e-9)


def test_clock_jump_is_one_clock_reset_of_the_localizer():
    run, events = _events("F6-amcl", FAULT_AT + 1.0)
    for ev in events:
        if isinstance(ev, Odometry):
            run.loc.on_odom(run.fault.stamp(ev.stamp), run.fault.odom(ev.stamp, ev.base_in_odom))
    assert run.fault.stamp(FAULT_AT - 0.02) == FAULT_AT - 0.02
    assert run.fault.stamp(FAULT_AT + 0.5) == FAULT_AT + 0.5 + CLOCK_JUMP_S
    assert run.loc.status().drops == {"clock_reset": 1}


def test_camera_dropout_and_lights_off_drop_frames():
    f3 = FaultInjector("camera_dropout", 30.0, [0.0, 0.0])
    frames = np.arange(0.0, 50.0, 0.1)
    dropped = frames[[f3.drops_frame(t, [0.0, 0.0, 0.0]) for t in frames]]
    assert len(dropped) == 300 and dropped.min() >= FAULT_AT and dropped.max() < FAULT_AT + 30.0
    middle = np.array([3.0, -1.0])
    f8 = FaultInjector("lights_off", 0.0, middle)
    near, far = [*middle + [LIGHTS_OFF_RADIUS_M - 0.1, 0.0], 0.0], [*middle + [0.0, LIGHTS_OFF_RADIUS_M + 0.1], 0.0]
    assert f8.drops_frame(FAULT_AT, near) and not f8.drops_frame(FAULT_AT, far)
    assert not f8.drops_frame(FAULT_AT - 0.1, near)
    assert not FaultInjector(None, 0.0, middle).drops_frame(FAULT_AT, near)


def test_removed_marker_is_not_rendered():
    from tagloc.markers.detection import DetectorConfig, MarkerDetector
    from tagloc.sim.camera import CeilingCamera, CeilingCameraConfig

    world = cedri_world()
    nodes = loop_route(world.waypoints.route("1"), 2)
    full, removed = world.marker_database(), _rendered_markers(world, SCENARIOS["F7"], nodes)
    (gone,) = {m.id for m in full} - {m.id for m in removed}
    middle = world.waypoints.poses[world.waypoints.index(nodes[len(nodes) // 2]), :2]
    assert gone == min(full, key=lambda m: math.hypot(m.x - middle[0], m.y - middle[1])).id
    assert len(_rendered_markers(world, SCENARIOS["F8"], nodes)) == len(full)
    m = next(m for m in full if m.id == gone)
    cfg = CeilingCameraConfig()
    seen = []
    for db in (full, removed):
        cam = CeilingCamera(cfg, markers=db, ceiling_height=world.ceiling_height)
        image = cam.render([m.x, m.y, 0.0], np.random.default_rng(0))
        seen.append({d.id for d in MarkerDetector(DetectorConfig(dictionary=cfg.dictionary), cam.camera).detect(image)})
    assert gone in seen[0] and gone not in seen[1]


def test_moved_cabinet_is_in_the_simulated_world_only():
    run = _Run(RunSpec(SCENARIOS["F9"], 1, 0))
    changed = np.flatnonzero((run.sim.world.segments != run.world.segments).any(axis=1))
    assert len(changed) == 4
    np.testing.assert_allclose(run.sim.world.segments[changed] - run.world.segments[changed],
                               np.tile([1.0, 0.0], (4, 2)))
    assert run.world is cedri_world()  # the world the map is made from


def test_recovery_is_the_first_time_the_error_stays_below_0_1_m():
    t = np.arange(0.0, 10.0, 0.5)
    err = np.full(t.size, 0.05)
    err[(t >= 2.0) & (t < 6.0)] = 0.4
    err[t == 4.0] = 0.05  # a dip that does not last
    assert recovery(t, err, start=3.0, fix_t=5.0) == (3.0, 1.0)  # back at t = 6
    assert recovery(t, err, start=7.0, fix_t=None) == (0.0, None)
    err[-1] = 0.2
    assert recovery(t, err, start=3.0, fix_t=5.0) == (None, None)


def test_summary_takes_the_worst_run_and_the_bar():
    def run(name, err, rec, fix, goal):
        return {"scenario": name, "fault": "odom_jump", "fault_max_err_m": err, "recovered_after_s": rec,
                "recovered_after_fix_s": fix, "goal_reached": goal}

    runs = [run("F1", 0.2, 1.0, 0.5, True), run("F1", 0.4, 3.0, 4.9, True),
            run("F2", 0.3, 6.0, 5.1, True), run("F3", 0.1, 0.0, 0.0, False),
            run("F3", 0.1, 0.0, 0.0, True), run("F1-amcl", 9.0, None, None, False),
            {"scenario": "S1", "goal_reached": True}]
    s = fault_summary(runs)
    assert s["F1"] == {"fault": "odom_jump", "runs": 2, "max_err_m": 0.4, "recovered_after_s": 3.0,
                       "goal_rate": 1.0, "recovered_after_fix_s": 4.9, "meets_bar": True}
    assert not s["F2"]["meets_bar"]  # 5.1 s after the fix
    assert s["F3"]["goal_rate"] == 0.5 and not s["F3"]["meets_bar"]
    assert s["F1-amcl"] == {"fault": "odom_jump", "runs": 1, "max_err_m": 9.0, "recovered_after_s": None,
                            "goal_rate": 0.0}
    assert "S1" not in s


def test_a_fault_run_re_plans_through_the_rest_of_its_looped_route():
    """After a jump of the estimate, E2 (kidnap) plans to the goal; a fault run resumes its route."""
    graph = cedri_world().waypoints
    nodes = loop_route(graph.route("3"), 2)
    reached = len(nodes) // 3
    xy = graph.poses[graph.index(nodes[reached]), :2] + [0.05, 0.0]  # just past the next node
    to_goal = replan(graph, xy, nodes, reached, resume=False)
    assert to_goal == graph.plan(xy, nodes[-1])
    resumed = replan(graph, xy, nodes, reached, resume=True)
    assert resumed[0] == nodes[reached] and resumed[1:] == nodes[reached + 1:]
    assert graph.path_length(resumed) > 2 * graph.path_length(to_goal)
    # At the end of the route both are the same.
    assert replan(graph, xy, nodes, len(nodes) - 1, resume=True) == graph.plan(xy, nodes[-1])


def test_moved_cabinet_is_1_m_along_its_wall_and_seen_by_the_lidar():
    world = cedri_world()
    moved, name = move_cabinet(world, loop_route(world.waypoints.route("1"), 2))
    old = next(o for o in world.obstacles if o.name == name).polygon
    new = next(o for o in moved.obstacles if o.name == name).polygon
    assert name == "cabinets_2"
    np.testing.assert_allclose(new - old, np.tile([1.0, 0.0], (4, 1)))  # along its 1.8 m side, into the hall
    changed = np.flatnonzero((moved.segments != world.segments).any(axis=1))
    assert len(changed) == 4  # its four edges, nothing else
    np.testing.assert_allclose(moved.segments[changed] - world.segments[changed], np.tile([1.0, 0.0], (4, 2)))
    # A beam straight to -y from (1.7, 0) ends on the moved cabinet's front (y = -0.8); in the mapped
    # world the cabinet ends at x = 1.2, so the same beam reaches the wall behind it (y = -1.25).
    cfg = lidar_preset("ust10lx")
    pose = np.array([1.7, 0.0, -np.pi / 2])
    beam = np.argmin(np.abs(cfg.angles))
    r_moved, r_mapped = (Lidar(cfg, w).true_ranges(pose)[beam] for w in (moved, world))
    assert abs((r_mapped - r_moved) - 0.45) < 0.01


def test_a_short_odometry_jump_run_end_to_end(tmp_path):
    """F4 and its twin on the first 2 waypoints of route 1, driven out and back twice, through tagloc experiment."""
    out = tmp_path / "f4"
    results = run_experiment([SCENARIOS["F4"], SCENARIOS["F4-amcl"]], [1], 1, out, workers=1, waypoints=2,
                             progress=False)
    runs = {r["scenario"]: r for r in results["runs"]}
    for r in runs.values():
        assert r["fault"] == "odom_jump" and r["fault_t_s"] == FAULT_AT and r["goal_reached"]
        assert r["duration_s"] > FAULT_AT + 5.0
        assert 0.4 < r["fault_max_err_m"] < 0.7  # the 0.5 m jump itself
    ours, amcl = runs["F4"], runs["F4-amcl"]
    assert FAULT_AT <= ours["fault_first_fix_t_s"] < FAULT_AT + 0.5
    assert ours["recovered_after_fix_s"] < 1.0 and ours["recovered_after_s"] < amcl["recovered_after_s"]
    assert amcl["recovered_after_fix_s"] is None and amcl["fixes_applied"] == 0
    summary = results["faults"]
    assert summary["F4"]["meets_bar"] and summary["F4"]["runs"] == 1
    assert summary["F4-amcl"]["max_err_m"] == amcl["fault_max_err_m"]
    report = write_report(results, out).read_text()
    assert "### Fault matrix" in report and "| F4 | odom_jump | 1 |" in report
