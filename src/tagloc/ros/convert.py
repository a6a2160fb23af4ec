"""Conversions between ROS 1 messages and tagloc's arrays.

Poses in the plane are ``[x, y, yaw]`` [m, m, rad]. ROS carries them as a 3-D position plus a
unit quaternion ``(x, y, z, w)``; yaw is the rotation about z (roll and pitch are dropped, as
amcl's ``tf::getYaw`` drops them). A 6×6 ROS covariance is row-major over
``(x, y, z, rot x, rot y, rot z)``: our 3×3 ``[x, y, yaw]`` covariance sits at rows and
columns 0, 1 and 5 (amcl_node.cpp writes ``covariance[6*i+j]`` for i, j < 2 and
``covariance[6*5+5]``).

OccupancyGrid follows map_server (``image_loader.cpp``): row-major ``data`` with cell (0, 0)
at ``info.origin``, ``width`` columns along x, and the origin yaw as a quaternion. ROS stores
``resolution`` as float32, so a grid read back from a message gets the shortest decimal that
the float32 round-trips to (0.05, not 0.05000000074505806).
"""

from __future__ import annotations

import math
import struct

import cv2
import numpy as np
import rospy
from geometry_msgs.msg import Point, Pose, PoseArray, PoseWithCovarianceStamped, Quaternion, TransformStamped
from nav_msgs.msg import MapMetaData, OccupancyGrid, Odometry
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, LaserScan

from tagloc.errors import InputError
from tagloc.geometry import quaternion_from_rotation, transform_from_se2
from tagloc.maps import OccupancyGrid as Grid
from tagloc.markers.camera import CameraModel

_COV_INDEX = np.array([0, 1, 5])


def quaternion_from_yaw(yaw: float) -> Quaternion:
    """The rotation by ``yaw`` [rad] about z."""
    return Quaternion(0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))


def yaw_from_quaternion(q) -> float:
    """Yaw [rad] of a quaternion with fields x, y, z, w (ZYX Euler, as tf::getYaw)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def pose_to_msg(pose) -> Pose:
    """``[x, y, yaw]`` → geometry_msgs/Pose at z = 0."""
    x, y, yaw = (float(v) for v in pose)
    return Pose(Point(x, y, 0.0), quaternion_from_yaw(yaw))


def pose_from_msg(msg: Pose) -> np.ndarray:
    """geometry_msgs/Pose → ``[x, y, yaw]`` (3,); InputError for a non-finite or zero quaternion."""
    q = msg.orientation
    values = (msg.position.x, msg.position.y, q.x, q.y, q.z, q.w)
    if not all(math.isfinite(v) for v in values):
        raise InputError(f"pose has non-finite values {values}")
    if q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w < 1e-12:
        raise InputError("pose has a zero quaternion")
    return np.array([msg.position.x, msg.position.y, yaw_from_quaternion(q)])


def matrix_from_pose_msg(position, orientation) -> np.ndarray:
    """4×4 transform from a position (x, y, z) and a quaternion (x, y, z, w) message."""
    q = np.array([orientation.x, orientation.y, orientation.z, orientation.w], float)
    norm = float(np.linalg.norm(q))
    if not math.isfinite(norm) or norm < 1e-12:
        raise InputError(f"quaternion {q.tolist()} is not a rotation")
    x, y, z, w = q / norm
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    t = np.eye(4)
    t[:3, :3] = r
    t[:3, 3] = [position.x, position.y, position.z]
    if not np.all(np.isfinite(t)):
        raise InputError("transform has non-finite values")
    return t


def transform_msg(parent: str, child: str, stamp, matrix) -> TransformStamped:
    """TransformStamped for ``child_in_parent`` given as a 4×4 matrix."""
    m = np.asarray(matrix, float)
    msg = TransformStamped()
    msg.header.frame_id = parent
    msg.header.stamp = stamp
    msg.child_frame_id = child
    msg.transform.translation.x, msg.transform.translation.y, msg.transform.translation.z = (float(v) for v in m[:3, 3])
    q = (float(v) for v in quaternion_from_rotation(m[:3, :3]))
    msg.transform.rotation.x, msg.transform.rotation.y, msg.transform.rotation.z, msg.transform.rotation.w = q
    return msg


def transform_msg_2d(parent: str, child: str, stamp, pose) -> TransformStamped:
    """TransformStamped for ``child_in_parent`` = ``[x, y, yaw]`` in the plane."""
    return transform_msg(parent, child, stamp, transform_from_se2(pose))


def matrix_from_transform_msg(msg: TransformStamped) -> np.ndarray:
    """4×4 ``child_in_parent`` of a TransformStamped."""
    return matrix_from_pose_msg(msg.transform.translation, msg.transform.rotation)


def covariance_to_ros(cov) -> list[float]:
    """3×3 ``[x, y, yaw]`` covariance → ROS's 36 row-major values over (x, y, z, rx, ry, rz)."""
    cov = np.asarray(cov, float)
    if cov.shape != (3, 3):
        raise InputError(f"covariance must be 3x3, got shape {cov.shape}")
    out = np.zeros((6, 6))
    out[np.ix_(_COV_INDEX, _COV_INDEX)] = cov
    return out.ravel().tolist()


def covariance_from_ros(values) -> np.ndarray:
    """ROS's 36-value covariance → the 3×3 ``[x, y, yaw]`` block; InputError if malformed."""
    v = np.asarray(values, float)
    if v.size != 36 or not np.all(np.isfinite(v)):
        raise InputError(f"covariance must be 36 finite numbers, got {v.size} values")
    return v.reshape(6, 6)[np.ix_(_COV_INDEX, _COV_INDEX)].copy()


def pose_cov_to_msg(pose, cov, frame_id: str, stamp) -> PoseWithCovarianceStamped:
    """PoseWithCovarianceStamped of ``pose`` (3,) and ``cov`` (3, 3) in ``frame_id``."""
    msg = PoseWithCovarianceStamped()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg.pose.pose = pose_to_msg(pose)
    msg.pose.covariance = covariance_to_ros(cov)
    return msg


def pose_cov_from_msg(msg: PoseWithCovarianceStamped) -> tuple[np.ndarray, np.ndarray]:
    """``(pose (3,), cov (3, 3))`` of a PoseWithCovarianceStamped."""
    return pose_from_msg(msg.pose.pose), covariance_from_ros(msg.pose.covariance)


class PackedPoseArray(PoseArray):
    """A PoseArray serialized straight from an (N, 7) float64 array, as :func:`pose_array_msg` builds it.

    Speed over plainness: 3000 genpy Pose objects take 20–40 ms to build on this machine, on the
    scan thread after every update (``tagloc bench ros`` measures the latency this costs); the
    array packs in well under a millisecond. Its bytes are genpy's, and ``poses`` builds the
    Pose objects only when read.
    """

    __slots__ = ("_packed",)

    def __init__(self, *args, **kwds):
        self._packed = None
        super().__init__(*args, **kwds)

    @property
    def poses(self):
        if self._packed is not None:
            rows = self._packed.tolist()
            PoseArray.poses.__set__(self, [Pose(Point(*r[:3]), Quaternion(*r[3:])) for r in rows])
            self._packed = None
        return PoseArray.poses.__get__(self)

    @poses.setter
    def poses(self, value):
        self._packed = None
        PoseArray.poses.__set__(self, value)

    def serialize(self, buff):
        if self._packed is None:
            return super().serialize(buff)
        h = self.header
        frame = h.frame_id.encode()
        buff.write(struct.pack(f"<3II{len(frame)}s", h.seq, h.stamp.secs, h.stamp.nsecs, len(frame), frame))
        buff.write(struct.pack("<I", len(self._packed)))
        buff.write(self._packed.astype("<f8", copy=False).tobytes())
        return None


def pose_array_msg(poses, frame_id: str, stamp) -> PoseArray:
    """PoseArray of ``poses`` (N, 3), packed for publishing (:class:`PackedPoseArray`)."""
    p = np.asarray(poses, float).reshape(-1, 3)
    half = 0.5 * p[:, 2]
    zeros = np.zeros(len(p))
    msg = PackedPoseArray()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg._packed = np.ascontiguousarray(np.column_stack([p[:, 0], p[:, 1], zeros, zeros, zeros, np.sin(half),
                                                        np.cos(half)]))
    return msg


def float32_value(x: float) -> float:
    """The shortest decimal that a float32 ``x`` reads as (0.05 for float32(0.05))."""
    return float(repr(np.float32(x)).removeprefix("np.float32(").removesuffix(")"))


def map_metadata(grid: Grid, load_time) -> MapMetaData:
    """MapMetaData of a grid, as map_server fills it."""
    info = MapMetaData()
    info.map_load_time = load_time
    info.resolution = grid.resolution
    info.width = grid.width
    info.height = grid.height
    info.origin = pose_to_msg(grid.origin)
    return info


def grid_to_msg(grid: Grid, frame_id: str, stamp) -> OccupancyGrid:
    """nav_msgs/OccupancyGrid of a tagloc grid (same row-major layout, row 0 at the origin)."""
    msg = OccupancyGrid()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg.info = map_metadata(grid, stamp)
    msg.data = grid.data.ravel().tolist()
    return msg


def grid_from_msg(msg: OccupancyGrid) -> Grid:
    """tagloc grid of a nav_msgs/OccupancyGrid; InputError when its size does not match its data."""
    w, h = int(msg.info.width), int(msg.info.height)
    data = np.asarray(msg.data, dtype=np.int8)
    if w * h == 0 or data.size != w * h:
        raise InputError(f"map of {w}x{h} cells carries {data.size} values")
    return Grid(data.reshape(h, w), float32_value(msg.info.resolution), tuple(pose_from_msg(msg.info.origin)))


def scan_ranges(msg: LaserScan) -> np.ndarray:
    """Ranges (B,) float64 [m] of a LaserScan (NaN/inf kept; the core decides)."""
    return np.asarray(msg.ranges, dtype=np.float64)


def scan_angles(msg: LaserScan) -> np.ndarray:
    """Beam angles (B,) [rad] in the laser frame: ``angle_min + i·angle_increment``."""
    return msg.angle_min + msg.angle_increment * np.arange(len(msg.ranges))


def scan_msg(ranges, angle_min: float, angle_increment: float, range_min: float, range_max: float,
             frame_id: str, stamp, scan_time: float = 0.0) -> LaserScan:
    """LaserScan of ``ranges`` (B,) [m]; no-return beams stay inf (REP-117)."""
    r = np.asarray(ranges, np.float32)
    msg = LaserScan()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg.angle_min = float(angle_min)
    msg.angle_increment = float(angle_increment)
    msg.angle_max = float(angle_min + angle_increment * (r.size - 1))
    msg.range_min = float(range_min)
    msg.range_max = float(range_max)
    msg.scan_time = float(scan_time)
    msg.ranges = r.tolist()
    return msg


def odometry_msg(base_in_odom, twist, frame_id: str, child_frame_id: str, stamp) -> Odometry:
    """nav_msgs/Odometry of ``base_in_odom`` (3,) and twist (v [m/s], ω [rad/s]) in base_link."""
    msg = Odometry()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg.child_frame_id = child_frame_id
    msg.pose.pose = pose_to_msg(base_in_odom)
    msg.twist.twist.linear.x = float(twist[0])
    msg.twist.twist.angular.z = float(twist[1])
    return msg


def odometry_from_msg(msg: Odometry) -> tuple[float, np.ndarray, tuple[float, float]]:
    """``(stamp [s], base_in_odom (3,), (v, ω))`` of an Odometry message."""
    twist = (msg.twist.twist.linear.x, msg.twist.twist.angular.z)
    return msg.header.stamp.to_sec(), pose_from_msg(msg.pose.pose), twist


def camera_info_msg(camera: CameraModel, frame_id: str, stamp) -> CameraInfo:
    """CameraInfo of a camera model (identity rectification, P = [K | 0])."""
    msg = CameraInfo()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg.width, msg.height = camera.width, camera.height
    msg.distortion_model = camera.distortion_model
    msg.D = [float(v) for v in camera.dist]
    msg.K = camera.K.ravel().tolist()
    msg.R = np.eye(3).ravel().tolist()
    msg.P = np.hstack([camera.K, np.zeros((3, 1))]).ravel().tolist()
    return msg


def camera_from_info(msg: CameraInfo) -> CameraModel:
    """Camera model of a CameraInfo; InputError when it is not a valid calibration."""
    try:
        return CameraModel(int(msg.width), int(msg.height), np.reshape(msg.K, (3, 3)), list(msg.D),
                           msg.distortion_model or "plumb_bob", msg.header.frame_id or "camera")
    except ValueError as exc:
        raise InputError(f"camera_info: {exc}") from None


_CHANNELS = {"mono8": 1, "8UC1": 1, "bgr8": 3, "rgb8": 3, "8UC3": 3, "bgra8": 4, "rgba8": 4, "8UC4": 4}


def image_to_array(msg: Image) -> np.ndarray:
    """An 8-bit sensor_msgs/Image → (H, W) gray or (H, W, 3) BGR uint8; InputError if malformed.

    Our own decoding (no cv_bridge): the encodings ``mono8``, ``bgr8``, ``rgb8``, ``bgra8``,
    ``rgba8`` and the ``8UC1/3/4`` aliases; rows may be padded (``step``).
    """
    channels = _CHANNELS.get(msg.encoding)
    if channels is None:
        raise InputError(f"image encoding {msg.encoding!r} is not one of {', '.join(_CHANNELS)}")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    raw = np.frombuffer(bytes(msg.data), np.uint8)
    if h == 0 or w == 0 or step < w * channels or raw.size < step * h:
        raise InputError(f"image of {w}x{h} ({msg.encoding}, step {step}) carries {raw.size} bytes")
    img = raw[: step * h].reshape(h, step)[:, : w * channels].reshape(h, w, channels)
    if channels == 1:
        return img[:, :, 0]
    if msg.encoding.startswith("rgb"):
        return img[:, :, 2::-1]
    return img[:, :, :3]


def image_msg(image, frame_id: str, stamp) -> Image:
    """sensor_msgs/Image of a (H, W) gray (``mono8``) or (H, W, 3) BGR (``bgr8``) uint8 array."""
    img = np.ascontiguousarray(image, dtype=np.uint8)
    msg = Image()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg.height, msg.width = img.shape[:2]
    msg.encoding = "mono8" if img.ndim == 2 else "bgr8"
    msg.step = img.shape[1] * (1 if img.ndim == 2 else 3)
    msg.data = img.tobytes()
    return msg


def compressed_to_array(msg: CompressedImage) -> np.ndarray:
    """A sensor_msgs/CompressedImage (jpeg/png) → uint8 gray or BGR array; InputError if corrupt."""
    img = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"compressed image ({msg.format or 'no format'}, {len(msg.data)} bytes) does not decode")
    return img


def image_from_msg(msg) -> np.ndarray:
    """An Image or CompressedImage message → uint8 gray or BGR array; InputError if malformed."""
    return compressed_to_array(msg) if isinstance(msg, CompressedImage) else image_to_array(msg)


def stamp(seconds: float) -> rospy.Time:
    """rospy.Time of ``seconds``."""
    return rospy.Time.from_sec(float(seconds))
