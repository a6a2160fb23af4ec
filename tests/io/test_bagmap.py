"""``tagloc map`` on a recording: the synthetic room bag of test_replay, mapped by graph SLAM."""

import json

import numpy as np

from tagloc.cli import main
from tagloc.geometry import compose, relative
from tagloc.io.bagmap import map_recording
from tagloc.io.tum import read_tum
from tagloc.maps import load_map
from tagloc.slam.config import SlamConfig
from tests.io.test_replay import _room, _write_bag


def test_map_a_bag(tmp_path, capsys):
    t, truth, scans = _write_bag(tmp_path / "room.bag", _room(), duration=12.0)
    _, stats = map_recording(tmp_path / "room.bag", tmp_path / "map", SlamConfig())
    assert stats["scans"] == len(scans) == 121 and stats["reader"]["odom_jumps"] == 0
    times, poses = read_tum(tmp_path / "map" / "trajectory.tum")
    np.testing.assert_allclose(times, sorted(scans), atol=1e-6)
    # SLAM starts at the identity; compared with the truth moved there, it beats the drifting odometry
    truth_at_scans = truth[::2]
    truth_local = compose(poses[0], relative(truth_at_scans[0], truth_at_scans))
    odom = np.array([o for _, o in scans.values()])
    slam_err = np.hypot(*(poses[:, :2] - truth_local[:, :2]).T)
    odom_err = np.hypot(*(compose(poses[0], relative(odom[0], odom))[:, :2] - truth_local[:, :2]).T)
    assert slam_err.mean() < 0.5 * odom_err.mean() and slam_err.max() < 0.1
    grid = load_map(tmp_path / "map" / "map.yaml")
    assert grid.resolution == SlamConfig().resolution and (grid.data == 100).sum() > 200

    argv = ["map", str(tmp_path / "room.bag"), "--out", str(tmp_path / "cli"), "--quiet"]
    assert main(argv) == 0
    cli = json.loads((tmp_path / "cli" / "stats.json").read_text())
    assert cli["scans"] == 121 and cli["reader"]["messages"]["scan"] == 121
    # the same library call (SLAM repeats to a fraction of a millimetre, not bit for bit)
    np.testing.assert_allclose(read_tum(tmp_path / "cli" / "trajectory.tum")[1], poses, atol=2e-3)
    assert main([*argv, "--force", "--scan-topic", "/nope"]) == 1
    assert "no topic '/nope' for scan" in capsys.readouterr().err
