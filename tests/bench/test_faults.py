"""The fault matrix's measures and its furniture fault (the runs themselves: benchmarks/faults.py, minutes each)."""

import numpy as np

from tagloc.bench.faults import FAULTS, move_cabinet, recovery, summarize
from tagloc.bench.soak import loop_route
from tagloc.experiments.runner import cedri_world
from tagloc.sim.lidar import Lidar, lidar_preset


def test_recovery_is_the_first_time_the_error_stays_below_0_1_m():
    t = np.arange(0.0, 10.0, 0.5)
    err = np.full(t.size, 0.05)
    err[(t >= 2.0) & (t < 6.0)] = 0.4
    err[t == 4.0] = 0.05  # a dip that does not last
    assert recovery(t, err, start=3.0, fix_t=5.0) == (3.0, 1.0)  # back at t = 6
    assert recovery(t, err, start=7.0, fix_t=None) == (0.0, None)
    err[-1] = 0.2
    assert recovery(t, err, start=3.0, fix_t=5.0) == (None, None)
    assert sorted(FAULTS) == [f"F{k}" for k in range(1, 10)]


def test_summary_takes_the_worst_run_and_the_bar():
    def run(fault, markers, err, rec, fix, goal):
        return {"fault": fault, "markers": markers, "max_err_m": err, "recovered_after_s": rec,
                "recovered_after_fix_s": fix, "goal_reached": goal}

    runs = [run("F1", True, 0.2, 1.0, 0.5, True), run("F1", True, 0.4, 3.0, 4.9, True),
            run("F2", True, 0.3, 6.0, 5.1, True), run("F3", True, 0.1, 0.0, 0.0, False),
            run("F3", True, 0.1, 0.0, 0.0, True), run("F1", False, 9.0, None, None, False)]
    s = summarize(runs)
    assert s["F1"] == {"runs": 2, "max_err_m": 0.4, "recovered_after_s": 3.0, "goal_rate": 1.0,
                       "recovered_after_fix_s": 4.9, "meets_bar": True}
    assert not s["F2"]["meets_bar"]  # 5.1 s after the fix
    assert s["F3"]["goal_rate"] == 0.5 and not s["F3"]["meets_bar"]
    assert s["F1-amcl"] == {"runs": 1, "max_err_m": 9.0, "recovered_after_s": None, "goal_rate": 0.0}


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
