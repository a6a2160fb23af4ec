"""``tagloc ros markers``: aruco_detect's interface, poses checked against the simulator's truth."""

import itertools
import json
import math

import cv2
import numpy as np

from tagloc.geometry import invert
from tagloc.sim.camera import CeilingCamera, CeilingCameraConfig
from tagloc.sim.world import load_world
from tests.ros.conftest import wait_for


def test_markers_node_publishes_fiducial_transforms_and_robot_pose(nodes, rospy_node):
    rospy = rospy_node
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from sensor_msgs.msg import CameraInfo, CompressedImage

    from tagloc.ros import convert
    from tagloc.ros.msgs import message_class

    world = load_world("cedri")
    db = world.marker_database()
    marker = next(iter(db))
    cfg = CeilingCameraConfig(dictionary=marker.dictionary)
    cam = CeilingCamera(cfg, markers=db, ceiling_height=world.ceiling_height)
    base = np.array([marker.x + 0.2, marker.y - 0.1, 0.3])
    image = cam.render(base, np.random.default_rng(0))
    expected = invert(cam.camera_in_world(base)) @ marker.marker_in_map()

    Transforms = message_class("fiducial_msgs/FiducialTransformArray")
    Vertices = message_class("fiducial_msgs/FiducialArray")
    got = {}
    subs = [rospy.Subscriber("/fiducial_transforms", Transforms, lambda m: got.setdefault("tf", m)),
            rospy.Subscriber("/fiducial_vertices", Vertices, lambda m: got.setdefault("vx", m)),
            rospy.Subscriber("/aruco_detect/marker_pose", PoseWithCovarianceStamped,
                             lambda m: got.setdefault("pose", m))]
    # The camera-to-base tf the Algorithm 1 pose needs (what a robot's URDF would give).
    from tf2_ros import StaticTransformBroadcaster

    tf = StaticTransformBroadcaster()
    tf.sendTransform(convert.transform_msg("base_link", "camera_optical_frame", rospy.Time(0), cam.camera_in_base))
    number = int(getattr(cv2.aruco, marker.dictionary))
    # image_transport's rule: the remapped base name, then /compressed.
    proc = nodes.start("markers", "camera:=/raspicam_node/image", "camera_info:=/raspicam_node/camera_info",
                       "_image_transport:=compressed", f"_dictionary:={number}", f"_fiducial_len:={marker.size}",
                       "_marker_db:=cedri")
    info_pub = rospy.Publisher("/raspicam_node/camera_info", CameraInfo, queue_size=1, latch=True)
    img_pub = rospy.Publisher("/raspicam_node/image/compressed", CompressedImage, queue_size=1)
    wait_for(lambda: img_pub.get_num_connections() > 0, 30, "the node to subscribe /raspicam_node/image/compressed",
             proc, nodes)
    stamp = rospy.Time(12, 5)
    info_pub.publish(convert.camera_info_msg(cam.camera, "camera_optical_frame", stamp))
    ok, png = cv2.imencode(".png", image)
    msg = CompressedImage(format="png", data=png.tobytes())
    msg.header.stamp, msg.header.frame_id = stamp, "camera_optical_frame"

    def published():
        img_pub.publish(msg)
        return len(got) == 3

    wait_for(published, 30, "fiducial_transforms, fiducial_vertices and marker_pose", proc, nodes)
    for s in [*subs, info_pub, img_pub]:
        s.unregister()
    assert Transforms._md5sum == got["tf"]._md5sum
    found = {t.fiducial_id: t for t in got["tf"].transforms}
    assert marker.id in found and got["tf"].header.frame_id == "camera_optical_frame"
    assert got["tf"].header.stamp == stamp
    t = found[marker.id]
    m = convert.matrix_from_pose_msg(t.transform.translation, t.transform.rotation)
    assert np.linalg.norm(m[:3, 3] - expected[:3, 3]) < 0.01  # metres at ~2 m range
    angle = math.acos(np.clip((np.trace(m[:3, :3].T @ expected[:3, :3]) - 1) / 2, -1, 1))
    assert angle < math.radians(2.0)
    assert t.image_error < 1.0 and t.fiducial_area > 100
    vx = {f.fiducial_id: f for f in got["vx"].fiducials}[marker.id]
    corners = cam.expected_corners(base)[marker.id]
    assert np.abs(np.array([vx.x0, vx.y0, vx.x2, vx.y2]) - corners[[0, 2]].ravel()).max() < 1.0
    pose = got["pose"].pose.pose
    assert got["pose"].header.frame_id == "map"
    assert math.hypot(pose.position.x - base[0], pose.position.y - base[1]) < 0.02
    assert abs(convert.yaw_from_quaternion(pose.orientation) - base[2]) < math.radians(1.0)


def test_amcl_takes_detections_made_elsewhere(nodes, rospy_node, tmp_path):
    """aruco_detect-style FiducialTransformArray and ar_track_alvar AlvarMarkers correct amcl (images unused)."""
    rospy = rospy_node
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Image
    from std_msgs.msg import Bool, String

    from tagloc.localizer import LocalizerConfig, preset_path
    from tagloc.markers.camera import load_camera
    from tagloc.markers.database import load_marker_db
    from tagloc.markers.localize import MarkerLocalizer
    from tagloc.ros import convert
    from tagloc.ros.msgs import message_class
    from tagloc.sim.world import export_map
    from tests.ros.test_amcl import Recorder, amcl_args, errors_against_truth, route_start

    rospy.set_param("/use_sim_time", True)
    Transforms = message_class("fiducial_msgs/FiducialTransformArray")
    Alvar, AlvarMarkers = message_class("ar_track_alvar_msgs/AlvarMarker"), message_class(
        "ar_track_alvar_msgs/AlvarMarkers")
    fid_pub = rospy.Publisher("/fiducial_transforms", Transforms, queue_size=5)
    alvar_pub = rospy.Publisher("/ar_pose_marker", AlvarMarkers, queue_size=5)
    count = [0]
    relayed = {}  # stamp [s] -> [(marker id, marker_in_camera 4x4)]

    def relay(msg):  # alternate frames between the two detection formats
        count[0] += 1
        relayed[msg.header.stamp.to_sec()] = [
            (f.fiducial_id, convert.matrix_from_pose_msg(f.transform.translation, f.transform.rotation))
            for f in msg.transforms]
        if count[0] % 2:
            fid_pub.publish(msg)
            return
        out = AlvarMarkers(header=msg.header)
        for f in msg.transforms:
            m = Alvar(header=msg.header, id=f.fiducial_id, confidence=100)
            m.pose.header = msg.header
            m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z = (
                f.transform.translation.x, f.transform.translation.y, f.transform.translation.z)
            m.pose.pose.orientation = f.transform.rotation
            out.markers.append(m)
        alvar_pub.publish(out)

    relay_sub = rospy.Subscriber("/aruco/fiducial_transforms", Transforms, relay, queue_size=5)
    rec = Recorder(rospy, {"/amcl_pose": PoseWithCovarianceStamped, "/base_pose_ground_truth": Odometry,
                           "/robot_cedri/goal_reached": Bool, "/amcl/status": String,
                           "/amcl/marker_fix": PoseWithCovarianceStamped})
    try:
        nodes.start("map_server", str(export_map("cedri", tmp_path / "map")))
        nodes.start(*amcl_args(route_start("0:3", 3), "_marker_db:=cedri", "_trigger:=request",
                               "image:=/no_images", "camera_info:=camera/camera_info"))
        nodes.start("markers", "camera:=camera/image_raw", "camera_info:=camera/camera_info", "_dictionary:=20",
                    "_fiducial_len:=0.2", "fiducial_transforms:=/aruco/fiducial_transforms")
        nodes.start("sim", "_route:=0:3", "_drive:=cmd_vel", "_seed:=1")
        route = nodes.start("route", "_route:=0:3", "navigation_request:=/amcl/navigation_request")
        # A corrupt image (its data 10 bytes short) on amcl's image topic: warned, counted, and the node goes on.
        bad = rospy.Publisher("/no_images", Image, queue_size=1)
        corrupt = Image(height=480, width=640, encoding="mono8", step=640, data=bytes(640 * 480 - 10))
        wait_for(lambda: bad.get_num_connections() > 0, 30, "amcl to subscribe /no_images", route, nodes)
        bad.publish(corrupt)
        wait_for(lambda: any(m.data for m in rec.get("/robot_cedri/goal_reached")), 120, "the end of the route",
                 route, nodes)
        bad.unregister()
    finally:
        relay_sub.unregister()
        rec.close()
        rospy.delete_param("/use_sim_time")
    status = json.loads(rec.get("/amcl/status")[-1].data)
    err = errors_against_truth(rec.get("/amcl_pose"), rec.get("/base_pose_ground_truth"))
    print(f"external detections: {len(err)} poses, mean {err.mean():.3f} m, max {err.max():.3f} m; status {status}")
    assert status["detections_in"]["fiducial_transforms"] > 5 and status["detections_in"]["ar_pose_marker"] > 5
    assert status["drops"].get("image") == 1
    assert status["frames"] > 10 and status["fixes"].get("applied", 0) >= 1
    assert err.mean() < 0.1
    # ~marker_fix carries the fix's covariance: that of the marker solver the corrector took it from,
    # recomputed here from the relayed detections (same config, camera model and camera_in_base).
    sim_camera = CeilingCameraConfig()
    reference = MarkerLocalizer(LocalizerConfig.from_yaml(preset_path("cedri_tracking")).markers,
                                load_camera(sim_camera.camera), sim_camera.camera_in_base, load_marker_db("cedri"))
    fixes = rec.get("/amcl/marker_fix")
    checked = 0
    for fix in fixes:
        seen = relayed.get(fix.header.stamp.to_sec())
        if seen is None:
            continue
        accepted = [o for o in (reference.observe_pose(i, m) for i, m in seen) if o.accepted]
        cov = np.asarray(fix.pose.covariance).reshape(6, 6)
        assert not np.delete(np.delete(cov, [0, 1, 5], 0), [0, 1, 5], 1).any()  # ROS's layout: z, roll, pitch 0
        pose = convert.pose_from_msg(fix.pose.pose)
        # The markers the consistency screen kept: one of the subsets of those that passed the gates.
        candidates = [reference.combine(list(kept)) for r in range(1, len(accepted) + 1)
                      for kept in itertools.combinations(accepted, r)]
        assert any(np.allclose(cov[np.ix_([0, 1, 5], [0, 1, 5])], c.cov, rtol=1e-9, atol=1e-15)
                   and np.allclose(pose, c.base_in_map, atol=1e-6) for c in candidates)
        checked += 1
    assert checked >= 5 and checked >= 0.9 * len(fixes)
    assert min(np.asarray(f.pose.covariance)[0] for f in fixes) > 0
