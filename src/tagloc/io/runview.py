"""A localization run as Foxglove channels: written to an MCAP file, served live over WebSocket, or both.

Built on ``foxglove-sdk``: one SDK context carries the channels, and each sink (``open_mcap``,
``start_server``) gets every message, so the file and the live view hold the same data. Messages use
Foxglove's well-known schemas (protobuf), stamped with the recording's time (log time = stamp):

========================  =====================  ==================================================
topic                     schema                 content
========================  =====================  ==================================================
``/map``                  foxglove.Grid          the occupancy grid (int8, -1 unknown, 0…100), once
``/scan``                 foxglove.PointCloud    the scan's returns in ``map`` at the estimate
``/particles``            foxglove.PosesInFrame  the particles, ≤ ``max_particles``, each ``particle_period``
``/estimate``             foxglove.PoseInFrame   the estimate (base_link in map)
``/estimate/covariance``  foxglove.SceneUpdate   its 2-σ position ellipse (a line loop)
``/trajectory``           foxglove.PosesInFrame  the estimates so far (≤ ``max_trajectory``), each ``trajectory_period``
``/ground_truth``         foxglove.PoseInFrame   ground truth, when known
``/markers``              foxglove.SceneUpdate   the marker database (cubes with ids), once
``/fixes``                foxglove.SceneUpdate   each fix at its pose, coloured by its fate
``/tf``                   foxglove.FrameTransforms  map→odom and odom→base_link
``/camera/image``         foxglove.CompressedImage  camera frames (JPEG), as often as the caller sends them
``/camera/annotations``   foxglove.ImageAnnotations  the detected markers' corners (line loops) and ids
========================  =====================  ==================================================
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np

from tagloc.errors import InputError
from tagloc.geometry import compose, transform_points

#: Colour (r, g, b) of a fix per fate.
FATE_COLORS = {"applied": (0.1, 0.8, 0.1), "not_triggered": (0.2, 0.4, 1.0), "gated": (1.0, 0.6, 0.0),
               "held": (0.8, 0.0, 0.8), "skipped": (0.6, 0.6, 0.6), "dropped": (1.0, 0.0, 0.0)}
#: Topic -> foxglove.channels class of its schema.
CHANNELS = {"/map": "GridChannel", "/scan": "PointCloudChannel", "/particles": "PosesInFrameChannel",
            "/estimate": "PoseInFrameChannel", "/estimate/covariance": "SceneUpdateChannel",
            "/trajectory": "PosesInFrameChannel", "/ground_truth": "PoseInFrameChannel",
            "/markers": "SceneUpdateChannel", "/fixes": "SceneUpdateChannel", "/tf": "FrameTransformsChannel",
            "/camera/image": "CompressedImageChannel", "/camera/annotations": "ImageAnnotationsChannel"}
TOPICS = tuple(CHANNELS)
#: Topics sent once per run: the live view re-sends their last message to each new subscriber.
LATCHED = ("/map", "/markers")
#: Wait [s] between a subscription and the re-sent message (the server registers the subscription
#: only after its callback returns).
RESEND_DELAY = 0.2


def _ns(stamp: float) -> int:
    return int(round(stamp * 1e9))


def _channels(context) -> dict:
    from foxglove import channels as ch

    return {topic: getattr(ch, cls)(topic, context=context) for topic, cls in CHANNELS.items()}


class Latch:
    """A ``foxglove.ServerListener`` that re-sends the last message of latched topics to each new subscriber.

    ``channels`` maps a topic to its channel in the server's context. :meth:`keep` stores a message
    (``log_time`` [ns]); :meth:`wait_for_subscriber` blocks until some client subscribes to a channel.
    """

    def __init__(self, channels: dict):
        from foxglove import ServerListener

        class _Listener(ServerListener):
            def on_subscribe(inner, client, channel) -> None:  # noqa: N805 (the SDK's callback)
                self._on_subscribe(channel.topic)

        self.listener = _Listener()
        self.channels = channels
        self._kept: dict[str, tuple] = {}
        self._lock = threading.Lock()
        self._timers: list[threading.Timer] = []
        self.subscribed = threading.Event()

    def keep(self, topic: str, message, log_time: int) -> None:
        with self._lock:
            self._kept[topic] = (message, log_time)

    def _on_subscribe(self, topic: str) -> None:
        self.subscribed.set()
        with self._lock:
            if topic not in self._kept:
                return
            timer = threading.Timer(RESEND_DELAY, self._resend, (topic,))
            self._timers.append(timer)
        timer.start()

    def _resend(self, topic: str) -> None:
        with self._lock:
            message, log_time = self._kept[topic]
        self.channels[topic].log(message, log_time=log_time)

    def stop(self) -> None:
        with self._lock:
            timers, self._timers = self._timers, []
        for timer in timers:
            timer.cancel()


def start_server(host: str, port: int, context, latch: Latch):
    """Foxglove's WebSocket server on ``host:port`` for ``context`` (``InputError`` if it cannot listen)."""
    import foxglove

    try:
        return foxglove.start_server(name="tagloc", host=host, port=port, context=context,
                                     server_listener=latch.listener)
    except Exception as exc:  # the SDK raises its own RuntimeError for a taken port or a bad address
        raise InputError(f"cannot serve the live view on {host}:{port}: {exc}") from None


class RunView:
    """The channels of one run (module docstring), written to ``mcap_path`` and/or served on ``port``.

    Parameters
    ----------
    mcap_path : str or Path, optional
        MCAP file to write (a temp file beside it, renamed on :meth:`close`).
    port : int, optional
        Serve Foxglove's WebSocket protocol on ``host:port`` (0 picks a free port; see :attr:`port`).
    host : str
        Interface to serve on; 127.0.0.1 by default (this machine only).
    max_particles : int
        Particles sent per update at most (evenly strided).
    particle_period : float
        Data time [s] between two ``/particles`` messages (each is up to ``max_particles`` poses).
    trajectory_period : float
        Data time [s] between two ``/trajectory`` messages.
    max_trajectory : int
        Poses per ``/trajectory`` message at most (evenly spread over the path, first and last kept).
    """

    def __init__(self, mcap_path: str | Path | None = None, port: int | None = None, host: str = "127.0.0.1",
                 max_particles: int = 2000, particle_period: float = 1.0, trajectory_period: float = 1.0,
                 max_trajectory: int = 2000):
        import foxglove

        if mcap_path is None and port is None:
            raise InputError("RunView needs an MCAP path, a port, or both")
        self._fg = foxglove
        self.max_particles = max_particles
        self.particle_period = particle_period
        self._last_particles = -math.inf
        self.trajectory_period = trajectory_period
        self.max_trajectory = max_trajectory
        self._path: list[np.ndarray] = []
        self._last_trajectory = -math.inf
        self._n_fixes = 0
        # One context per sink, so that what is re-sent to a new live subscriber stays out of the file.
        self._sinks: list[dict] = []
        self._contexts = []  # the SDK does not keep them alive
        self.mcap_path = None if mcap_path is None else Path(mcap_path)
        self._writer = None
        if self.mcap_path is not None:
            context = foxglove.Context()
            self._contexts.append(context)
            self._sinks.append(_channels(context))
            self._tmp = self.mcap_path.with_name(self.mcap_path.name + ".tmp")
            self._writer = foxglove.open_mcap(self._tmp, allow_overwrite=True, context=context)
        self._server = None
        if port is not None:
            context = foxglove.Context()
            self._contexts.append(context)
            channels = _channels(context)
            self._sinks.append(channels)
            self._latch = Latch(channels)
            self._server = start_server(host, port, context, self._latch)

    @property
    def port(self) -> int | None:
        """The port the live view listens on (None without one)."""
        return None if self._server is None else self._server.port

    def __enter__(self) -> RunView:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Send the final trajectory, finish the MCAP file (atomically) and stop the server."""
        if self._path:
            self._send_trajectory(self._path_stamp)
        if self._writer is not None:
            self._writer.close()
            self._tmp.replace(self.mcap_path)
            self._writer = None
        if self._server is not None:
            self._latch.stop()
            self._server.stop()
            self._server = None

    def _log(self, topic: str, message, stamp: float) -> None:
        ns = _ns(stamp)
        for channels in self._sinks:
            channels[topic].log(message, log_time=ns)
        if topic in LATCHED and self._server is not None:
            self._latch.keep(topic, message, ns)

    # --- message helpers ------------------------------------------------------------------------------

    def _time(self, stamp: float):
        ns = _ns(stamp)
        return self._fg.messages.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)

    def _parts(self, pose, z: float = 0.0):
        m = self._fg.messages
        x, y, yaw = (float(v) for v in pose)
        return m.Vector3(x=x, y=y, z=z), m.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))

    def _pose(self, pose, z: float = 0.0):
        position, orientation = self._parts(pose, z)
        return self._fg.messages.Pose(position=position, orientation=orientation)

    def _poses(self, poses) -> list:
        """Planar poses (N, 3) as foxglove Poses at z = 0 (the per-particle path, vectorized where it counts)."""
        m = self._fg.messages
        p = np.asarray(poses, float).reshape(-1, 3)
        half = 0.5 * p[:, 2]
        return [m.Pose(position=m.Vector3(x=x, y=y, z=0.0), orientation=m.Quaternion(x=0.0, y=0.0, z=qz, w=qw))
                for x, y, qz, qw in zip(p[:, 0].tolist(), p[:, 1].tolist(), np.sin(half).tolist(),
                                        np.cos(half).tolist(), strict=True)]

    # --- channels -------------------------------------------------------------------------------------

    def map(self, stamp: float, grid) -> None:
        """``/map``: the grid, row-major from its origin cell, one int8 per cell."""
        m = self._fg.messages
        self._log("/map", m.Grid(
            timestamp=self._time(stamp), frame_id="map", pose=self._pose(grid.origin),
            column_count=int(grid.width), cell_size=m.Vector2(x=grid.resolution, y=grid.resolution),
            row_stride=int(grid.width), cell_stride=1,
            fields=[m.PackedElementField(name="occupancy", offset=0, type=m.PackedElementFieldNumericType.Int8)],
            data=np.ascontiguousarray(grid.data, np.int8).tobytes()), stamp)

    def markers(self, stamp: float, database) -> None:
        """``/markers``: one cube (side = marker size, 1 cm thick) and one id label per marker."""
        m = self._fg.messages
        entities = []
        for mk in database:
            pose = self._pose((mk.x, mk.y, mk.yaw), z=mk.z)
            entities.append(m.SceneEntity(
                timestamp=self._time(stamp), frame_id="map", id=f"marker_{mk.id}",
                cubes=[m.CubePrimitive(pose=pose, size=m.Vector3(x=mk.size, y=mk.size, z=0.01),
                                       color=m.Color(r=0.1, g=0.1, b=0.1, a=1.0))],
                texts=[m.TextPrimitive(pose=pose, billboard=True, font_size=14.0, scale_invariant=True,
                                       color=m.Color(r=1.0, g=1.0, b=1.0, a=1.0), text=str(mk.id))]))
        self._log("/markers", m.SceneUpdate(entities=entities), stamp)

    def update(self, stamp: float, base_in_map, cov, particles=None, scan_points=None,
               odom_in_map=None, base_in_odom=None) -> None:
        """One filter update: ``/estimate``, ``/estimate/covariance``, ``/particles``, ``/scan``, ``/tf``.

        Parameters
        ----------
        base_in_map : (3,)
            The estimate [m, rad]. ``cov`` (3, 3) its covariance.
        particles : ndarray, shape (N, 3), optional
            Particles in map.
        scan_points : ndarray, shape (K, 2), optional
            The scan's returns in base_link [m]; sent in map at the estimate.
        odom_in_map, base_in_odom : (3,), optional
            The transforms a node broadcasts.
        """
        m = self._fg.messages
        t = self._time(stamp)
        self._log("/estimate", m.PoseInFrame(timestamp=t, frame_id="map", pose=self._pose(base_in_map)), stamp)
        self._log("/estimate/covariance", m.SceneUpdate(entities=[m.SceneEntity(
            timestamp=t, frame_id="map", id="covariance",
            lines=[m.LinePrimitive(type=m.LinePrimitiveLineType.LineLoop, thickness=2.0, scale_invariant=True,
                                   points=[m.Point3(x=float(x), y=float(y), z=0.0)
                                           for x, y in ellipse(base_in_map, cov)],
                                   color=m.Color(r=1.0, g=0.2, b=0.2, a=1.0))])]), stamp)
        if particles is not None and len(particles) and stamp - self._last_particles >= self.particle_period:
            self._last_particles = stamp
            step = max(1, math.ceil(len(particles) / self.max_particles))
            self._log("/particles", m.PosesInFrame(timestamp=t, frame_id="map", poses=self._poses(particles[::step])),
                      stamp)
        if scan_points is not None:
            self.scan(stamp, base_in_map, scan_points)
        if odom_in_map is not None and base_in_odom is not None:
            self.tf(stamp, odom_in_map, base_in_odom)
        self._path.append(np.asarray(base_in_map, float).copy())
        self._path_stamp = stamp
        if stamp - self._last_trajectory >= self.trajectory_period:
            self._send_trajectory(stamp)

    def localizer_update(self, stamp: float, localizer, base_in_odom, scan_points=None) -> None:
        """:meth:`update` with what a :class:`tagloc.localizer.Localizer` holds after a filter update.

        ``base_in_odom`` (3,) is the odometry of the scan; ``scan_points`` (K, 2) its returns in base_link [m].
        """
        odom_in_map = localizer.odom_in_map()
        self.update(stamp, compose(odom_in_map, base_in_odom), localizer.estimate().cov,
                    particles=localizer.particles, scan_points=scan_points, odom_in_map=odom_in_map,
                    base_in_odom=base_in_odom)

    def scan(self, stamp: float, base_in_map, scan_points) -> None:
        """``/scan``: the returns ``scan_points`` (K, 2) [m] in base_link, sent in map at ``base_in_map``."""
        m = self._fg.messages
        pts = transform_points(base_in_map, np.asarray(scan_points, float).reshape(-1, 2))
        xyz = np.column_stack([pts, np.zeros(len(pts))]).astype(np.float32)
        f32 = m.PackedElementFieldNumericType.Float32
        self._log("/scan", m.PointCloud(
            timestamp=self._time(stamp), frame_id="map", pose=self._pose((0.0, 0.0, 0.0)), point_stride=12,
            fields=[m.PackedElementField(name=n, offset=4 * i, type=f32) for i, n in enumerate("xyz")],
            data=xyz.tobytes()), stamp)

    def tf(self, stamp: float, odom_in_map, base_in_odom) -> None:
        """``/tf``: map→odom and odom→base_link [m, rad]."""
        t = self._time(stamp)
        self._log("/tf", self._fg.messages.FrameTransforms(transforms=[
            self._transform(t, "map", "odom", odom_in_map), self._transform(t, "odom", "base_link", base_in_odom),
        ]), stamp)

    def _transform(self, t, parent: str, child: str, pose):
        translation, rotation = self._parts(pose)
        return self._fg.messages.FrameTransform(timestamp=t, parent_frame_id=parent, child_frame_id=child,
                                                translation=translation, rotation=rotation)

    def _send_trajectory(self, stamp: float) -> None:
        m = self._fg.messages
        n = len(self._path)
        keep = np.unique(np.linspace(0, n - 1, min(n, self.max_trajectory)).round().astype(int))
        path = np.asarray(self._path)[keep]
        self._log("/trajectory", m.PosesInFrame(timestamp=self._time(stamp), frame_id="map", poses=self._poses(path)),
                  stamp)
        self._last_trajectory = stamp

    def ground_truth(self, stamp: float, base_in_map) -> None:
        """``/ground_truth``: base_link in map [m, rad]."""
        m = self._fg.messages
        self._log("/ground_truth", m.PoseInFrame(timestamp=self._time(stamp), frame_id="map",
                                                 pose=self._pose(base_in_map)), stamp)

    def fix(self, stamp: float, fate: str, base_in_map=None) -> None:
        """``/fixes``: a sphere at the fix's pose (or at the estimate when it had none), coloured by ``fate``."""
        if base_in_map is None:
            return
        m = self._fg.messages
        r, g, b = FATE_COLORS[fate]
        self._log("/fixes", m.SceneUpdate(entities=[m.SceneEntity(
            timestamp=self._time(stamp), frame_id="map", id=f"fix_{self._n_fixes}",
            metadata=[m.KeyValuePair(key="fate", value=fate)],
            spheres=[m.SpherePrimitive(pose=self._pose(base_in_map), size=m.Vector3(x=0.15, y=0.15, z=0.15),
                                       color=m.Color(r=r, g=g, b=b, a=1.0))])]), stamp)
        self._n_fixes += 1

    def image(self, stamp: float, image, markers=(), detector=None) -> None:
        """``/camera/image`` (JPEG) and ``/camera/annotations``: ``markers`` are ``(id, corners (4, 2) [px])``,
        or those a :class:`tagloc.markers.detection.MarkerDetector` ``detector`` finds in ``image``."""
        import cv2

        if detector is not None:
            markers = [(d.id, d.corners) for d in detector.detect(image)]
        m = self._fg.messages
        t = self._time(stamp)
        ok, jpeg = cv2.imencode(".jpg", np.asarray(image, np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 80])
        if not ok:
            raise InputError("cannot encode the camera image as JPEG")
        self._log("/camera/image", m.CompressedImage(timestamp=t, frame_id="camera", data=jpeg.tobytes(),
                                                     format="jpeg"), stamp)
        green = m.Color(r=0.1, g=0.9, b=0.1, a=1.0)
        self._log("/camera/annotations", m.ImageAnnotations(
            points=[m.PointsAnnotation(timestamp=t, type=m.PointsAnnotationType.LineLoop, thickness=2.0,
                                       outline_color=green,
                                       points=[m.Point2(x=float(x), y=float(y)) for x, y in np.asarray(c, float)])
                    for _, c in markers],
            texts=[m.TextAnnotation(timestamp=t, position=m.Point2(x=float(c[0][0]), y=float(c[0][1])),
                                    text=str(i), font_size=14.0, text_color=green) for i, c in markers]),
            stamp)


def serve_recording(path: str | Path, port: int = 8765, host: str = "127.0.0.1", speed: float = 1.0,
                    loop: bool = False, wait: bool = True, on_ready=None, stop: threading.Event | None = None,
                    progress: bool = False) -> int:
    """Serve an MCAP file (a ``run.mcap``) on Foxglove's WebSocket protocol, at ``speed`` × its own pace.

    Every channel of the file is advertised with its schema; messages go out with their log times,
    spaced as recorded (divided by ``speed``). The last message of each :data:`LATCHED` topic is
    re-sent to each new subscriber. With ``wait`` the playback starts when the first client
    subscribes; with ``loop`` it starts again at the end until ``stop`` is set. ``on_ready(port)`` is
    called once the server listens; ``progress`` shows a bar of the messages sent on stderr. Returns
    the number of messages sent.
    """
    import foxglove
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    path = Path(path)
    if not speed > 0 or not math.isfinite(speed):
        raise InputError(f"--speed {speed}: must be a positive number")
    stop = stop or threading.Event()
    try:
        with path.open("rb") as fh:
            summary = make_reader(fh).get_summary()
    except (OSError, McapError, ValueError) as exc:
        raise InputError(f"{path}: not a readable MCAP file ({exc})") from None
    if summary is None or not summary.channels:
        raise InputError(f"{path}: the MCAP file has no channels")
    context = foxglove.Context()
    channels = {}
    for cid, c in summary.channels.items():
        schema = summary.schemas.get(c.schema_id)
        channels[cid] = foxglove.Channel(
            c.topic, message_encoding=c.message_encoding, context=context,
            schema=None if schema is None else foxglove.Schema(name=schema.name, encoding=schema.encoding,
                                                               data=schema.data))
    latch = Latch({c.topic: channels[cid] for cid, c in summary.channels.items()})
    server = start_server(host, port, context, latch)
    sent = 0
    try:
        if on_ready is not None:
            on_ready(server.port)
        while wait and not latch.subscribed.wait(0.1):
            if stop.is_set():
                return sent
        from tqdm import tqdm

        total = summary.statistics.message_count if summary.statistics is not None else None
        bar = tqdm(total=total, unit="msg", desc="view", disable=not progress, mininterval=0.5)
        while not stop.is_set():
            bar.reset()
            with path.open("rb") as fh:
                wall0 = t0 = None
                for _, channel, message in make_reader(fh).iter_messages(log_time_order=True):
                    if wall0 is None:
                        wall0, t0 = time.monotonic(), message.log_time
                    lag = wall0 + (message.log_time - t0) * 1e-9 / speed - time.monotonic()
                    if lag > 0 and stop.wait(lag):
                        return sent
                    channels[channel.id].log(message.data, log_time=message.log_time)
                    if channel.topic in LATCHED:
                        latch.keep(channel.topic, message.data, message.log_time)
                    sent += 1
                    bar.update(1)
            if not loop:
                break
        bar.close()
    finally:
        latch.stop()
        server.stop()
    return sent


def ellipse(pose, cov, sigmas: float = 2.0, n: int = 36) -> np.ndarray:
    """Points (n, 2) [m] of the ``sigmas``-σ ellipse of the (x, y) block of ``cov`` around ``pose``."""
    c = np.asarray(cov, float)[:2, :2]
    vals, vecs = np.linalg.eigh(0.5 * (c + c.T))
    radii = sigmas * np.sqrt(np.clip(vals, 0.0, None))
    a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    unit = np.column_stack([np.cos(a), np.sin(a)]) * radii
    return np.asarray(pose, float)[:2] + unit @ vecs.T


def scan_points_in_base(ranges, angles, valid, laser_in_base) -> np.ndarray:
    """Returns (K, 2) [m] of a scan in base_link: the valid beams' end points."""
    r = np.asarray(ranges, float)[valid]
    a = np.asarray(angles, float)[valid]
    laser = np.column_stack([r * np.cos(a), r * np.sin(a)])
    return transform_points(laser_in_base, laser) if len(laser) else laser

