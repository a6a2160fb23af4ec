"""tagloc nav bench: the pairs' shortest paths against geometry, the summary against its records."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tagloc.bench.nav import FREE_CLEARANCE, MIN_PAIR_DISTANCE, _string_pull, check_bars, sample_pairs, summarise
from tagloc.cli import main
from tagloc.experiments.runner import cedri_world, load_experiment_map


def test_pairs_are_free_apart_and_their_shortest_path_is_bounded():
    world = cedri_world()
    pairs = sample_pairs(world, load_experiment_map(None), 3, np.random.default_rng(1))
    assert len(pairs) == 3
    for p in pairs:
        xy = np.array([p["start"][:2], p["goal"][:2]])
        assert world.clearance(xy).min() >= FREE_CLEARANCE
        straight = float(np.hypot(*(xy[1] - xy[0])))
        assert straight >= MIN_PAIR_DISTANCE
        # No shorter than the straight line, and no longer than an octile grid path can be
        # (the straight line's octile bound, plus the corridors' detours, stays under 3x here).
        assert straight - 1e-9 <= p["shortest_m"] < 3.0 * straight


def test_string_pulling_collapses_a_staircase_onto_its_chord():
    world = cedri_world()
    # A staircase in open space collapses onto its chord when nothing is in the way.
    start = np.array(world.waypoints.poses[0, :2])
    clear = world.clearance(start[None])[0]
    assert clear > 0.5
    steps = np.array([start + [0.0, 0.0], start + [0.1, 0.0], start + [0.1, 0.1], start + [0.2, 0.1],
                      start + [0.2, 0.2]])
    pulled = _string_pull(world.clearance, steps, 0.1)
    assert len(pulled) == 2
    assert float(np.hypot(*(pulled[1] - pulled[0]))) == pytest.approx(math.hypot(0.2, 0.2))


def test_summary_and_bars_from_records():
    def rec(people, success, contacts, moving, ratio, t, bump=False, by_robot=0):
        return {"people": people, "success": success, "static_collision": bump, "person_contacts": contacts,
                "person_contacts_moving": moving, "person_contacts_by_robot": by_robot,
                "path_ratio": ratio, "time_to_goal_s": t, "recoveries": 1,
                "local_step_ms_median": 2.0, "costmap_update_ms_median": 0.5, "nav_cpu_s": 1.0, "run_cpu_s": 4.0}

    runs = [rec(0, True, 0, 0, 1.05, 20.0), rec(0, True, 0, 0, 1.10, 30.0),
            rec(10, True, 2, 0, 1.20, 40.0), rec(10, False, 1, 1, 2.0, 90.0, bump=True, by_robot=1),
            rec(10, True, 0, 0, 1.10, 30.0), rec(10, True, 0, 0, 1.10, 30.0)]
    s0, s10 = summarise(runs, 0), summarise(runs, 10)
    assert s0["success_rate"] == 1.0 and s0["person_contact_rate"] == 0.0
    assert s0["path_ratio_median"] == pytest.approx(1.075)
    assert s0["time_to_goal_median_s"] == pytest.approx(25.0)
    assert s0["cpu_share"] == pytest.approx(0.25)
    # Failed runs count in the rates, not in the path and time medians.
    assert s10["success_rate"] == 0.75 and s10["path_ratio_median"] == pytest.approx(1.10)
    assert s10["person_contact_rate"] == 0.5 and s10["person_contact_moving_rate"] == 0.25
    assert s10["person_contact_by_robot_rate"] == 0.25
    assert s10["static_collision_rate"] == 0.25 and s10["recoveries"] == 4
    bars = check_bars([s0, s10])
    assert bars["success_rate@0"] and not bars["success_rate@10"]
    assert not bars["person_contact_rate"] and not bars["static_collision_rate"]
    assert bars["path_ratio_median"] and bars["local_step_ms_median"]


def test_nav_bench_cli_rejects_bad_arguments(tmp_path, capsys):
    out = tmp_path / "b.json"
    assert main(["nav", "bench", "--pairs", "0", "--json", str(out)]) == 1
    assert "--pairs must be >= 1" in capsys.readouterr().err
    assert main(["nav", "bench", "--people", "a,b", "--json", str(out)]) == 1
    assert "--people expects" in capsys.readouterr().err
    assert main(["nav", "bench", "--pairs", "3", "--only", "1,3", "--json", str(out)]) == 1
    assert "--only must name pairs in 0..2" in capsys.readouterr().err
    assert main(["nav", "bench", "--only", "x", "--json", str(out)]) == 1
    assert "--only expects" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["nav", "bench", "--pedestrians", "polite", "--json", str(out)])
    assert "invalid choice" in capsys.readouterr().err
    assert not out.exists()
