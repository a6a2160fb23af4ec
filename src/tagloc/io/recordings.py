"""Recordings: ROS 1 bags, ROS 2 bags (sqlite3 or mcap storage) and MCAP files, read with ``rosbags``.

No ROS installation is needed. ROS 1 bags and ROS 2 bags/MCAP files that embed their message
definitions are decoded with types registered from those definitions at run time (so
``fiducial_msgs`` and ``ar_track_alvar_msgs`` need no package); a ROS 2 bag without definitions is
decoded with the ROS 2 Humble types plus the two marker packages (:data:`EXTRA_MSG_DEFINITIONS`).

A recording is streamed: messages are read one chunk at a time and come out as plain events
(:class:`Scan`, :class:`Odom`, :class:`Image`, :class:`CameraInfo`, :class:`Fixes`,
:class:`GroundTruth`) holding numpy arrays; no ``rosbags`` type leaves this module.

Topics are found by message type (:data:`MSGTYPES`); when a type is on several topics, the one with
the default name (:data:`DEFAULT_NAMES`) wins, and otherwise the caller must name it. Stamps are
``header.stamp`` (the receive time when the header stamp is zero). Messages whose stamps are out of
order are sorted within a window (:attr:`ReadStats.reordered`); a message older than one already
handed out is dropped and counted (:attr:`ReadStats.late`).

Odometry is ``nav_msgs/Odometry`` on the odom topic, or else the ``odom → base_link`` chain of
``/tf``. Extrinsics (laser and camera in base_link) come from ``/tf_static``.
"""

from __future__ import annotations

import functools
import heapq
import math
import warnings
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from tagloc.errors import FormatError, InputError
from tagloc.geometry import (
    invert,
    rotation_from_quaternion,
    se2_from_transform,
    transform,
    wrap_angle,
    xyzrpy_from_transform,
)
from tagloc.io.laser import RANGE_DTYPE, scan_angles

#: Accepted message types per stream kind (rosbags' ROS 2 style names, used for ROS 1 bags too).
MSGTYPES: dict[str, tuple[str, ...]] = {
    "scan": ("sensor_msgs/msg/LaserScan",),
    "odom": ("nav_msgs/msg/Odometry",),
    "ground_truth": ("nav_msgs/msg/Odometry",),
    "tf": ("tf2_msgs/msg/TFMessage",),
    "tf_static": ("tf2_msgs/msg/TFMessage",),
    "image": ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"),
    "camera_info": ("sensor_msgs/msg/CameraInfo",),
    "fiducials": ("fiducial_msgs/msg/FiducialTransformArray", "ar_track_alvar_msgs/msg/AlvarMarkers"),
}

#: The topic name (last component) preferred when a type is on several topics.
DEFAULT_NAMES: dict[str, tuple[str, ...]] = {
    "scan": ("scan",),
    "odom": ("odom",),
    "ground_truth": ("base_pose_ground_truth",),
    "tf": ("tf",),
    "tf_static": ("tf_static",),
    "image": ("image_raw", "image", "compressed", "image_rect"),
    "camera_info": ("camera_info",),
    "fiducials": ("fiducial_transforms", "ar_pose_marker"),
}

#: ``.msg`` texts of the marker packages, for ROS 2 bags that carry no definitions (facts from
#: Ubiquity's fiducial_msgs and ros-perception's ar_track_alvar_msgs).
EXTRA_MSG_DEFINITIONS: dict[str, str] = {
    "fiducial_msgs/msg/FiducialTransform": (
        "int32 fiducial_id\ngeometry_msgs/Transform transform\n"
        "float64 image_error\nfloat64 object_error\nfloat64 fiducial_area\n"),
    "fiducial_msgs/msg/FiducialTransformArray": (
        "std_msgs/Header header\nint32 image_seq\nfiducial_msgs/FiducialTransform[] transforms\n"),
    "ar_track_alvar_msgs/msg/AlvarMarker": (
        "std_msgs/Header header\nuint32 id\nuint32 confidence\ngeometry_msgs/PoseStamped pose\n"),
    "ar_track_alvar_msgs/msg/AlvarMarkers": (
        "std_msgs/Header header\nar_track_alvar_msgs/AlvarMarker[] markers\n"),
}

#: Kinds whose messages become events (tf and tf_static are used internally).
EVENT_KINDS = ("odom", "ground_truth", "camera_info", "scan", "image", "fiducials")


@dataclass(frozen=True, eq=False)
class Scan:
    """One ``sensor_msgs/LaserScan``.

    Attributes
    ----------
    stamp : float
        ``header.stamp`` [s].
    ranges : ndarray, shape (B,), float32
        Ranges [m] exactly as recorded (no-returns kept; see :attr:`valid`).
    angle_min, angle_increment : float
        Beam ``i`` is at ``angle_min + i * angle_increment`` in the laser frame [rad].
    range_min, range_max : float
        Valid range interval [m].
    frame_id : str
        The laser frame.
    base_in_odom : ndarray, shape (3,), or None
        Odometry at the scan stamp [m, rad], filled by :meth:`Recording.replay`.
    """

    stamp: float
    ranges: np.ndarray
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    frame_id: str
    base_in_odom: np.ndarray | None = None

    @property
    def angles(self) -> np.ndarray:
        """Beam angles (B,) [rad]: ``angle_min + i * angle_increment`` (not derived from ``angle_max``)."""
        return scan_angles(self.angle_min, self.angle_increment, len(self.ranges))

    @property
    def valid(self) -> np.ndarray:
        """Boolean (B,): finite readings within ``[range_min, range_max]`` (the ROS convention)."""
        r = self.ranges
        return np.isfinite(r) & (r >= self.range_min) & (r <= self.range_max)


@dataclass(frozen=True, eq=False)
class Odom:
    """Odometry: ``base_in_odom`` (3,) [m, rad] at ``stamp`` [s]."""

    stamp: float
    base_in_odom: np.ndarray


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """Ground truth (``base_pose_ground_truth``): ``base_in_map`` (3,) [m, rad] at ``stamp`` [s]."""

    stamp: float
    base_in_map: np.ndarray


@dataclass(frozen=True, eq=False)
class Image:
    """One camera image: ``image`` (H, W) uint8 grayscale or (H, W, 3) uint8 BGR, in ``frame_id``."""

    stamp: float
    image: np.ndarray
    frame_id: str


@dataclass(frozen=True, eq=False)
class CameraInfo:
    """One ``sensor_msgs/CameraInfo``: ``k`` (3, 3) camera matrix [px], ``d`` distortion coefficients of
    ``distortion_model`` (zeros (5,) when the message has none), image ``width`` × ``height`` [px]."""

    stamp: float
    width: int
    height: int
    k: np.ndarray
    d: np.ndarray
    distortion_model: str
    frame_id: str


@dataclass(frozen=True, eq=False)
class Fixes:
    """Marker detections made elsewhere (aruco_detect, ar_track_alvar).

    ``observations`` is a tuple of ``(marker_id, marker_in_camera)`` with ``marker_in_camera`` a
    4×4 transform [m] in the camera frame ``frame_id``.
    """

    stamp: float
    observations: tuple
    frame_id: str


Event = Scan | Odom | GroundTruth | Image | CameraInfo | Fixes
#: Events with equal stamps come out in this order (odometry first, so a scan or frame can be placed on it),
#: whatever the order of the topics in the file.
_RANK = {Odom: 0, GroundTruth: 1, CameraInfo: 2, Scan: 3, Image: 4, Fixes: 5}


@dataclass
class ReadStats:
    """What a pass over a recording saw.

    Attributes
    ----------
    messages : dict
        Messages read per kind.
    reordered : int
        Messages that arrived with a stamp older than one before them and were put back in order.
    late : int
        Messages older than one already handed out (beyond the window): dropped.
    odom_jumps : int
        Scans whose bracketing odometry messages are a jump (faster than ``max_speed``/``max_turn``),
        where the nearest message was used instead of interpolating.
    scans_without_odom : int
        Scans before the first or after the last odometry message, dropped by :meth:`Recording.replay`.
    """

    messages: dict = field(default_factory=dict)
    reordered: int = 0
    late: int = 0
    odom_jumps: int = 0
    scans_without_odom: int = 0

    def as_dict(self) -> dict:
        return {"messages": dict(self.messages), "reordered": self.reordered, "late": self.late,
                "odom_jumps": self.odom_jumps, "scans_without_odom": self.scans_without_odom}


def _stamp(header, receive_ns: int) -> float:
    """``header.stamp`` [s], the float nearest the integer nanoseconds (else the receive time)."""
    ns = header.stamp.sec * 1_000_000_000 + header.stamp.nanosec
    return (ns if ns > 0 else receive_ns) / 1_000_000_000  # int / int: correctly rounded


def _matrix(translation, rotation) -> np.ndarray:
    r = rotation_from_quaternion(rotation.x, rotation.y, rotation.z, rotation.w)
    return transform(r, (translation.x, translation.y, translation.z))


def _planar(position, orientation) -> np.ndarray:
    """(x, y, yaw) of a pose. A quaternion about z alone gives ``yaw = 2·atan2(z, w)``, the inverse of how a
    yaw becomes one (``z = sin(yaw/2)``, ``w = cos(yaw/2)``): the yaw a log's text gave, to the last bit for
    most poses, where the rotation matrix's ``atan2`` is often one or two bits off."""
    q = orientation
    if q.x == 0.0 and q.y == 0.0 and (q.z != 0.0 or q.w != 0.0):
        z, w = (q.z, q.w) if q.w >= 0.0 else (-q.z, -q.w)
        return np.array([position.x, position.y, 2.0 * math.atan2(z, w)])
    return se2_from_transform(_matrix(position, orientation))


_ENCODINGS = {"mono8": (1, None), "8UC1": (1, None), "bgr8": (3, None), "8UC3": (3, None), "rgb8": (3, "rgb"),
              "bgra8": (4, None), "rgba8": (4, "rgb")}


def _decode_image(msg, msgtype: str) -> np.ndarray:
    import cv2

    if msgtype.endswith("CompressedImage"):
        img = cv2.imdecode(np.asarray(msg.data, np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ValueError(f"cannot decode {msg.format!r} image")
        return img if img.ndim == 2 else img[:, :, :3]
    if msg.encoding not in _ENCODINGS:
        raise ValueError(f"unsupported image encoding {msg.encoding!r} (supported: {', '.join(_ENCODINGS)})")
    channels, order = _ENCODINGS[msg.encoding]
    data = np.asarray(msg.data, np.uint8)
    if data.size < msg.step * msg.height or msg.step < msg.width * channels:
        raise ValueError(f"image data of {data.size} bytes is short for {msg.height}x{msg.width} step {msg.step}")
    rows = data[:msg.step * msg.height].reshape(msg.height, msg.step)[:, :msg.width * channels]
    img = rows.reshape(msg.height, msg.width, channels) if channels > 1 else rows.reshape(msg.height, msg.width)
    if channels == 4:
        img = img[:, :, :3]
    if order == "rgb":
        img = img[:, :, ::-1]
    return np.ascontiguousarray(img)


def _camera(msg, stamp: float) -> CameraInfo:
    # ROS 1 names the matrices K, D; ROS 2 k, d.
    k = np.asarray(msg.k if hasattr(msg, "k") else msg.K, float).reshape(3, 3)
    d = np.asarray(msg.d if hasattr(msg, "d") else msg.D, float)
    if not (np.isfinite(k).all() and np.isfinite(d).all()):
        raise ValueError("non-finite camera matrix or distortion")
    return CameraInfo(stamp, int(msg.width), int(msg.height), k, d if d.size else np.zeros(5),
                      msg.distortion_model or "plumb_bob", msg.header.frame_id.lstrip("/"))


def _fixes(msg, msgtype: str) -> tuple:
    if msgtype.endswith("FiducialTransformArray"):
        return tuple((int(f.fiducial_id), _matrix(f.transform.translation, f.transform.rotation))
                     for f in msg.transforms)
    return tuple((int(m.id), _matrix(m.pose.pose.position, m.pose.pose.orientation)) for m in msg.markers)


class Recording:
    """A ROS 1 bag, a ROS 2 bag folder (sqlite3 or mcap), a ``.db3`` or an ``.mcap`` file, opened for reading.

    Parameters
    ----------
    path : str or Path
    topics : mapping, optional
        Topic per kind (keys of :data:`MSGTYPES`) overriding the ones found by type.
    odom_frame_id, base_frame_id : str
        The odometry chain read from ``/tf`` when there is no odom topic, and the frame the
        extrinsics are given in (ROS amcl's parameter names and defaults).

    Use as a context manager. Raises FormatError (one line, naming the file) for a file that is not
    a readable recording and InputError for a topic override that is not in it.
    """

    def __init__(self, path: str | Path, topics: Mapping[str, str] | None = None,
                 odom_frame_id: str = "odom", base_frame_id: str = "base_link"):
        from rosbags.highlevel import AnyReader

        self.path = Path(path)
        self.odom_frame_id = odom_frame_id
        self.base_frame_id = base_frame_id
        if not self.path.exists():
            raise InputError(f"{self.path}: no such recording")
        unknown = set(topics or {}) - set(MSGTYPES)
        if unknown:
            raise InputError(f"unknown topic kind(s) {sorted(unknown)}; known: {', '.join(MSGTYPES)}")
        try:
            self._reader = AnyReader([self.path], default_typestore=fallback_typestore())
            self._reader.open()
        except Exception as exc:  # rosbags raises several unrelated types for a bad file
            raise FormatError(f"{self.path}: not a readable recording: {_one_line(exc)}{_ros1_truncation(self.path)}"
                              ) from None
        try:  # the reader is open: close it (and its file) whatever goes wrong before the caller has it
            self._conns = {}
            for c in self._reader.connections:
                self._conns.setdefault(c.topic, []).append(c)
            self.types = {topic: conns[0].msgtype for topic, conns in sorted(self._conns.items())}
            self.counts = {topic: sum(c.msgcount for c in conns) for topic, conns in self._conns.items()}
            self.streams = self._find_streams(dict(topics or {}))
            self.static = self._read_static()
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._reader.stack is not None:
            self._reader.close()

    # --- what is in it -------------------------------------------------------------------------------

    @property
    def start(self) -> float:
        """Receive time of the first message [s]."""
        return self._reader.start_time * 1e-9

    @property
    def end(self) -> float:
        """Receive time of the last message [s]."""
        return self._reader.end_time * 1e-9

    def describe_topics(self) -> str:
        """``/topic (type, N msgs)`` for every topic, comma separated."""
        return ", ".join(f"{t} ({m}, {self.counts[t]} msgs)" for t, m in self.types.items()) or "none"

    def _find_streams(self, overrides: dict) -> dict[str, str]:
        streams = {}
        for kind, accepted in MSGTYPES.items():
            if kind in overrides:
                topic = overrides[kind]
                if topic not in self.types:
                    raise InputError(f"{self.path}: no topic {topic!r} for {kind}; topics there: "
                                     f"{self.describe_topics()}")
                if self.types[topic] not in accepted:
                    raise InputError(f"{self.path}: topic {topic!r} is {self.types[topic]}, "
                                     f"not {' or '.join(accepted)} as {kind} needs")
                streams[kind] = topic
                continue
            candidates = [t for t, m in self.types.items() if m in accepted and t not in overrides.values()]
            names = DEFAULT_NAMES[kind]
            if kind == "odom":
                candidates = [t for t in candidates if not _last(t).startswith(DEFAULT_NAMES["ground_truth"])]
            elif kind in ("ground_truth", "tf", "tf_static"):
                candidates = [t for t in candidates if _last(t) in names]
            if len(candidates) > 1:
                # the first default name that exactly one topic ends in
                preferred = next((m for name in names if len(m := [t for t in candidates if _last(t) == name]) == 1),
                                 None)
                if preferred is None:
                    raise InputError(f"{self.path}: {kind} could be any of {', '.join(candidates)}; "
                                     f"choose one (--{kind.replace('_', '-')}-topic)")
                candidates = preferred
            if candidates:
                streams[kind] = candidates[0]
        return streams

    def require(self, *kinds: str) -> None:
        """Raise InputError naming the topics there are when a kind has no topic."""
        for kind in kinds:
            if kind == "odom" and ("odom" in self.streams or "tf" in self.streams):
                continue
            if kind not in self.streams:
                raise InputError(f"{self.path}: no {' or '.join(MSGTYPES[kind])} topic for {kind}; "
                                 f"topics there: {self.describe_topics()}")

    # --- static transforms ----------------------------------------------------------------------------

    def _read_static(self) -> dict[str, tuple[str, np.ndarray]]:
        """child frame -> (parent frame, child_in_parent 4×4), from every /tf_static message."""
        tree: dict[str, tuple[str, np.ndarray]] = {}
        if "tf_static" not in self.streams:
            return tree
        for kind, _, msg, _ in self._decoded(["tf_static"]):
            assert kind == "tf_static"
            for tf in msg.transforms:
                tree[tf.child_frame_id.lstrip("/")] = (tf.header.frame_id.lstrip("/"),
                                                      _matrix(tf.transform.translation, tf.transform.rotation))
        return tree

    def frame_in_base(self, frame: str) -> np.ndarray:
        """4×4 pose of ``frame`` in ``base_frame_id`` from the static transforms.

        Raises InputError when no chain of static transforms joins the two frames.
        """
        frame = frame.lstrip("/")

        def to_root(f):
            chain, pose = [f], np.eye(4)
            while f in self.static:
                parent, f_in_parent = self.static[f]
                pose = f_in_parent @ pose
                f = parent
                chain.append(f)
                if len(chain) > 64:
                    raise InputError(f"{self.path}: /tf_static has a cycle through {f!r}")
            return chain, pose

        chain_f, f_in_root = to_root(frame)
        chain_b, b_in_root = to_root(self.base_frame_id)
        if chain_f[-1] != chain_b[-1]:
            known = ", ".join(f"{p}->{c}" for c, (p, _) in self.static.items()) or "none"
            raise InputError(f"{self.path}: no static transform joins {self.base_frame_id!r} and {frame!r} "
                             f"(static transforms: {known})")
        return invert(b_in_root) @ f_in_root

    def laser_in_base(self, frame: str) -> np.ndarray:
        """Planar pose (3,) [m, rad] of the laser frame in base_link."""
        return se2_from_transform(self.frame_in_base(frame))

    def camera_in_base(self, frame: str) -> np.ndarray:
        """``(x, y, z, roll, pitch, yaw)`` [m, rad] of the camera frame in base_link."""
        return xyzrpy_from_transform(self.frame_in_base(frame))

    # --- reading --------------------------------------------------------------------------------------

    def _decoded(self, kinds: Iterable[str]):
        """Yield ``(kind, receive_ns, message, msgtype)`` in receive-time order; errors name the message index."""
        by_topic = {self.streams[k]: k for k in kinds if k in self.streams}
        conns = [c for t in by_topic for c in self._conns[t]]
        if not conns:
            return
        index = 0
        topic = "?"
        try:
            for conn, t_ns, raw in self._reader.messages(connections=conns):
                topic = conn.topic
                msg = self._reader.deserialize(raw, conn.msgtype)
                index += 1
                yield by_topic[topic], t_ns, msg, conn.msgtype
        except (InputError, FormatError):
            raise
        except Exception as exc:  # a corrupt chunk or message surfaces as many exception types
            raise FormatError(f"{self.path}: corrupt or truncated at message {index + 1} of the selected topics "
                              f"(last topic {topic}): {_one_line(exc)}") from None

    def events(self, kinds: Iterable[str] = EVENT_KINDS, window: float = 1.0,
               stats: ReadStats | None = None) -> Iterator[Event]:
        """Stream events of ``kinds``, sorted by stamp within ``window`` [s], equal stamps in :data:`_RANK` order.

        ``odom`` comes from the odom topic, or else from the ``odom_frame_id → base_frame_id`` chain in
        ``/tf`` (one event per tf message that moves it). Messages that cannot be converted (a NaN
        pose, an unsupported image encoding) raise FormatError naming the topic and stamp.
        """
        kinds = [k for k in EVENT_KINDS if k in set(kinds)]
        stats = stats if stats is not None else ReadStats()
        read = [k for k in kinds if k in self.streams]
        tf_odom = "odom" in kinds and "odom" not in self.streams and "tf" in self.streams
        if tf_odom:
            read.append("tf")
        chain = _TfChain(self.odom_frame_id, self.base_frame_id, self.static)
        heap: list = []
        seq = 0
        newest = -math.inf
        last_out = -math.inf
        for kind, t_ns, msg, msgtype in self._decoded(read):
            stats.messages[kind] = stats.messages.get(kind, 0) + 1
            if kind == "tf":
                event = chain.update(msg, t_ns)
            else:
                event = self._event(kind, t_ns, msg, msgtype)
            if event is None:
                continue
            if event.stamp < last_out:
                stats.late += 1
                continue
            if event.stamp < newest:
                stats.reordered += 1
            newest = max(newest, event.stamp)
            heapq.heappush(heap, (event.stamp, _RANK[type(event)], seq, event))
            seq += 1
            while heap and heap[0][0] <= newest - window:
                last_out, _, _, out = heapq.heappop(heap)
                yield out
        while heap:
            last_out, _, _, out = heapq.heappop(heap)
            yield out
        if stats.late:
            warnings.warn(f"{self.path}: {stats.late} messages more than {window} s out of order were dropped",
                          stacklevel=2)

    def _event(self, kind: str, t_ns: int, msg, msgtype: str) -> Event:
        stamp = _stamp(msg.header, t_ns)
        try:
            if kind == "scan":
                values = (msg.angle_min, msg.angle_increment, msg.range_min, msg.range_max)
                if not all(math.isfinite(v) for v in values):
                    raise ValueError("non-finite beam geometry")
                return Scan(stamp, np.asarray(msg.ranges, np.float32), float(msg.angle_min),
                            float(msg.angle_increment), float(msg.range_min), float(msg.range_max),
                            msg.header.frame_id.lstrip("/"))
            if kind in ("odom", "ground_truth"):
                pose = _planar(msg.pose.pose.position, msg.pose.pose.orientation)
                if not np.all(np.isfinite(pose)):
                    raise ValueError("non-finite pose")
                return Odom(stamp, pose) if kind == "odom" else GroundTruth(stamp, pose)
            if kind == "image":
                return Image(stamp, _decode_image(msg, msgtype), msg.header.frame_id.lstrip("/"))
            if kind == "camera_info":
                return _camera(msg, stamp)
            return Fixes(stamp, _fixes(msg, msgtype), msg.header.frame_id.lstrip("/"))
        except ValueError as exc:
            raise FormatError(f"{self.path}: {self.streams[kind]} message at t={stamp:.6f}: {exc}") from None

    def replay(self, kinds: Iterable[str] = EVENT_KINDS, window: float = 1.0, max_speed: float = 2.0,
               max_turn: float = 2.0 * math.pi, stats: ReadStats | None = None) -> Iterator[Event]:
        """Like :meth:`events`, but each :class:`Scan` carries ``base_in_odom`` at its stamp.

        :class:`Odom` events come out too when ``kinds`` has ``odom``, each after the scans before it.

        Odometry at a scan stamp is interpolated between the two odometry messages around it, as a tf
        lookup does, unless the step between them is a jump (faster than ``max_speed`` [m/s] or
        ``max_turn`` [rad/s]); then the message nearest in time is used (:attr:`ReadStats.odom_jumps`).
        Scans outside the odometry's time span are dropped (:attr:`ReadStats.scans_without_odom`).
        Events keep their order; they are held back until the odometry after a pending scan arrives.
        """
        self.require("scan", "odom")
        stats = stats if stats is not None else ReadStats()
        kinds = set(kinds)
        keep_odom = "odom" in kinds
        prev: Odom | None = None
        pending: list[Event] = []
        for event in self.events(kinds | {"scan", "odom"}, window, stats):
            if isinstance(event, Odom):
                # what is older than this odometry, then the odometry, then what has its stamp
                before = [h for h in pending if h.stamp < event.stamp]
                for held in before + [event] + pending[len(before):]:
                    if held is event:
                        if keep_odom:
                            yield event
                    elif not isinstance(held, Scan):
                        yield held
                    elif (out := self._at_odom(held, prev, event, max_speed, max_turn, stats)) is not None:
                        yield out
                pending = []
                prev = event
            elif isinstance(event, Scan) or pending:
                pending.append(event)
            else:
                yield event
        for held in pending:
            if not isinstance(held, Scan):
                yield held
            elif prev is not None and held.stamp == prev.stamp:
                yield replace(held, base_in_odom=prev.base_in_odom.copy())
            else:
                stats.scans_without_odom += 1

    @staticmethod
    def _at_odom(scan: Scan, a: Odom | None, b: Odom, max_speed: float, max_turn: float,
                 stats: ReadStats) -> Scan | None:
        if a is None:  # before the first odometry: only an odometry message at the same stamp will do
            if b.stamp == scan.stamp:
                return replace(scan, base_in_odom=b.base_in_odom.copy())
            stats.scans_without_odom += 1
            return None
        dt = b.stamp - a.stamp
        step = b.base_in_odom - a.base_in_odom
        turn = float(wrap_angle(step[2]))
        dist = math.hypot(step[0], step[1])
        if dt <= 0 or scan.stamp == b.stamp:
            return replace(scan, base_in_odom=b.base_in_odom.copy())
        if scan.stamp == a.stamp:  # the message's own pose, not a + 0·step re-wrapped
            return replace(scan, base_in_odom=a.base_in_odom.copy())
        if dist > max_speed * dt or abs(turn) > max_turn * dt:
            stats.odom_jumps += 1
            near = a if scan.stamp - a.stamp <= b.stamp - scan.stamp else b
            return replace(scan, base_in_odom=near.base_in_odom.copy())
        f = (scan.stamp - a.stamp) / dt
        pose = a.base_in_odom + f * np.array([step[0], step[1], turn])
        if not -math.pi <= pose[2] < math.pi:
            pose[2] = wrap_angle(pose[2])
        return replace(scan, base_in_odom=pose)


class _TfChain:
    """The latest ``odom → … → base_link`` chain from dynamic tf, static links filled from /tf_static."""

    def __init__(self, odom_frame: str, base_frame: str, static: dict):
        self.odom, self.base = odom_frame, base_frame
        self.links: dict[str, tuple[str, np.ndarray]] = dict(static)

    def update(self, msg, t_ns: int) -> Odom | None:
        stamp = None
        for tf in msg.transforms:
            self.links[tf.child_frame_id.lstrip("/")] = (tf.header.frame_id.lstrip("/"),
                                                        _matrix(tf.transform.translation, tf.transform.rotation))
            stamp = _stamp(tf.header, t_ns)
        pose, f = np.eye(4), self.base
        for _ in range(64):
            if f == self.odom:
                return Odom(stamp, se2_from_transform(pose))
            if f not in self.links:
                return None
            parent, f_in_parent = self.links[f]
            pose = f_in_parent @ pose
            f = parent
        return None


def _ros1_truncation(path: Path) -> str:
    """``; truncated: ...`` when a ROS 1 bag's header points past the end of the file, else ``""``."""
    if not path.is_file():
        return ""
    with open(path, "rb") as fh:
        head = fh.read(4096)
    magic = b"#ROSBAG V2.0\n"
    key = b"index_pos="
    if not head.startswith(magic) or key not in head:
        return ""
    at = head.index(key) + len(key)
    index_pos = int.from_bytes(head[at:at + 8], "little")
    size = path.stat().st_size
    if index_pos >= size:
        return f"; truncated: the bag header puts the index at byte {index_pos} but the file ends at byte {size}"
    return ""


def _last(topic: str) -> str:
    return topic.rstrip("/").rsplit("/", 1)[-1]


def _one_line(exc: Exception) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) < 300 else text[:297] + "..."


@functools.cache
def fallback_typestore():
    """ROS 2 Humble types plus :data:`EXTRA_MSG_DEFINITIONS`, for bags without embedded definitions."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    for name, text in EXTRA_MSG_DEFINITIONS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


#: File suffixes read as recordings (a folder with ``metadata.yaml`` is a ROS 2 bag too).
SUFFIXES = (".bag", ".mcap", ".db3")


def is_recording(path: str | Path) -> bool:
    """True for a ``.bag``/``.mcap``/``.db3`` file or a ROS 2 bag folder."""
    path = Path(path)
    return path.suffix in SUFFIXES or (path.is_dir() and (path / "metadata.yaml").is_file())


@dataclass(frozen=True, eq=False)
class LaserLog:
    """The scans of a recording with the odometry at each, as arrays (what SLAM needs).

    Attributes
    ----------
    path : Path
    scan_times : ndarray, shape (N,)
        Scan ``header.stamp`` [s], non-decreasing.
    ranges : ndarray of float32, shape (N, B)
        Ranges [m] as recorded; scans with fewer than B beams are padded with 0.
    angles : ndarray, shape (N, B)
        Beam angles of each scan [rad]: ``angle_min + i * angle_increment`` (padding continues the step;
        :func:`tagloc.io.laser.scan_angles`).
    valid : ndarray of bool, shape (N, B)
        Readings within ``[range_min, range_max]``; padding is invalid.
    odom_poses : ndarray, shape (N, 3)
        base_link in odom at each scan (:meth:`Recording.replay`) [m, rad].
    beams : ndarray of int, shape (N,)
        Beams in each scan (the rest of its row is padding).
    laser_in_base : ndarray, shape (3,)
        From ``/tf_static`` [m, rad].
    stats : ReadStats
    """

    path: Path
    scan_times: np.ndarray
    ranges: np.ndarray
    angles: np.ndarray
    valid: np.ndarray
    beams: np.ndarray
    odom_poses: np.ndarray
    laser_in_base: np.ndarray
    stats: ReadStats

    @property
    def duration(self) -> float:
        """Time span of the scans [s]."""
        return float(self.scan_times[-1] - self.scan_times[0]) if len(self.scan_times) > 1 else 0.0

    def __len__(self) -> int:
        return len(self.scan_times)


def read_laser_log(path: str | Path, topics: Mapping[str, str] | None = None, **replay) -> LaserLog:
    """Read a recording's scans, each with its odometry, into a :class:`LaserLog`.

    ``replay`` goes to :meth:`Recording.replay` (``window``, ``max_speed``, ``max_turn``). Raises
    InputError when the recording has no scan or odometry topic, or scans from two laser frames.
    """
    stats = ReadStats()
    scans: list[Scan] = []
    with Recording(path, topics) as rec:
        rec.require("scan", "odom")
        scans = [s for s in rec.replay(["scan"], stats=stats, **replay) if isinstance(s, Scan)]
        if not scans:
            raise InputError(f"{rec.path}: no scan with odometry around it on {rec.streams['scan']}")
        frames = {s.frame_id for s in scans}
        if len(frames) != 1:
            raise InputError(f"{rec.path}: scans from several laser frames {sorted(frames)}")
        laser_in_base = rec.laser_in_base(frames.pop())
    width = max(len(s.ranges) for s in scans)
    ranges = np.zeros((len(scans), width), RANGE_DTYPE)
    valid = np.zeros((len(scans), width), bool)
    angles = scan_angles([s.angle_min for s in scans], [s.angle_increment for s in scans], width)
    for k, s in enumerate(scans):
        ranges[k, :len(s.ranges)] = s.ranges
        valid[k, :len(s.ranges)] = s.valid
    return LaserLog(path=Path(path), scan_times=np.array([s.stamp for s in scans]), ranges=ranges, angles=angles,
                    valid=valid, beams=np.array([len(s.ranges) for s in scans]),
                    odom_poses=np.array([s.base_in_odom for s in scans]), laser_in_base=laser_in_base,
                    stats=stats)
