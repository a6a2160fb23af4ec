"""A bag written by Debian's real ``rosbag record`` of a ``tagloc ros sim`` run, replayed through ``tagloc localize``.

Its error against ground truth must equal that of the same run localized in-process (the simulator's
events fed straight to the Localizer) within 10 % (issue 11). The simulator is deterministic, so the
in-process run is the node's run: the test checks that too, on the ground truth in the bag.
"""

import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest

from tagloc.experiments.recordings import trajectory_errors
from tagloc.io.recordings import GroundTruth, Recording
from tagloc.io.tum import read_tum
from tagloc.sim.simulation import start_pose
from tagloc.sim.world import export_map, load_world
from tests.ros.conftest import wait_for

ROUTE, DURATION, START_DELAY = "1", 10.0, 1.0
TOPICS = ("/scan", "/odom", "/tf", "/tf_static", "/base_pose_ground_truth")
SEEDS = tuple(range(10))


def _subscribed(topic: str, node_prefix: str):
    import rosgraph

    _, subs, _ = rosgraph.Master("/tagloc_test_probe").getSystemState()
    return any(t == topic and any(n.startswith(node_prefix) for n in ns) for t, ns in subs)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, ros_master, rospy_node):
    """``rosbag record`` of a 10 s ``tagloc ros sim`` run (route 1, no camera) at twice real time."""
    import os

    from rosgraph_msgs.msg import Clock

    tmp = tmp_path_factory.mktemp("rosbag")
    env = dict(os.environ, ROS_LOG_DIR=str(tmp / "ros_log"))
    bag = tmp / "sim.bag"
    rec = subprocess.Popen(["rosbag", "record", "-O", str(bag), "__name:=tagloc_rosbag", *TOPICS], env=env,
                           stdout=(tmp / "rosbag.log").open("wb"), stderr=subprocess.STDOUT)
    sim = None
    try:
        wait_for(lambda: _subscribed("/scan", "/tagloc_rosbag"), 30, "rosbag record to subscribe", rec)
        clock = []
        sub = rospy_node.Subscriber("/clock", Clock, lambda m: clock.append(m.clock.to_sec()), queue_size=1)
        sim = subprocess.Popen([sys.executable, "-m", "tagloc", "ros", "sim", "__name:=rosbag_sim",
                                f"_route:={ROUTE}", "_camera:=false",
                                f"_max_duration:={DURATION}", f"_start_delay:={START_DELAY}", "_real_time_factor:=2.0"],
                               env=env, stdout=(tmp / "sim.log").open("wb"), stderr=subprocess.STDOUT)
        wait_for(lambda: clock and clock[-1] >= DURATION + 0.5, 90, "the simulated run to end", sim)
        sub.unregister()
    finally:
        if rospy_node.has_param("/rosbag_sim"):  # the node's private parameters would reach later sim nodes
            rospy_node.delete_param("/rosbag_sim")
        for proc in (sim, rec):
            if proc is not None and proc.poll() is None:
                proc.send_signal(2)  # rosbag closes the bag on SIGINT
                try:
                    proc.wait(20)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
    # The rosbag script passes SIGINT on to its `record` child and exits without waiting for it;
    # `record` then closes the bag and renames sim.bag.active to sim.bag.
    deadline = time.monotonic() + 30
    while not bag.is_file() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert bag.is_file(), (tmp / "rosbag.log").read_text()
    world = load_world("cedri")
    return tmp, bag, export_map(world, tmp / "map"), start_pose(world, world.waypoints.route(ROUTE))


def _simulated():
    """The events of the node's Simulation (the same parameters), and its ground truth (times, poses)."""
    from tagloc.ros.sim import SimNodeConfig, build_simulation
    from tagloc.sim.simulation import GroundTruth as SimTruth
    from tagloc.sim.simulation import Odometry, Scan

    sim = build_simulation(SimNodeConfig(route=ROUTE, camera=False, max_duration=DURATION, start_delay=START_DELAY))
    events = [ev for ev in sim.run() if isinstance(ev, (Odometry, Scan, SimTruth))]
    truth = [ev for ev in events if isinstance(ev, SimTruth)]
    return sim.lidar.config, events, np.array([e.stamp for e in truth]), np.array([e.base_in_map for e in truth])


def _in_process(lidar, events, gt, grid, start, seed):
    """The simulator's events fed straight to the Localizer that ``tagloc localize`` builds: the error mean [m]."""
    from tagloc.localizer import LaserSpec, Localizer, LocalizerConfig
    from tagloc.sim.simulation import Odometry, Scan

    cfg = LocalizerConfig()
    loc = Localizer(cfg, grid, LaserSpec(lidar.angles, lidar.range_min, lidar.range_max, tuple(lidar.laser_in_base)),
                    rng=np.random.default_rng(seed))
    times, poses, started = [], [], False
    a = cfg.amcl
    for ev in events:
        if isinstance(ev, Odometry):
            loc.on_odom(ev.stamp, ev.base_in_odom)
            if not started:
                loc.set_pose(start, np.diag([a.initial_cov_xx, a.initial_cov_yy, a.initial_cov_aa]), stamp=ev.stamp)
                started = True
        elif isinstance(ev, Scan) and started:
            loc.on_scan(ev.stamp, ev.ranges, base_in_odom=ev.base_in_odom)
            times.append(ev.stamp)
            poses.append(loc.base_in_map(ev.base_in_odom))
    return trajectory_errors(np.array(times), np.array(poses), *gt)["err_mean_m"]


def test_rosbag_record_replays_through_tagloc_localize(recorded):
    from tagloc.experiments.recordings import localize_recording
    from tagloc.maps import load_map

    tmp, bag, map_yaml, start = recorded
    with Recording(bag) as rec:
        assert set(TOPICS) <= set(rec.types)
        truth = [e for e in rec.events(["ground_truth"]) if isinstance(e, GroundTruth)]
        n_scans = rec.counts[rec.streams["scan"]]
    # the UST-10LX at 40 Hz; the node's queue (2 scans) drops some at twice real time on a loaded machine
    # (263 of 400 at load average 12; the error comparison below is what this test is for)
    assert n_scans >= 0.5 * 40 * DURATION
    x, y, yaw = start
    out = tmp / "localize"
    proc = subprocess.run([sys.executable, "-m", "tagloc", "localize", str(bag), "--map", str(map_yaml),
                           f"--initial-pose={x},{y},{math.degrees(yaw)}", "--seed", "0", "--quiet",
                           "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    stats = json.loads((out / "stats.json").read_text())
    # every localized scan inside the recorded ground truth's span is scored; `rosbag record` may catch a scan
    # after the node's last ground-truth message (or before its first), and those are not
    scan_t, _ = read_tum(out / "trajectory.tum")
    outside = int(((scan_t < truth[0].stamp - 1e-6) | (scan_t > truth[-1].stamp + 1e-6)).sum())
    assert outside <= 2 and scan_t.size == stats["scans"]
    assert stats["topics"]["ground_truth"] == "/base_pose_ground_truth"
    assert stats["err_scored"] == stats["scans"] - outside
    lidar, events, gt_t, gt_p = _simulated()
    # the bag holds the in-process run: the same ground truth at the same stamps
    stamps = np.array([e.stamp for e in truth])
    k = np.searchsorted(gt_t, stamps - 1e-6)
    assert np.abs(gt_t[k] - stamps).max() < 1e-6
    np.testing.assert_allclose(np.array([e.base_in_map for e in truth]), gt_p[k], atol=1e-6)
    # the filter's error varies by ~15 % from seed to seed: compare means over SEEDS (seed 0 through the CLI)
    grid = load_map(map_yaml)
    from_bag = [stats["err_mean_m"]] + [
        localize_recording(bag, grid, tmp / f"seed{seed}", initial_pose=start, seed=seed).stats["err_mean_m"]
        for seed in SEEDS[1:]]
    in_process = [_in_process(lidar, events, (gt_t, gt_p), grid, start, seed) for seed in SEEDS]
    print(f"error mean from the rosbag: {np.mean(from_bag):.4f} m {np.round(from_bag, 4)}, "
          f"in-process: {np.mean(in_process):.4f} m {np.round(in_process, 4)}")
    assert np.mean(from_bag) == pytest.approx(np.mean(in_process), rel=0.10)
    assert np.mean(from_bag) < 0.1
