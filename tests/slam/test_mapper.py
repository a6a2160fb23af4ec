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
