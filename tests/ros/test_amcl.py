"""``tagloc ros amcl`` on a real rosmaster: amcl's interface, and a closed loop with the simulator."""

import json
import math
import struct
import threading

import numpy as np
import pytest

from tagloc.sim.simulation import start_pose
from tagloc.sim.world import export_map, load_world
from tests.ros.conftest import wait_for


@pytest.fixture(scope="module")
def cedri_map(tmp_path_factory):
    return export_map("cedri", tmp_path_factory.mktemp("cedri_map"))


@pytest.fixture
def sim_time(rospy_node):
    """``/use_sim_time`` true for the nodes of one test, removed afterwards."""
    rospy_node.set_param("/use_sim_time", True)
    yield
    rospy_node.delete_param("/use_sim_time")


def route_start(route: str, waypoints: int):
    world = load_world("cedri")
    return start_pose(world, world.waypoints.route(route)[:waypoints])


class Recorder:
    """Keeps every message of some topics (thread-safe), with the callback's arrival order.

    A topic of type None is kept as its messages' header stamps [s] only, read from the raw bytes
    (``rospy.AnyMsg``), so that big messages (particle clouds) cost this process no decoding.
    The queues are deep: a loaded test process must not lose ground truth.
    """

    def __init__(self, rospy, topics: dict):
        self.lock = threading.Lock()
        self.msgs = {name: [] for name in topics}
        self.subs = [rospy.Subscriber(name, kind or rospy.AnyMsg, self._cb if kind else self._stamp,
                                      callback_args=name, queue_size=1000)
                     for name, kind in topics.items()]

    def _cb(self, msg, name):
        with self.lock:
            self.msgs[name].append(msg)

    def _stamp(self, msg, name):
        _seq, secs, nsecs = struct.unpack_from("<3I", msg._buff)  # std_msgs/Header first
        with self.lock:
            self.msgs[name].append(secs + 1e-9 * nsecs)

    def get(self, name):
        with self.lock:
            return list(self.msgs[name])

    def close(self):
        for s in self.subs:
            s.unregister()


def amcl_args(start, *extra, config="cedri_tracking"):
    x, y, a = start
    return ("amcl", f"_config:={config}", f"_initial_pose_x:={x}", f"_initial_pose_y:={y}",
            f"_initial_pose_a:={a}", "_initial_cov_xx:=0.0025", "_initial_cov_yy:=0.0025",
            "_initial_cov_aa:=0.0027", *extra)


def errors_against_truth(poses, truths, max_gap: float = 0.1):
    """Position error [m] of each amcl_pose against the ground truth at its stamp (interpolated).

    Poses whose bracketing truth samples (50 Hz) are more than ``max_gap`` [s] apart are left out:
    interpolating across a gap would count the path's curvature as error.
    """
    t_gt = np.array([m.header.stamp.to_sec() for m in truths])
    xy_gt = np.array([[m.pose.pose.position.x, m.pose.pose.position.y] for m in truths])
    out = []
    for m in poses:
        t = m.header.stamp.to_sec()
        if t < t_gt[0] or t > t_gt[-1]:
            continue
        k = int(np.searchsorted(t_gt, t))
        if t_gt[k] - t_gt[max(k - 1, 0)] > max_gap:
            continue
        gx, gy = np.interp(t, t_gt, xy_gt[:, 0]), np.interp(t, t_gt, xy_gt[:, 1])
        out.append(math.hypot(m.pose.pose.position.x - gx, m.pose.pose.position.y - gy))
    return np.array(out)


@pytest.mark.parametrize("scenario", ["S1", "S2"])
def test_closed_loop_route_1_within_experiment_error(nodes, rospy_node, cedri_map, sim_time, tmp_path, scenario):
    """sim + map_server + amcl (+ markers) + route drive route 1 closed loop (steering from amcl's tf)."""
    rospy = rospy_node
    import yaml
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Bool, String

    from tagloc.experiments.runner import RunSpec, localizer_config, run_one
    from tagloc.experiments.scenarios import parse_scenarios
    from tagloc.ros.msgs import message_class
    from tagloc.sim.camera import CeilingCameraConfig

    scn = parse_scenarios(scenario)[0]
    markers = scn.uses_markers
    config = tmp_path / "localizer.yaml"
    config.write_text(yaml.safe_dump(localizer_config(scn, CeilingCameraConfig().dictionary).to_mapping()))
    start = route_start("1", 6)
    rec = Recorder(rospy, {"/amcl_pose": PoseWithCovarianceStamped, "/base_pose_ground_truth": Odometry,
                           "/robot_cedri/goal_reached": Bool, "/amcl/status": String, "/particlecloud": None,
                           "/diagnostics": message_class("diagnostic_msgs/DiagnosticArray")})
    nodes.start("map_server", str(cedri_map))
    # With markers, ROS's default (every update's cloud); without, ~gui_publish_rate caps the clouds at 2 Hz.
    extra = ["_marker_db:=cedri", "_trigger:=request", "image:=camera/image_raw",
             "camera_info:=camera/camera_info"] if markers else ["_gui_publish_rate:=2.0"]
    nodes.start(*amcl_args(start, *extra, config=config))
    # Seed 1: the world noise of `tagloc experiment`'s seed 0 on route 1 (seed * 1000 + route).
    nodes.start("sim", f"_camera:={str(markers).lower()}", "_route:=1", "_drive:=cmd_vel", "_seed:=1")
    route = nodes.start("route", "_route:=1", "navigation_request:=/amcl/navigation_request",
                        f"_request_at_waypoints:={str(markers).lower()}")
    wait_for(lambda: any(m.data for m in rec.get("/robot_cedri/goal_reached")), 150, "the end of route 1", route,
             nodes)
    rec.close()
    poses, truths = rec.get("/amcl_pose"), rec.get("/base_pose_ground_truth")
    err = errors_against_truth(poses, truths)
    status = json.loads(rec.get("/amcl/status")[-1].data)
    record, _ = run_one(RunSpec(scn, 1, 0, steer_from="estimate"))
    print(f"closed loop {scenario} route 1 on ROS: {len(err)} amcl_pose, mean error {err.mean():.3f} m, "
          f"max {err.max():.3f} m; tagloc experiment: mean {record['err_mean_m']:.3f} m, max "
          f"{record['err_max_m']:.3f} m; status {status}")
    assert len(err) >= 0.9 * len(poses) >= 50  # ground truth for nearly every estimate
    assert err.mean() <= 1.5 * record["err_mean_m"]
    assert err.max() < 0.2  # the worst instant is one sample, too noisy for a ratio: an absolute bound
    if markers:
        assert status["navigation_requests"] >= 5 and status["fixes"].get("applied", 0) >= 1
    clouds = rec.get("/particlecloud")
    if markers:  # gui_publish_rate -1 (ROS's default): a cloud with every estimate (the recorder may
        # stop between the two messages of the last update, so one may be missing)
        assert abs(len(clouds) - len(poses)) <= 1
    else:  # at most 2 Hz (stamps are the scans', up to a scan's latency from the publish instant)
        span = poses[-1].header.stamp.to_sec() - poses[0].header.stamp.to_sec()
        assert np.diff(clouds).min() >= 0.5 - 0.1 and len(clouds) <= 2.0 * span + 2
        assert len(poses) > 1.5 * len(clouds)
    # amcl's diagnostics: tracking, the standard deviations are below the default warn levels.
    diag = rec.get("/diagnostics")[-1].status[0]
    values = {kv.key: float(kv.value) for kv in diag.values}
    assert diag.name == "amcl: Standard deviation" and diag.level == diag.OK and diag.message == "OK"
    assert values["std_warn_level_x"] == 0.2 and values["std_warn_level_yaw"] == 0.1
    assert 0 < values["std_x"] < 0.2 and 0 < values["std_yaw"] < 0.1


def test_amcl_interface_services_params_and_bad_input(nodes, rospy_node, cedri_map, sim_time):
    rospy = rospy_node
    from geometry_msgs.msg import PoseArray, PoseWithCovarianceStamped
    from nav_msgs.msg import OccupancyGrid
    from nav_msgs.srv import GetMap, SetMap
    from sensor_msgs.msg import LaserScan
    from std_msgs.msg import String
    from std_srvs.srv import Empty
    from tf2_msgs.msg import TFMessage

    from tagloc.ros import convert
    from tagloc.ros.msgs import message_class

    start = route_start("1", 6)
    rec = Recorder(rospy, {"/amcl_pose": PoseWithCovarianceStamped, "/particlecloud": PoseArray,
                           "/amcl/status": String, "/tf": TFMessage, "/scan": LaserScan,
                           "/diagnostics": message_class("diagnostic_msgs/DiagnosticArray")})
    nodes.start("map_server", str(cedri_map))
    # The robot stands still at the route's start; amcl reads its map from the latched topic.
    nodes.start("sim", "_camera:=false", "_start_delay:=1000")
    amcl = nodes.start(*amcl_args(start, "_min_particles:=100", "_max_particles:=300", "_use_map_topic:=true",
                                  "_save_pose_rate:=2.0", "_std_warn_level_yaw:=1e-6"))
    wait_for(lambda: rec.get("/particlecloud"), 60, "the first particlecloud", amcl, nodes)
    assert len(rec.get("/particlecloud")[0].poses) == 300  # ~max_particles took effect (pf_init draws max)
    topics = dict(rospy.get_published_topics())
    assert topics["/amcl_pose"] == "geometry_msgs/PoseWithCovarianceStamped"
    assert topics["/particlecloud"] == "geometry_msgs/PoseArray"
    state = rospy.get_master().getSystemState()[2]
    subscribed = {topic for topic, who in state[1] if "/amcl" in who}
    assert {"/scan", "/initialpose", "/map", "/tf", "/tf_static"} <= subscribed
    services = {name for name, who in state[2] if "/amcl" in who}
    assert {"/global_localization", "/request_nomotion_update", "/set_map"} <= services

    def map_to_odom():
        for m in reversed(rec.get("/tf")):
            for t in m.transforms:
                if t.header.frame_id == "map" and t.child_frame_id == "odom":
                    return t
        return None

    tf = wait_for(map_to_odom, 20, "map->odom on /tf", amcl, nodes)
    pose = rec.get("/amcl_pose")[-1]
    assert pose.header.frame_id == "map"
    assert math.hypot(pose.pose.pose.position.x - start[0], pose.pose.pose.position.y - start[1]) < 0.2
    # amcl stamps map->odom at the scan's stamp + transform_tolerance (0.1 s); scans come at 40 Hz.
    scan_stamps = {round(m.header.stamp.to_sec() + 0.1, 6) for m in rec.get("/scan")}
    assert round(tf.header.stamp.to_sec(), 6) in scan_stamps

    # ~std_warn_level_yaw 1e-6: amcl's diagnostics warn; x and y keep their defaults (0.2 m) and pass.
    diag = wait_for(lambda: rec.get("/diagnostics"), 10, "/diagnostics", amcl, nodes)[-1].status[0]
    values = {kv.key: float(kv.value) for kv in diag.values}
    assert diag.name == "amcl: Standard deviation" and diag.level == diag.WARN and diag.message == "Too large"
    assert values["std_warn_level_yaw"] == 1e-6 and values["std_warn_level_x"] == 0.2
    assert values["std_yaw"] > 1e-6 and values["std_x"] < 0.2

    def updates():
        msgs = rec.get("/amcl/status")
        return json.loads(msgs[-1].data).get("laser_updates", 0) if msgs else 0

    # /initialpose moves the estimate (2 m along the hallway), and the next scan is weighed although the
    # robot stands still (ROS 1 amcl's pf_init_ = false; Nav2's force_update_after_initialpose).
    wait_for(lambda: updates() > 0, 10, "a status message", amcl, nodes)
    before = updates()
    target = (start[0] + 2.0, start[1], start[2])
    n_before = len(rec.get("/amcl_pose"))
    pub = rospy.Publisher("/initialpose", PoseWithCovarianceStamped, queue_size=1, latch=True)
    pub.publish(convert.pose_cov_to_msg(target, np.diag([0.01, 0.01, 0.005]), "map", rospy.Time(0)))
    wait_for(lambda: len(rec.get("/amcl_pose")) > n_before, 20, "amcl_pose after /initialpose", amcl, nodes)
    moved = rec.get("/amcl_pose")[-1].pose.pose.position
    pub.unregister()  # latched: later tests' amcl nodes must not receive it
    assert math.hypot(moved.x - target[0], moved.y - target[1]) < 0.3
    wait_for(lambda: updates() > before, 10, "the update after /initialpose", amcl, nodes)

    # request_nomotion_update: the robot stands still, yet the next scan updates the filter.
    before = updates()
    rospy.ServiceProxy("/request_nomotion_update", Empty)()
    wait_for(lambda: updates() > before, 10, "a no-motion update", amcl, nodes)

    # global_localization spreads the particles over the map's free space.
    n_clouds = len(rec.get("/particlecloud"))
    rospy.ServiceProxy("/global_localization", Empty)()
    rospy.ServiceProxy("/request_nomotion_update", Empty)()
    wait_for(lambda: len(rec.get("/particlecloud")) > n_clouds, 20, "a particlecloud after global_localization",
             amcl, nodes)
    xs = np.array([p.position.x for p in rec.get("/particlecloud")[n_clouds].poses])
    assert xs.std() > 2.0

    # set_map with an initial pose answers and re-seeds the particles there.
    grid_msg = rospy.ServiceProxy("/static_map", GetMap)().map
    init = convert.pose_cov_to_msg(start, np.diag([0.0025, 0.0025, 0.0027]), "map", rospy.Time(0))
    assert rospy.ServiceProxy("/set_map", SetMap)(grid_msg, init).success

    # Bad input is counted and the node goes on: a scan of the wrong size, a map of another resolution.
    bad = rospy.Publisher("/scan", LaserScan, queue_size=1)
    wait_for(lambda: bad.get_num_connections() > 0, 10, "amcl to subscribe our scan publisher", amcl, nodes)
    for _ in range(10):
        stamp = rec.get("/scan")[-1].header.stamp  # simulated time, as amcl's tf buffer has it
        bad.publish(convert.scan_msg(np.ones(10), -1.0, 0.2, 0.06, 10.0, "laser", stamp))
        rospy.sleep(0.05)
    for _ in range(10):  # all-NaN ranges, stamped 1 s in the past
        last = rec.get("/scan")[-1]
        bad.publish(convert.scan_msg(np.full(len(last.ranges), np.nan), last.angle_min, last.angle_increment,
                                     last.range_min, last.range_max, "laser", last.header.stamp - rospy.Duration(1.0)))
        rospy.sleep(0.05)
    coarse = OccupancyGrid(header=grid_msg.header, info=grid_msg.info, data=grid_msg.data)
    coarse.info.resolution = 0.1
    map_pub = rospy.Publisher("/map", OccupancyGrid, queue_size=1)
    wait_for(lambda: map_pub.get_num_connections() > 0, 10, "amcl to subscribe our map publisher", amcl, nodes)
    map_pub.publish(coarse)

    def drops():
        msgs = rec.get("/amcl/status")
        return json.loads(msgs[-1].data)["drops"] if msgs else {}

    def localizer_drops():
        msgs = rec.get("/amcl/status")
        return json.loads(msgs[-1].data).get("localizer_drops", {}) if msgs else {}

    wait_for(lambda: drops().get("scan", 0) >= 1 and drops().get("map_resolution", 0) == 1
             and localizer_drops().get("scan_backwards", 0) >= 1, 10, "the bad scans and map counted", amcl, nodes)
    assert amcl.poll() is None
    # The pose is saved to ~initial_pose_* for a restart.
    wait_for(lambda: abs(rospy.get_param("/amcl/initial_pose_x", 1e9) - start[0]) < 0.3, 5, "the saved pose",
             amcl, nodes)
    rec.close()


def test_faults_restart_amcl_mid_route_and_sensor_silences(nodes, rospy_node, cedri_map, sim_time):
    """With markers: camera silent 20 s, LiDAR silent 2 s, a 1 s tf gap, and amcl killed and restarted mid-route.

    The restarted node needs camera_info (markers on) and waits for the camera to come back; it then
    resumes from the saved map->odom and the robot still reaches the goal.
    """
    rospy = rospy_node
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Bool, String

    start = route_start("1", 6)
    rec = Recorder(rospy, {"/amcl_pose": PoseWithCovarianceStamped, "/base_pose_ground_truth": Odometry,
                           "/robot_cedri/goal_reached": Bool, "/amcl/status": String})
    markers = ("_marker_db:=cedri", "_trigger:=request", "image:=camera/image_raw", "camera_info:=camera/camera_info",
               "_save_pose_rate:=2.0")
    nodes.start("map_server", str(cedri_map))
    amcl = nodes.start(*amcl_args(start, *markers))

    def subscribed(topic):
        return any(t == topic and "/amcl" in who for t, who in rospy.get_master().getSystemState()[2][1])

    # The camera falls silent at t = 3 s: amcl must be listening to camera_info before the simulator starts.
    wait_for(lambda: subscribed("/camera/camera_info"), 60, "amcl to subscribe camera_info", amcl, nodes)
    nodes.start("sim", "_route:=1", "_drive:=cmd_vel", "_seed:=1", "_faults:=camera@3+20,scan@5+2,tf@8+1")
    route = nodes.start("route", "_route:=1", "navigation_request:=/amcl/navigation_request")

    def sim_now():
        truths = rec.get("/base_pose_ground_truth")
        return truths[-1].header.stamp.to_sec() if truths else 0.0

    wait_for(lambda: sim_now() > 10.0, 60, "t = 10 s", route, nodes)
    first = json.loads(rec.get("/amcl/status")[-1].data)
    t_kill = sim_now()
    nodes.stop(amcl)
    saved = rospy.get_param("/amcl/saved_odom_in_map")
    # Saved at 2 Hz, stamped with the last weighed scan (one per 0.1 m of travel).
    assert len(saved) == 4 and t_kill - 3.0 <= saved[3] <= sim_now()
    n_before = len(rec.get("/amcl_pose"))
    # Restarted with the launch file's initial pose (route start); it resumes from the saved map->odom.
    amcl = nodes.start(*amcl_args(start, *markers))
    wait_for(lambda: any(m.data for m in rec.get("/robot_cedri/goal_reached")), 150, "the goal after the restart",
             route, nodes)
    rec.close()
    before = errors_against_truth(rec.get("/amcl_pose")[:n_before], rec.get("/base_pose_ground_truth"))
    after = errors_against_truth(rec.get("/amcl_pose")[n_before:], rec.get("/base_pose_ground_truth"))
    status = json.loads(rec.get("/amcl/status")[-1].data)
    print(f"faults: before the restart at t={t_kill:.1f} s: {len(before)} poses, mean {before.mean():.3f} m, max "
          f"{before.max():.3f} m, status {first}; after: {len(after)} poses, mean {after.mean():.3f} m, max "
          f"{after.max():.3f} m; status {status}")
    assert "resumed from the saved map->odom" in nodes.log(amcl)
    assert before.max() < 0.3 and first["drops"].get("tf", 0) >= 1  # LiDAR silence and tf gap survived
    assert first["frames"] <= 31  # the camera was silent from t = 3 s (10 Hz)
    assert status["drops"].get("no_camera_info", 0) > 0  # the restarted node waited for the camera
    assert status["fixes"].get("applied", 0) >= 1  # and used the markers once it was back
    assert len(after) >= 20 and after.mean() < 0.1 and after.max() < 0.3


def test_run_from_bag_replays_tf_and_scans_with_bag_scan_period(nodes, rospy_node, cedri_map, tmp_path):
    """amcl's --run-from-bag: the bag's tf and scans drive the filter, republished, ~bag_scan_period apart."""
    rospy = rospy_node
    import rosbag

    from tagloc.experiments.recordings import write_run_bag
    from tagloc.sim.log import load_run, simulate
    from tagloc.sim.simulation import SimConfig

    simulate(tmp_path / "run", route="0:3", sim_config=SimConfig(max_duration=4.0))
    bag = tmp_path / "run.bag"
    counts = write_run_bag(load_run(tmp_path / "run"), bag)
    with rosbag.Bag(str(bag)) as b:  # the run's ground truth, read back
        last = [m for _, m, _ in b.read_messages(topics=["/base_pose_ground_truth"])][-1].pose.pose.position
    assert counts["/scan"] > 120
    rec = Recorder(rospy, {"/scan": None})
    nodes.start("map_server", str(cedri_map))
    period = 0.02
    amcl = nodes.start(*amcl_args(route_start("0:3", 3), "--run-from-bag", str(bag), f"_bag_scan_period:={period}",
                                  "_save_pose_rate:=-1.0"))
    assert amcl.wait(120) == 0, nodes.log(amcl)
    log = nodes.log(amcl)
    took = float(log.split("Bag complete, took ")[1].split(" seconds")[0])
    final = [float(v) for v in log.split("Final location ")[1].split(" with")[0].split(", ")]
    rec.close()
    assert took >= counts["/scan"] * period  # the node slept bag_scan_period after each scan
    assert len(rec.get("/scan")) == counts["/scan"]  # and republished every one
    assert math.hypot(final[0] - last.x, final[1] - last.y) < 0.1
    assert abs(rospy.get_param("/amcl/initial_pose_x") - final[0]) <= 5e-4  # saved at the end (log: 3 decimals)


def test_camera_tilt_diagnostics(rospy_node):
    """The online tilt estimate in /diagnostics: WARN when it departs from the configured extrinsic."""
    from tagloc.ros.amcl import AmclNode
    from tagloc.ros.msgs import message_class

    kv = message_class("diagnostic_msgs/KeyValue")
    tilt = {"roll": 0.0015, "pitch": 0.0176, "std_roll": 0.0004, "std_pitch": 0.0004, "configured_roll": 0.0,
            "configured_pitch": 0.0, "segments": 7, "fixes": 223, "flagged": True, "applied": None}
    status = AmclNode._tilt_status(tilt, kv)
    values = {v.key: v.value for v in status.values}
    assert status.name.endswith(": Camera tilt") and status.level == status.WARN
    assert status.message == "Departs from the configured extrinsic"
    assert float(values["pitch_deg"]) == pytest.approx(math.degrees(0.0176), abs=1e-4) and values["segments"] == "7"
    status = AmclNode._tilt_status({**tilt, "flagged": False, "roll": None, "pitch": None, "std_roll": None,
                                    "std_pitch": None}, kv)
    assert status.level == status.OK and status.message == "No estimate yet"
