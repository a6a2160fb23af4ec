"""``tagloc localize`` and ``tagloc map`` on a bag written here: a synthetic room, exact truth, drifting odometry."""

import json
import math

import numpy as np
import pytest

from tagloc.cli import main
from tagloc.errors import InputError
from tagloc.experiments.mapping import map_log
from tagloc.experiments.recordings import localize_recording, trajectory_errors
from tagloc.geometry import compose, relative, transform_from_se2
from tagloc.io.bagwriter import RecordingWriter
from tagloc.io.tum import read_tum
from tagloc.maps import OccupancyGrid, load_map, raycast, save_map
from tagloc.slam.config import SlamConfig

PARAMS = {"update_min_d": 0.05, "update_min_a": 0.05}
BEAMS = -0.75 * math.pi + (1.5 * math.pi / 180) * np.arange(181)
LASER = (0.1, 0.0, 0.0)


def _room():
    data = np.full((120, 160), 100, np.int8)
    data[2:118, 2:158] = 0
    data[20:40, 100:110] = 100
    data[80:90, 30:70] = 100
    data[60:64, 120:150] = 100
    return OccupancyGrid(data, 0.05, (-1.0, -0.5, 0.0))


def _truth(t):
    """A loop through the room, 0.3 m/s: base_link in map at times t (K,)."""
    a = 0.12 * t
    return np.column_stack([3.0 + 1.6 * np.cos(a), 2.2 + 0.9 * np.sin(a), a + math.pi / 2])


def _write_bag(path, grid, duration=20.0):
    """Scans at 10 Hz, odometry at 20 Hz with a scale and yaw drift, ground truth, tf_static."""
    t_odom = np.arange(0.0, duration + 1e-9, 0.05) + 100.0
    truth = _truth(t_odom - 100.0)
    steps = relative(truth[:-1], truth[1:])
    odom = [np.array([0.0, 0.0, 0.3])]
    for d in steps:  # drifting odometry: 8 % long, 5.7 deg/m extra turn
        odom.append(compose(odom[-1], d * [1.08, 1.08, 1.0] + [0.0, 0.0, 0.1 * np.hypot(*d[:2])]))
    odom = np.array(odom)
    scans = {}
    with RecordingWriter(path, "ros1") as w:
        w.tf(t_odom[0], [("base_link", "laser", transform_from_se2(LASER))], topic="/tf_static")
        for k, t in enumerate(t_odom):
            w.odom(t, odom[k])
            w.odom(t, truth[k], topic="/base_pose_ground_truth", frame_id="map")
            if k % 2 == 0:
                laser = compose(truth[k], LASER)
                r = raycast(grid, laser[0], laser[1], laser[2] + BEAMS, 8.0)
                r = np.where(np.isfinite(r), r, 9.0).astype(np.float32)
                w.scan(t, r, float(BEAMS[0]), float(BEAMS[1] - BEAMS[0]), 0.05, 8.0)
                scans[t] = (r, odom[k])
    return t_odom, truth, scans


def _config():
    from tagloc.localizer import LocalizerConfig

    return LocalizerConfig.from_mapping(PARAMS)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("replay")
    grid = _room()
    save_map(grid, tmp / "map.yaml")
    t, truth, scans = _write_bag(tmp / "room.bag", grid)
    return tmp, grid, t, truth, scans


def test_bag_replay_tracks_and_writes_everything(recording):
    tmp, grid, t, truth, scans = recording
    out = tmp / "out"
    res = localize_recording(tmp / "room.bag", grid, out, _config(), initial_pose=truth[0], seed=3)
    s = res.stats
    # every scan is localized; the drifting odometry alone would be off by decimetres
    assert s["scans"] == len(scans) == 201
    odom = np.array([o for _, o in scans.values()])
    dead_reckoning = compose(truth[0], relative(odom[0], odom))  # odometry started at the true pose
    drift = trajectory_errors(np.array(list(scans)), dead_reckoning, t, truth)
    assert drift["err_mean_m"] > 0.15
    assert s["err_mean_m"] < drift["err_mean_m"] / 2 and s["err_max_m"] < 0.2 and s["err_scored"] == 201
    assert s["laser_updates"] >= 40 and s["cpu_s"] > 0
    assert s["realtime_factor"] == pytest.approx(s["duration_s"] / s["wall_s"])
    assert s["topics"]["ground_truth"] == "/base_pose_ground_truth"
    on_disk = json.loads((out / "stats.json").read_text())
    assert on_disk["laser_updates"] == s["laser_updates"] and on_disk["err_p95_m"] == pytest.approx(s["err_p95_m"])
    times, poses = read_tum(out / "trajectory.tum")
    np.testing.assert_allclose(times, res.times, atol=1e-6)
    np.testing.assert_allclose(poses, res.poses, atol=1e-6)
    assert (out / "trajectory.png").stat().st_size > 10_000

    from mcap.reader import make_reader

    with open(out / "run.mcap", "rb") as fh:
        summary = make_reader(fh).get_summary()
    counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
    assert counts["/estimate"] == s["laser_updates"] == counts["/scan"] == counts["/tf"]
    assert counts["/map"] == 1 and counts["/ground_truth"] == len(t)


def test_bag_replay_matches_in_process_run(recording):
    """The bag path (rosbags, float32 ranges, quaternions) gives the error of the same events fed directly."""
    from tagloc.localizer import LaserSpec, Localizer

    tmp, grid, t, truth, scans = recording
    res = localize_recording(tmp / "room.bag", grid, tmp / "out2", _config(), initial_pose=truth[0], seed=3)
    cfg = _config()
    loc = Localizer(cfg, grid, LaserSpec(BEAMS, 0.05, 8.0, LASER), rng=np.random.default_rng(3))
    poses = []
    for k, (stamp, (r, odom)) in enumerate(scans.items()):
        loc.on_odom(stamp, odom)
        if k == 0:
            a = cfg.amcl
            loc.set_pose(truth[0], np.diag([a.initial_cov_xx, a.initial_cov_yy, a.initial_cov_aa]), stamp=stamp)
        loc.on_scan(stamp, r, base_in_odom=odom)
        poses.append(compose(loc.odom_in_map(), odom))
    direct = trajectory_errors(np.array(list(scans)), np.array(poses), t, truth)
    assert res.stats["err_mean_m"] == pytest.approx(direct["err_mean_m"], rel=0.10)
    assert res.stats["laser_updates"] == loc.status().laser_updates


def test_cli_localize_and_its_errors(recording, capsys):
    tmp, _, _, truth, _ = recording
    out = tmp / "cli"
    x, y, yaw = truth[0]
    (tmp / "loc.yaml").write_text(json.dumps(PARAMS))
    argv = ["localize", str(tmp / "room.bag"), "--map", str(tmp / "map.yaml"), "--out", str(out),
            "--config", str(tmp / "loc.yaml"),
            f"--initial-pose={x},{y},{math.degrees(yaw)}", "--quiet"]
    assert main(argv) == 0
    line = capsys.readouterr().err.splitlines()[0]
    stats = json.loads((out / "stats.json").read_text())
    assert line.startswith(f"{stats['scans']} scans, {stats['laser_updates']} laser updates, fixes: none;")
    assert stats["err_mean_m"] < 0.08 and stats["start"] == "tracking"
    assert main(argv) == 1  # outputs exist
    assert "would overwrite" in capsys.readouterr().err
    assert main([*argv, "--force", "--scan-topic", "/laser"]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "no topic '/laser' for scan; topics there: /base_pose_ground_truth" in err


def test_recording_without_scans_is_an_error(tmp_path):
    with RecordingWriter(tmp_path / "odom.bag", "ros1") as w:
        w.odom(1.0, [0, 0, 0])
    with pytest.raises(InputError, match="no .*LaserScan topic for scan; topics there: /odom"):
        localize_recording(tmp_path / "odom.bag", _room(), tmp_path / "out")


def test_map_a_bag(tmp_path, capsys):
    t, truth, scans = _write_bag(tmp_path / "room.bag", _room(), duration=12.0)
    _, stats = map_log(tmp_path / "room.bag", tmp_path / "map", SlamConfig())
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


def test_map_a_bag_whose_beam_geometry_varies(tmp_path):
    """Scans of 181 beams from -90 deg and of 180 from -89.75 deg (fr-clinic's kind) map, each with its own angles."""
    grid = _room()
    with RecordingWriter(tmp_path / "v.bag", "ros1") as w:
        w.tf(99.0, [("base_link", "laser", transform_from_se2(LASER))], topic="/tf_static")
        for k, t in enumerate(np.arange(100.0, 106.0, 0.5)):
            pose = _truth(np.array([t - 100.0]))[0]
            w.odom(t, pose)
            n, start = (181, -math.pi / 2) if k % 2 == 0 else (180, -math.pi / 2 + math.radians(0.25))
            laser = compose(pose, LASER)
            r = raycast(grid, laser[0], laser[1], laser[2] + start + math.radians(1.0) * np.arange(n), 8.0)
            w.scan(t, np.where(np.isfinite(r), r, 9.0).astype(np.float32), start, math.radians(1.0), 0.05, 8.0)
    _, stats = map_log(tmp_path / "v.bag", tmp_path / "map", SlamConfig())
    assert stats["scans"] == 12
    assert (load_map(tmp_path / "map" / "map.yaml").data == 100).sum() > 100
