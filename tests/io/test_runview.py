import math

import numpy as np
import pytest

from tagloc.io.runview import RunView, ellipse, scan_points_in_base
from tagloc.maps import OccupancyGrid
from tagloc.markers.database import Marker, MarkerDatabase
from tests.io.foxglove_client import collect, decoder

IMAGE = np.tile(np.arange(64, dtype=np.uint8) * 4, (48, 1))
CORNERS = np.array([[10.0, 5.0], [30.0, 5.5], [30.5, 25.0], [10.5, 24.5]])


def _grid():
    data = np.full((4, 6), -1, np.int8)
    data[1, 2] = 100
    data[2, :] = 0
    return OccupancyGrid(data, 0.5, (-1.0, -2.0, 0.0))


def _write(view):
    rng = np.random.default_rng(8380)
    view.map(10.0, _grid())
    view.markers(10.0, MarkerDatabase([Marker(0, 0.0, 0.0, 2.5), Marker(7, 3.0, 1.0, 2.5, yaw=0.5)]))
    particles = rng.normal(size=(5000, 3))
    for i in range(3):
        view.update(10.0 + i, [i, 0.5, 0.1 * i], np.diag([0.04, 0.01, 0.001]), particles=particles,
                    scan_points=[[1.0, 0.0], [0.0, 2.0]], odom_in_map=[0.1, 0.0, 0.0], base_in_odom=[i, 0.5, 0.0])
    view.ground_truth(11.0, [1.0, 0.5, 0.1])
    view.fix(11.5, "applied", [1.1, 0.5, 0.1])
    view.fix(12.0, "gated", [2.0, 0.6, 0.2])
    view.image(12.5, IMAGE, [(7, CORNERS)])


def _read(path):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    out = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((schema.name, message.log_time, decoded))
    return out


def test_run_mcap_reads_back(tmp_path):
    path = tmp_path / "run.mcap"
    with RunView(path, trajectory_period=1.5) as view:
        _write(view)
    assert not (tmp_path / "run.mcap.tmp").exists()
    got = _read(path)
    counts = {t: len(v) for t, v in got.items()}
    assert counts == {"/map": 1, "/markers": 1, "/estimate": 3, "/estimate/covariance": 3, "/particles": 3,
                      "/scan": 3, "/tf": 3, "/trajectory": 3, "/ground_truth": 1, "/fixes": 2,
                      "/camera/image": 1, "/camera/annotations": 1}
    schemas = {t: v[0][0] for t, v in got.items()}
    assert schemas["/map"] == "foxglove.Grid" and schemas["/scan"] == "foxglove.PointCloud"
    assert schemas["/particles"] == "foxglove.PosesInFrame" and schemas["/tf"] == "foxglove.FrameTransforms"
    assert schemas["/fixes"] == "foxglove.SceneUpdate" and schemas["/estimate"] == "foxglove.PoseInFrame"

    _, t, grid = got["/map"][0]
    assert t == 10_000_000_000 and grid.column_count == 6 and grid.cell_size.x == 0.5
    cells = np.frombuffer(grid.data, np.int8).reshape(4, 6)
    np.testing.assert_array_equal(cells, _grid().data)
    assert (grid.pose.position.x, grid.pose.position.y) == (-1.0, -2.0)

    _, t, est = got["/estimate"][2]
    assert t == 12_000_000_000 and est.frame_id == "map"
    assert est.pose.position.x == 2.0 and est.pose.orientation.z == pytest.approx(math.sin(0.1))
    # 5000 particles strided by 3 -> 1667 <= 2000
    assert len(got["/particles"][0][2].poses) == 1667
    # scan end points in map at the estimate (2, 0.5, 0.2)
    cloud = got["/scan"][2][2]
    xyz = np.frombuffer(cloud.data, np.float32).reshape(-1, 3)
    c, s = math.cos(0.2), math.sin(0.2)
    np.testing.assert_allclose(xyz[:, :2], [[2 + c, 0.5 + s], [2 - 2 * s, 0.5 + 2 * c]], atol=1e-6)
    # trajectory every 1.5 s of data (t = 10, 12) plus the final one at close
    assert [len(m[2].poses) for m in got["/trajectory"]] == [1, 3, 3]
    fix = got["/fixes"][1][2].entities[0]
    assert fix.metadata[0].value == "gated" and (fix.spheres[0].color.r, fix.spheres[0].color.g) == (1.0, 0.6)
    tf = got["/tf"][0][2].transforms
    assert [(x.parent_frame_id, x.child_frame_id) for x in tf] == [("map", "odom"), ("odom", "base_link")]
    markers = got["/markers"][0][2].entities
    assert [e.texts[0].text for e in markers] == ["0", "7"] and markers[1].cubes[0].pose.position.z == 2.5
    import cv2

    img = got["/camera/image"][0][2]
    assert img.format == "jpeg" and img.frame_id == "camera"
    decoded = cv2.imdecode(np.frombuffer(img.data, np.uint8), cv2.IMREAD_GRAYSCALE)
    assert np.abs(decoded.astype(int) - IMAGE).mean() < 3.0  # JPEG, quality 80
    notes = got["/camera/annotations"][0][2]
    np.testing.assert_array_equal([[p.x, p.y] for p in notes.points[0].points], CORNERS)
    assert notes.texts[0].text == "7" and got["/camera/annotations"][0][0] == "foxglove.ImageAnnotations"
    ring = got["/estimate/covariance"][0][2].entities[0].lines[0].points
    assert max(math.hypot(p.x - 0.0, p.y - 0.5) for p in ring) == pytest.approx(0.4)  # 2 sigma of 0.2 m


def test_ellipse_axes():
    pts = ellipse([1.0, 2.0, 0.0], [[0.09, 0, 0], [0, 0.01, 0], [0, 0, 1]], sigmas=1.0, n=4)
    np.testing.assert_allclose(sorted(np.hypot(*(pts - [1.0, 2.0]).T)), [0.1, 0.1, 0.3, 0.3])


def test_scan_points_in_base():
    pts = scan_points_in_base([1.0, 2.0, 9.0], [0.0, math.pi / 2, 0.0], np.array([True, True, False]),
                              [0.5, 0.0, math.pi])
    np.testing.assert_allclose(pts, [[-0.5, 0.0], [0.5, -2.0]], atol=1e-12)


def test_live_view_serves_real_messages():
    """Publish while a real WebSocket client is subscribed; decode what arrives with the advertised schema."""
    import threading

    view = RunView(port=0)
    try:
        stop = threading.Event()

        def publish():
            i = 0
            while not stop.is_set():
                view.update(100.0 + i, [1.5, -0.5, 0.25], np.eye(3) * 0.01)
                i += 1
                stop.wait(0.05)

        thread = threading.Thread(target=publish)
        thread.start()
        try:
            channels, got = collect(view.port, {"/estimate": 3})
        finally:
            stop.set()
            thread.join()
    finally:
        view.close()
    chan = channels["/estimate"]
    assert chan["encoding"] == "protobuf" and chan["schemaName"] == "foxglove.PoseInFrame"
    times = [t for t, _ in got["/estimate"]]
    assert times == sorted(times) and all(t % 1_000_000_000 == 0 and t >= 100_000_000_000 for t in times)
    est = decoder(chan)(got["/estimate"][-1][1])
    assert est.frame_id == "map" and (est.pose.position.x, est.pose.position.y) == (1.5, -0.5)
    assert est.pose.orientation.z == pytest.approx(math.sin(0.125))
    assert est.timestamp.seconds * 1_000_000_000 + est.timestamp.nanos == times[-1]


def test_live_view_resends_the_map_to_a_late_subscriber(tmp_path):
    """The file gets /map once; a client that subscribes later gets it re-sent, the file no second copy."""
    with RunView(tmp_path / "run.mcap", port=0) as view:
        view.map(5.0, _grid())
        channels, got = collect(view.port, {"/map": 1})
    assert got["/map"][0][0] == 5_000_000_000
    assert decoder(channels["/map"])(got["/map"][0][1]).column_count == 6
    assert len(_read(tmp_path / "run.mcap")["/map"]) == 1


def test_trajectory_is_capped_keeping_first_and_last_pose(tmp_path):
    with RunView(tmp_path / "t.mcap", max_trajectory=3, trajectory_period=100.0) as view:
        for i in range(8):
            view.update(float(i), [i, 0.0, 0.0], np.eye(3) * 0.01)
    traj = _read(tmp_path / "t.mcap")["/trajectory"]
    # one at the first update, one at close: 3 of the 8 poses, spread from the first to the last
    assert [[p.position.x for p in m[2].poses] for m in traj] == [[0.0], [0.0, 4.0, 7.0]]
