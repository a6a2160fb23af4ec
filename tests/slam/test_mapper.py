import bz2
import json

import numpy as np
import pytest

from tagloc.cli import main
from tagloc.errors import ConfigError, FormatError, InputError
from tagloc.eval import relation_errors
from tagloc.experiments.mapping import slam_config
from tagloc.io import read_carmen, read_relations, read_tum
from tagloc.maps import load_map
from tagloc.slam import run_slam
from tests.conftest import shared_path

N_PREFIX = 1200


def _write_prefix(src, path, kind, n):
    """The first lines of a log up to its ``n``-th ``kind`` (FLASER or ROBOTLASER1) line, as a .clf file."""
    with bz2.open(src, "rt") as fh:
        lines, scans = [], 0
        for line in fh:
            if scans == n:
                break
            lines.append(line)
            scans += line.startswith(kind)
    path.write_text("".join(lines))
    return path


@pytest.fixture(scope="module")
def intel_prefix(tmp_path_factory):
    """The first lines of the Intel log (1,200 scans, about 4 minutes), as a .clf file."""
    src = shared_path("datasets", "intel-lab", "intel.clf.bz2")
    return _write_prefix(src, tmp_path_factory.mktemp("intel") / "intel_prefix.clf", "FLASER", N_PREFIX)


# log, relations, scan line kind, scans, bound on the mean relation error [m], [deg] (measured: see docs/slam.md)
PREFIXES = {
    "intel": ("intel-lab/intel.clf.bz2", "intel-lab/intel.relations", "FLASER", N_PREFIX, 0.03, 0.5),
    "aces": ("aces/aces.clf.bz2", "aces/aces.relations", "FLASER", 1500, 0.05, 0.5),
    "fr-clinic": ("fr-clinic/fr-clinic_robotlaser.clf.bz2", "fr-clinic/fr-clinic.relations", "ROBOTLASER1", 900,
                  0.10, 1.0),
}


@pytest.mark.parametrize("name", list(PREFIXES))
def test_log_prefix_maps_with_bounded_error(name, tmp_path):
    log_file, relations, kind, n, max_trans, max_rot = PREFIXES[name]
    path = _write_prefix(shared_path("datasets", *log_file.split("/")), tmp_path / "prefix.clf", kind, n)
    log = read_carmen(path)
    assert len(log) == n
    rel = read_relations(shared_path("datasets", *relations.split("/")))
    res = run_slam(log.scan_times, log.ranges, log.angles, log.valid, log.odom_poses, log.laser_in_base,
                   slam_config("default"))
    err = relation_errors(res.times, res.poses, rel)
    odom = relation_errors(log.scan_times, log.odom_poses, rel)
    print(name, err.as_dict() | {"unmatched_lines": None}, res.stats["loop_rejected"])
    assert err.relations_used == odom.relations_used > 100
    assert err.relations_unmatched == len(rel) - err.relations_used
    assert err.trans_abs_mean_m < max_trans
    assert err.rot_abs_mean_deg < max_rot
    assert err.trans_max_m < 0.5  # one false loop closure shows up here
    assert res.grid.occupied.sum() > 2000
    assert res.stats["nodes"] <= n
    rejected = res.stats["loop_rejected"]
    assert res.stats["loop_candidates"] == res.stats["loop_closures"] + sum(rejected.values())
    assert len(res.closures["status"]) == res.stats["loop_candidates"] - rejected["score"]


def test_map_cli_writes_outputs_and_refuses_to_overwrite(intel_prefix, tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["map", str(intel_prefix), "--out", str(out), "--resolution", "0.1", "--quiet"]
    assert main(argv) == 0
    grid = load_map(out / "map.yaml")
    assert grid.resolution == pytest.approx(0.1)
    times, poses = read_tum(out / "trajectory.tum")
    log = read_carmen(intel_prefix)
    np.testing.assert_allclose(times, log.scan_times, atol=1e-6, rtol=0)
    stats = json.loads((out / "stats.json").read_text())
    assert stats["realtime_factor"] == pytest.approx(log.duration / stats["wall_s"])
    assert stats["config"]["resolution"] == 0.1
    assert "real-time factor" in capsys.readouterr().err
    assert main(argv) == 1
    assert "would overwrite" in capsys.readouterr().err
    with pytest.raises(InputError, match="use --force"):
        from tagloc.experiments.mapping import map_log

        map_log(intel_prefix, out)


def test_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="unknown SLAM preset 'nope'"):
        slam_config("nope")
    bad = tmp_path / "bad.yaml"
    bad.write_text("max_rnage: 10\n")
    with pytest.raises(ConfigError, match="unknown parameter"):
        slam_config("default", bad)
    with pytest.raises(ConfigError, match="min_score"):
        slam_config("default", None, {"min_score": 1.5})


def test_unsupported_log(tmp_path):
    from tagloc.experiments.mapping import map_log

    path = tmp_path / "scan.txt"
    path.write_text("x")
    with pytest.raises(FormatError, match="unsupported log format"):
        map_log(path, tmp_path / "out")


def test_loop_threshold_follows_a_weak_submaps_own_score():
    """A submap whose own scans score a median m needs min(min_score, min_score_ratio · m) for a loop."""
    from tagloc.slam.config import SlamConfig
    from tagloc.slam.mapper import loop_min_score

    cfg = SlamConfig(min_score=0.55, min_score_ratio=0.8)
    assert loop_min_score([0.78, 0.80, 0.83], cfg) == 0.55  # a strong submap (Intel): the absolute threshold
    assert loop_min_score([0.40, 0.44, 0.60], cfg) == pytest.approx(0.8 * 0.44)  # a weak one (hospital)
    assert loop_min_score([], cfg) == 0.55


def test_drift_distance_is_the_travel_through_the_graph_with_kept_closures_as_shortcuts():
    """Drift to a submap builds up along the travel, unless a kept loop closure ties the two ends nearer."""
    from types import SimpleNamespace

    from tagloc.slam.config import SlamConfig
    from tagloc.slam.mapper import _Graph

    graph = _Graph(SlamConfig())
    # ten submaps of 10 nodes each, 1 m per node, consecutive submaps sharing no nodes
    graph.travel = [float(k) for k in range(100)]
    graph.submaps = [SimpleNamespace(nodes=list(range(10 * s, 10 * s + 10))) for s in range(10)]
    graph.node_submaps = [[k // 10] for k in range(100)]
    node = 95
    np.testing.assert_allclose(graph.drift_distances(node), [95 - 10 * s for s in range(10)])
    # a kept closure from a node of submap 8 into submap 1: back to submap 8's first node (15 m), then
    # the shortcut; submaps 0 and 2 are one submap (10 m) beyond submap 1
    graph.shortcuts = [(1, 8)]
    d = graph.drift_distances(node)
    assert d[1] == pytest.approx(15)
    assert d[0] == pytest.approx(25)
    assert d[2] == pytest.approx(25)  # through the shortcut, not back along the travel (75 m)
    assert d[9] == pytest.approx(5)
    # the windows grow with that distance, up to their limits
    lin, ang = graph.windows(1e4)
    assert lin == graph.cfg.max_loop_linear_search_window and ang == graph.cfg.max_loop_angular_search_window
    assert graph.windows(0.0) == (graph.cfg.loop_linear_search_window, graph.cfg.loop_angular_search_window)


def _return_graph(cfg, error):
    """A graph whose newest node comes back into an old submap of the synthetic room.

    Submap 0 holds ten scans taken across the room, turning on the spot (nodes 0–9); node 200, 200 m of
    travel later, is at a pose that the graph estimates ``error`` (dx, dy, dyaw) off. A kept loop closure at node
    140 (60 m back) ties its submap to submap 0, so the drift distance to submap 0 is 60 m.
    """
    from types import SimpleNamespace

    from tagloc.slam.mapper import _Graph, _Submap, scan_points
    from tests.slam.synthetic import ranges_at

    angles = np.radians(np.arange(-90.0, 90.5, 1.0))
    shift = np.array([0.012, 0.031, 0.0])  # keeps the room's walls off the cell boundaries of the map frame
    graph = _Graph(cfg)
    sm = _Submap(np.array([5.0, 3.0, 0.0]), cfg, reach=12.0)
    for k, x in enumerate(np.linspace(0.8, 5.0, 10)):
        pose = np.array([x, 1.2 + 0.3 * (k % 3), k * np.pi / 2])
        hits, misses = scan_points(ranges_at(pose, angles), angles, np.ones(len(angles), bool), cfg)
        c, s = np.cos(pose[2]), np.sin(pose[2])
        rot = np.array([[c, -s], [s, c]])
        at = pose[:2] + shift[:2]
        sm.grid.insert(at, hits @ rot.T + at, misses @ rot.T + at)
        sm.nodes.append(k)
    sm.grid.crop()
    sm.grid.freeze()
    sm.finished = True
    sm.center_in_submap = np.array([5.0 - sm.grid.origin[0], 3.0 - sm.grid.origin[1], 0.0])
    # submaps of 10 nodes (1 m each), not searched; the closure at node 140 ties submap 14 to submap 0
    graph.submaps = [sm] + [SimpleNamespace(nodes=list(range(10 * j, 10 * j + 10)), finished=False)
                            for j in range(1, 21)]
    graph.submap_global = [sm.pose_local] + [np.zeros(3)] * 20
    graph.travel = [float(k) for k in range(201)]
    graph.node_submaps = [[k // 10] for k in range(201)]
    graph.shortcuts = [(0, 14)]
    graph.kept_node = 140
    truth = np.array([6.0, 3.5, np.pi - 0.1])
    hits, _ = scan_points(ranges_at(truth, angles), angles, np.ones(len(angles), bool), cfg)
    graph.node_global = [np.zeros(3)] * 200 + [truth + shift + np.asarray(error)]
    return graph, hits, truth + shift


def test_a_return_after_a_closure_is_found_within_the_heading_it_carried():
    """A closure's heading error carried over 60 m puts the return 4.7 m off: the drift window (3 m) misses it.

    With ``loop_window_heading`` 5° (and the heading's drift of 0.1°/m on top) the window and the odometry
    check allow 8.4 m, and the match lands on the true pose.
    """
    from tagloc.geometry import relative
    from tagloc.slam.config import SlamConfig

    error = (4.5, -1.5, np.radians(4.0))  # 4.7 m and 4°: about 60 m at 4.5° of heading error
    for heading, found in ((0.0, False), (np.radians(5.0), True)):
        cfg = SlamConfig(loop_window_heading=heading)
        graph, hits, truth = _return_graph(cfg, error)
        graph.search_loops(200, hits)
        if not found:
            # ±3 m around the estimate (0.03 m per metre of drift distance is 1.8 m) holds no pose near the
            # truth: the best match there is an alias, more than 1 m off (left to the group check)
            for c in graph.pending:
                delta = relative(truth, graph.implied(c))
                assert np.hypot(delta[0], delta[1]) > 1.0
            continue
        # the window is 60 m · tan 5° + 0.1°/m · (60 m)² / 2 = 8.4 m, the odometry check allows as much
        assert graph.windows(60.0, 60.0)[0] == pytest.approx(60 * np.tan(np.radians(5.0)) + np.radians(0.1) * 1800)
        assert len(graph.pending) == 1
        implied = graph.implied(graph.pending[0])
        delta = relative(truth, implied)
        assert np.hypot(delta[0], delta[1]) < 0.05 and abs(delta[2]) < np.radians(0.5)
