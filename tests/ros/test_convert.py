"""Message conversions round-trip exactly, with ROS's layouts (covariance, map, quaternions)."""

import math

import cv2
import numpy as np
import pytest

from tagloc.errors import InputError
from tagloc.geometry import transform_from_xyzrpy
from tagloc.maps import OccupancyGrid
from tagloc.markers.camera import CameraModel
from tagloc.ros import convert as cv


def test_yaw_quaternion_round_trip_and_tf_convention():
    for yaw in np.linspace(-math.pi + 1e-9, math.pi - 1e-9, 17):
        q = cv.quaternion_from_yaw(yaw)
        assert math.isclose(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w, 1.0)
        assert cv.yaw_from_quaternion(q) == pytest.approx(yaw, abs=1e-12)
    # 90° about z is (0, 0, sin 45°, cos 45°), as tf::createQuaternionFromYaw(pi/2).
    q = cv.quaternion_from_yaw(math.pi / 2)
    assert (q.z, q.w) == pytest.approx((math.sqrt(0.5), math.sqrt(0.5)))


def test_matrix_quaternion_round_trip_matches_rpy():
    rng = np.random.default_rng(8380)
    for _ in range(50):
        xyzrpy = rng.uniform(-3, 3, 6) * [1, 1, 1, 1, 0.5, 1]
        m = transform_from_xyzrpy(*xyzrpy)
        msg = cv.transform_msg("a", "b", cv.stamp(1.5), m)
        q = msg.transform.rotation
        assert math.isclose(q.x**2 + q.y**2 + q.z**2 + q.w**2, 1.0)
        np.testing.assert_allclose(cv.matrix_from_transform_msg(msg), m, atol=1e-12)
    assert msg.header.frame_id == "a" and msg.child_frame_id == "b" and msg.header.stamp.to_sec() == 1.5


def test_covariance_goes_to_rows_and_columns_0_1_5():
    cov = np.array([[0.25, 0.01, 0.002], [0.01, 0.16, -0.003], [0.002, -0.003, 0.0685]])
    values = cv.covariance_to_ros(cov)
    assert len(values) == 36
    # amcl_node.cpp: covariance[6*i+j] for i, j < 2 and covariance[6*5+5] is the yaw variance.
    assert values[0] == 0.25 and values[1] == 0.01 and values[6] == 0.01 and values[7] == 0.16
    assert values[35] == 0.0685 and values[5] == 0.002 and values[30] == 0.002 and values[11] == -0.003
    assert sum(v != 0 for v in values) == 9
    np.testing.assert_array_equal(cv.covariance_from_ros(values), cov)
    msg = cv.pose_cov_to_msg([1.0, -2.0, 0.5], cov, "map", cv.stamp(3.0))
    pose, back = cv.pose_cov_from_msg(msg)
    np.testing.assert_allclose(pose, [1.0, -2.0, 0.5], atol=1e-15)
    np.testing.assert_array_equal(back, cov)
    with pytest.raises(InputError):
        cv.covariance_from_ros([0.0] * 35)
    with pytest.raises(InputError):
        cv.covariance_from_ros([math.nan] * 36)


def test_occupancy_grid_round_trip_with_map_server_layout():
    rng = np.random.default_rng(1)
    data = rng.choice(np.array([-1, 0, 100], np.int8), size=(7, 11))
    grid = OccupancyGrid(data, 0.05, (-3.2, 1.5, 0.3))
    msg = cv.grid_to_msg(grid, "map", cv.stamp(2.0))
    assert (msg.info.width, msg.info.height) == (11, 7)
    # Row-major with row 0 at the origin: cell (row 2, col 3) is data[2 * width + 3].
    assert msg.data[2 * 11 + 3] == data[2, 3]
    assert msg.info.origin.position.x == -3.2 and msg.info.origin.position.z == 0.0
    assert msg.info.origin.orientation.z == pytest.approx(math.sin(0.15))
    # Through the wire: serialize and deserialize as rospy does.
    from io import BytesIO

    from nav_msgs.msg import OccupancyGrid as GridMsg

    buf = BytesIO()
    msg.serialize(buf)
    wire = GridMsg()
    wire.deserialize(buf.getvalue())
    back = cv.grid_from_msg(wire)
    np.testing.assert_array_equal(back.data, data)
    assert back.resolution == 0.05
    assert back.origin == pytest.approx(grid.origin, abs=1e-12)
    wire.data = wire.data[:-1]
    with pytest.raises(InputError, match="carries 76 values"):
        cv.grid_from_msg(wire)


def test_scan_and_odometry_round_trip():
    ranges = np.array([0.5, np.inf, 3.25, np.nan, 9.0])
    msg = cv.scan_msg(ranges, -1.0, 0.5, 0.06, 10.0, "laser", cv.stamp(4.0))
    assert msg.angle_max == pytest.approx(1.0)
    np.testing.assert_array_equal(cv.scan_angles(msg), [-1.0, -0.5, 0.0, 0.5, 1.0])
    np.testing.assert_array_equal(cv.scan_ranges(msg), ranges)
    odom = cv.odometry_msg([1.0, 2.0, -0.4], (0.3, 0.1), "odom", "base_link", cv.stamp(5.0))
    t, pose, twist = cv.odometry_from_msg(odom)
    assert t == 5.0 and twist == (0.3, 0.1) and odom.child_frame_id == "base_link"
    np.testing.assert_allclose(pose, [1.0, 2.0, -0.4], atol=1e-15)


def test_images_decode_every_encoding_and_padding():
    rng = np.random.default_rng(2)
    bgr = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    msg = cv.image_msg(bgr, "camera", cv.stamp(0.0))
    np.testing.assert_array_equal(cv.image_to_array(msg), bgr)
    msg.encoding = "rgb8"
    np.testing.assert_array_equal(cv.image_to_array(msg), bgr[:, :, ::-1])
    gray = bgr[:, :, 0].copy()
    msg = cv.image_msg(gray, "camera", cv.stamp(0.0))
    padded = np.zeros((5, 9), np.uint8)
    padded[:, :7] = gray
    msg.step, msg.data = 9, padded.tobytes()
    np.testing.assert_array_equal(cv.image_to_array(msg), gray)
    msg.data = msg.data[:-1]
    with pytest.raises(InputError):
        cv.image_to_array(msg)
    msg.encoding = "32FC1"
    with pytest.raises(InputError, match="32FC1"):
        cv.image_to_array(msg)
    from sensor_msgs.msg import CompressedImage

    ok, png = cv2.imencode(".png", gray)
    comp = CompressedImage(format="png", data=png.tobytes())
    np.testing.assert_array_equal(cv.compressed_to_array(comp), gray)
    comp.data = b"not an image"
    with pytest.raises(InputError, match="does not decode"):
        cv.compressed_to_array(comp)


def test_camera_info_round_trip():
    cam = CameraModel(640, 480, [[500.0, 0, 320.5], [0, 501.0, 240.5], [0, 0, 1]], [0.1, -0.2, 0.001, 0.002, 0.03])
    msg = cv.camera_info_msg(cam, "camera_optical", cv.stamp(0.0))
    back = cv.camera_from_info(msg)
    np.testing.assert_array_equal(back.K, cam.K)
    np.testing.assert_array_equal(back.dist, cam.dist)
    assert (back.width, back.height) == (640, 480)
    assert msg.P[3] == 0.0 and msg.P[2] == 320.5
    msg.K = [0.0] * 9
    with pytest.raises(InputError):
        cv.camera_from_info(msg)


def test_run_time_message_classes_have_the_published_md5_sums():
    """genpy's classes from our field lists carry the MD5 sums of the released packages' messages."""
    from tagloc.ros.msgs import message_class

    published = {  # as in each package's generated Python (``_md5sum``), and in bags recorded with them
        "diagnostic_msgs/DiagnosticArray": "60810da900de1dd6ddd437c3503511da",
        "diagnostic_msgs/DiagnosticStatus": "d0ce08bc6e5ba34c7754f563a9cabaf1",
        "diagnostic_msgs/KeyValue": "cf57fdc6617a881a88c16e768132149c",
        "ar_track_alvar_msgs/AlvarMarkers": "943fe17bfb0b4ea7890368d0b25ad0ad",
    }
    assert {name: message_class(name)._md5sum for name in published} == published
    status = message_class("diagnostic_msgs/DiagnosticStatus")
    assert (status.OK, status.WARN, status.ERROR, status.STALE) == (0, 1, 2, 3)


def test_packed_pose_array_serializes_as_genpy_does():
    """The particle cloud's packed bytes are genpy's PoseArray bytes; its poses read back the same."""
    import io

    import rospy
    from geometry_msgs.msg import PoseArray

    poses = np.random.default_rng(8380).normal(size=(500, 3)) * [5.0, 5.0, 3.0]
    packed = cv.pose_array_msg(poses, "map", rospy.Time(12, 345))
    plain = PoseArray(poses=[cv.pose_to_msg(p) for p in poses])
    plain.header.frame_id, plain.header.stamp = "map", rospy.Time(12, 345)
    packed.header.seq = plain.header.seq = 9
    a, b = io.BytesIO(), io.BytesIO()
    packed.serialize(a)
    plain.serialize(b)
    assert a.getvalue() == b.getvalue()
    back = PoseArray().deserialize(a.getvalue())
    read = np.array([[p.position.x, p.position.y, cv.yaw_from_quaternion(p.orientation)] for p in back.poses])
    wrapped = np.arctan2(np.sin(poses[:, 2]), np.cos(poses[:, 2]))
    np.testing.assert_allclose(read, np.column_stack([poses[:, :2], wrapped]), atol=1e-12)
    assert packed.poses == plain.poses  # read locally, the Pose objects are built
