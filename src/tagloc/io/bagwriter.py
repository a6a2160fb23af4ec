"""Write recordings with ``rosbags``: ROS 1 bags, ROS 2 bags (sqlite3 or mcap storage).

Messages are built from plain values by :meth:`RecordingWriter.write`, which fills every field
left out with its ROS default (zero, empty string, empty sequence), so that a caller gives only
what it knows. ROS 1 bags get the Noetic definitions and ROS 2 bags the Humble ones, plus
``fiducial_msgs`` and ``ar_track_alvar_msgs`` (:data:`tagloc.io.recordings.EXTRA_MSG_DEFINITIONS`);
both embed the definitions, so :class:`tagloc.io.recordings.Recording` reads them back with no
package installed. The header stamp and the receive time are the same.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np

from tagloc.errors import InputError
from tagloc.geometry import quaternion_from_rotation, transform_from_se2

FORMATS = ("ros1", "ros2-sqlite3", "ros2-mcap")

_DTYPES = {"float32": np.float32, "float64": np.float64, "uint8": np.uint8, "int8": np.int8, "uint16": np.uint16,
           "int16": np.int16, "uint32": np.uint32, "int32": np.int32, "uint64": np.uint64, "int64": np.int64}


def _typestore(fmt: str):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from tagloc.io.recordings import EXTRA_MSG_DEFINITIONS

    store = get_typestore(Stores.ROS1_NOETIC if fmt == "ros1" else Stores.ROS2_HUMBLE)
    texts = dict(EXTRA_MSG_DEFINITIONS)
    if "tf2_msgs/msg/TFMessage" not in store.fielddefs:  # rosbags' Noetic store lacks it
        texts["tf2_msgs/msg/TFMessage"] = "geometry_msgs/TransformStamped[] transforms\n"
    types = {}
    for name, text in texts.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def _base_default(name: str):
    if name == "string":
        return ""
    if name == "bool":
        return False
    return _DTYPES.get(name, float)(0)


class RecordingWriter:
    """Write one recording; use as a context manager.

    Parameters
    ----------
    path : str or Path
        A ``.bag`` file for ``ros1``, a new folder for the ROS 2 formats. Must not exist.
    fmt : str
        One of :data:`FORMATS`.
    """

    def __init__(self, path: str | Path, fmt: str = "ros1"):
        if fmt not in FORMATS:
            raise InputError(f"unknown recording format {fmt!r}; one of {', '.join(FORMATS)}")
        self.path = Path(path)
        if self.path.exists():
            raise InputError(f"{self.path}: exists already")
        self.fmt = fmt
        self.store = _typestore(fmt)
        if fmt == "ros1":
            from rosbags.rosbag1 import Writer

            self._writer = Writer(self.path)
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            plugin = StoragePlugin.MCAP if fmt == "ros2-mcap" else StoragePlugin.SQLITE3
            self._writer = Writer(self.path, version=9, storage_plugin=plugin)
        self._writer.open()
        self._conns: dict = {}
        self.counts: dict[str, int] = {}

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._writer.close()

    def build(self, msgtype: str, values: dict | None = None):
        """A ``msgtype`` message with ``values`` (nested dicts for sub-messages) and ROS defaults elsewhere."""
        from rosbags.interfaces import Nodetype

        values = dict(values or {})
        _, fields = self.store.fielddefs[msgtype]
        args = {}
        for name, (node, spec) in fields:
            given = values.pop(name, None)
            if node == Nodetype.BASE:
                args[name] = _base_default(spec[0]) if given is None else given
            elif node == Nodetype.NAME:
                args[name] = given if given is not None and not isinstance(given, dict) else self.build(spec, given)
            else:
                (sub_node, sub_spec), length = spec
                if sub_node == Nodetype.BASE:
                    dtype = _DTYPES.get(sub_spec[0])
                    if given is None:
                        given = np.zeros(length if node == Nodetype.ARRAY else 0, dtype) if dtype else []
                    args[name] = np.asarray(given, dtype) if dtype else list(given)
                else:
                    items = given if given is not None else [{}] * (length if node == Nodetype.ARRAY else 0)
                    args[name] = [i if not isinstance(i, dict) else self.build(sub_spec, i) for i in items]
        if values:
            raise InputError(f"{msgtype} has no field(s) {sorted(values)}")
        return self.store.types[msgtype](**args)

    def write(self, topic: str, msgtype: str, stamp: float, values: dict) -> None:
        """Write one message at receive time ``stamp`` [s]; a ``header`` gets ``stamp`` unless given."""
        if topic not in self._conns:
            kwargs = {"typestore": self.store}
            self._conns[topic] = self._writer.add_connection(topic, msgtype, **kwargs)
        msg = self.build(msgtype, values)
        data = (self.store.serialize_ros1(msg, msgtype) if self.fmt == "ros1"
                else self.store.serialize_cdr(msg, msgtype))
        self._writer.write(self._conns[topic], stamp_ns(stamp), data)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    # --- convenience for the messages tagloc reads ---------------------------------------------------

    def scan(self, stamp: float, ranges, angle_min: float, angle_increment: float, range_min: float,
             range_max: float, topic: str = "/scan", frame_id: str = "laser") -> None:
        """``sensor_msgs/LaserScan``; ``angle_max`` is the angle of the last beam."""
        n = len(ranges)
        self.write(topic, "sensor_msgs/msg/LaserScan", stamp, {
            "header": header(stamp, frame_id), "angle_min": angle_min,
            "angle_max": angle_min + angle_increment * (n - 1), "angle_increment": angle_increment,
            "range_min": range_min, "range_max": range_max, "ranges": ranges})

    def odom(self, stamp: float, base_in_odom, topic: str = "/odom", frame_id: str = "odom",
             child_frame_id: str = "base_link") -> None:
        """``nav_msgs/Odometry`` of a planar pose (3,) [m, rad]."""
        self.write(topic, "nav_msgs/msg/Odometry", stamp, {
            "header": header(stamp, frame_id), "child_frame_id": child_frame_id,
            "pose": {"pose": pose(base_in_odom)}})

    def tf(self, stamp: float, links, topic: str = "/tf") -> None:
        """``tf2_msgs/TFMessage`` of ``links``: ``(parent, child, child_in_parent 4×4)`` triples."""
        self.write(topic, "tf2_msgs/msg/TFMessage", stamp, {"transforms": [
            {"header": header(stamp, parent), "child_frame_id": child, "transform": transform_fields(m)}
            for parent, child, m in links]})

    def image(self, stamp: float, image, topic: str = "/camera/image_raw", frame_id: str = "camera") -> None:
        """``sensor_msgs/Image``, mono8 for (H, W) and bgr8 for (H, W, 3) uint8."""
        img = np.ascontiguousarray(image, np.uint8)
        channels = 1 if img.ndim == 2 else img.shape[2]
        self.write(topic, "sensor_msgs/msg/Image", stamp, {
            "header": header(stamp, frame_id), "height": img.shape[0], "width": img.shape[1],
            "encoding": "mono8" if channels == 1 else "bgr8", "step": img.shape[1] * channels,
            "data": img.reshape(-1)})

    def compressed_image(self, stamp: float, image, topic: str = "/camera/image_raw/compressed",
                         frame_id: str = "camera") -> None:
        """``sensor_msgs/CompressedImage`` in PNG (lossless)."""
        import cv2

        ok, buf = cv2.imencode(".png", np.asarray(image, np.uint8))
        if not ok:
            raise InputError("cannot encode the image as PNG")
        self.write(topic, "sensor_msgs/msg/CompressedImage", stamp, {
            "header": header(stamp, frame_id), "format": "png", "data": buf.reshape(-1)})

    def camera_info(self, stamp: float, camera, topic: str = "/camera/camera_info", frame_id: str = "camera") -> None:
        """``sensor_msgs/CameraInfo`` of a :class:`tagloc.markers.camera.CameraModel`."""
        k = np.asarray(camera.K, float)
        p = np.hstack([k, np.zeros((3, 1))])
        names = ("D", "K", "R", "P") if self.fmt == "ros1" else ("d", "k", "r", "p")
        self.write(topic, "sensor_msgs/msg/CameraInfo", stamp, {
            "header": header(stamp, frame_id), "height": camera.height, "width": camera.width,
            "distortion_model": camera.distortion_model, names[0]: np.asarray(camera.dist, float),
            names[1]: k.reshape(-1), names[2]: np.eye(3).reshape(-1), names[3]: p.reshape(-1)})

    def fiducials(self, stamp: float, observations, topic: str = "/fiducial_transforms",
                  frame_id: str = "camera") -> None:
        """``fiducial_msgs/FiducialTransformArray`` of ``(marker_id, marker_in_camera 4×4)`` pairs."""
        self.write(topic, "fiducial_msgs/msg/FiducialTransformArray", stamp, {
            "header": header(stamp, frame_id),
            "transforms": [{"fiducial_id": int(i), "transform": transform_fields(m)} for i, m in observations]})

    def alvar(self, stamp: float, observations, topic: str = "/ar_pose_marker", frame_id: str = "camera") -> None:
        """``ar_track_alvar_msgs/AlvarMarkers`` of ``(marker_id, marker_in_camera 4×4)`` pairs."""
        self.write(topic, "ar_track_alvar_msgs/msg/AlvarMarkers", stamp, {
            "header": header(stamp, frame_id),
            "markers": [{"header": header(stamp, frame_id), "id": int(i),
                         "pose": {"header": header(stamp, frame_id), "pose": pose_fields(m)}}
                        for i, m in observations]})


def stamp_ns(stamp: float) -> int:
    """``stamp`` [s] in integer nanoseconds, rounded from the float's exact value.

    ``round(stamp * 1e9)`` would round the product first (256 ns steps at Unix times), so that a stamp
    read back (:func:`tagloc.io.recordings._stamp`) could be the float next to the one written.
    """
    return round(Fraction(stamp) * 1_000_000_000)


def header(stamp: float, frame_id: str) -> dict:
    ns = stamp_ns(stamp)
    return {"stamp": {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}, "frame_id": frame_id}


def _quat(m) -> dict:
    x, y, z, w = quaternion_from_rotation(np.asarray(m, float)[:3, :3])
    return {"x": x, "y": y, "z": z, "w": w}


def transform_fields(m) -> dict:
    """``geometry_msgs/Transform`` values of a 4×4 transform."""
    m = np.asarray(m, float)
    return {"translation": dict(zip("xyz", m[:3, 3].tolist(), strict=True)), "rotation": _quat(m)}


def pose_fields(m) -> dict:
    """``geometry_msgs/Pose`` values of a 4×4 transform."""
    m = np.asarray(m, float)
    return {"position": dict(zip("xyz", m[:3, 3].tolist(), strict=True)), "orientation": _quat(m)}


def pose(planar) -> dict:
    """``geometry_msgs/Pose`` values of a planar pose ``[x, y, yaw]``."""
    return pose_fields(transform_from_se2(planar))

