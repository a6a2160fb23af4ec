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


@pytest.fixture(scope="module")
def intel_prefix(tmp_path_factory):
    """The first lines of the Intel log (1,200 scans, about 4 minutes), as a .clf file."""
    src = shared_path("datasets", "intel-lab", "intel.clf.bz2")
    path = tmp_path_factory.mktemp("intel") / "intel_prefix.clf"
    with bz2.open(src, "rt") as fh:
        lines, scans = [], 0
        for line in fh:
            if scans == N_PREFIX:
                break
            lines.append(line)
            scans += line.startswith("FLASER")
    path.write_text("".join(lines))
    return path


def test_intel_prefix_maps_with_bounded_error(intel_prefix):
    log = read_carmen(intel_prefix)
    assert len(log) == N_PREFIX
    rel = read_relations(shared_path("datasets", "intel-lab", "intel.relations"))
    res = run_slam(log.scan_times, log.ranges, log.angles, log.valid, log.odom_poses, log.laser_in_base,
                   slam_config("default"))
    err = relation_errors(res.times, res.poses, rel)
    odom = relation_errors(log.scan_times, log.odom_poses, rel)
    assert err.relations_used == odom.relations_used > 100
    assert err.relations_unmatched == len(rel) - err.relations_used
    assert err.trans_abs_mean_m < 0.03
    assert err.rot_abs_mean_deg < 0.5 < odom.rot_abs_mean_deg
    assert res.grid.occupied.sum() > 2000
    assert res.stats["nodes"] < N_PREFIX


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
