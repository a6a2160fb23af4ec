import gc
import math
import os
import re
import shutil
import warnings

import numpy as np
import pytest

from tagloc.errors import FormatError, InputError
from tagloc.geometry import transform_from_se2, transform_from_xyzrpy
from tagloc.io import read_carmen
from tagloc.io.bagwriter import RecordingWriter, header, pose
from tagloc.io.recordings import CameraInfo, Fixes, GroundTruth, Image, Odom, ReadStats, Recording, Scan
from tagloc.markers.camera import CameraModel
from tests.conftest import shared_path

INTEL_BAG = ("datasets", "intel-lab", "intel.sort.bag")
CLINIC_BAG = ("datasets", "fr-clinic", "fr-clinic_robotlaser.sort.bag")


def test_intel_bag_scans_bit_identical_to_carmen_log():
    log = read_carmen(shared_path("datasets", "intel-lab", "intel.clf.bz2"))
    stamps, ranges, odom = [], [], 0
    with Recording(shared_path(*INTEL_BAG)) as rec:
        assert rec.streams == {"scan": "/scan", "odom": "/odom", "tf": "/tf", "tf_static": "/tf_static"}
        np.testing.assert_array_equal(rec.laser_in_base("laser"), [0.0, 0.0, 0.0])
        stats = ReadStats()
        for e in rec.events(["scan", "odom"], stats=stats):
            if isinstance(e, Scan):
                stamps.append(e.stamp)
                ranges.append(e.ranges)
                assert e.frame_id == "laser" and len(e.ranges) == 180
            else:
                odom += 1
    # PROVENANCE.md: the scan stamped t has the ranges of the FLASER line with ipc_timestamp t (float32 of the text)
    assert len(stamps) == len(log) == 13631 and odom == 26915
    np.testing.assert_array_equal(np.array(stamps), log.scan_times)  # the integer nanoseconds, correctly rounded
    np.testing.assert_array_equal(np.array(ranges), log.ranges)
    assert stats.reordered == 0 and stats.late == 0


def test_intel_bag_angles_and_odometry_at_scans():
    with Recording(shared_path(*INTEL_BAG)) as rec:
        stats = ReadStats()
        first = None
        n = 0
        for e in rec.replay(["scan"], stats=stats):
            n += 1
            first = first or e
    # angle_increment = pi/179 in the bag, not the GMapping 1 degree (PROVENANCE.md)
    np.testing.assert_allclose(first.angles[[0, -1]], [-math.pi / 2, math.pi / 2], atol=1e-6)
    # the first scan is 0.25 ms after the first /odom, at pose (0, 0, -0.002458)
    np.testing.assert_allclose(first.base_in_odom, [0.0, 0.0, -0.002458], atol=1e-6)
    # only the last scan (976055548.633890, after the last /odom) lacks odometry after it ... or equal stamps
    assert n + stats.scans_without_odom == 13631 and stats.scans_without_odom <= 1
    assert stats.odom_jumps > 0  # the ipc clock's backward runs make /odom jump


def test_fr_clinic_bag_beam_geometry_varies():
    counts = {}
    with Recording(shared_path(*CLINIC_BAG)) as rec:
        np.testing.assert_allclose(rec.laser_in_base("laser"), [0.22, 0.0, 0.0], atol=1e-12)
        for e in rec.replay(["scan"]):
            key = (round(math.degrees(e.angle_min), 2), len(e.ranges))
            counts[key] = counts.get(key, 0) + 1
            np.testing.assert_allclose(e.angles[1] - e.angles[0], 0.017453, atol=1e-6)
    # the table in PROVENANCE.md
    assert counts == {(-90.0, 181): 1748, (-89.75, 180): 1709, (-89.5, 180): 1725, (-89.25, 180): 1735}


def _write_everything(path, fmt):
    """A short recording with one of each message kind tagloc reads; returns what was written."""
    rng = np.random.default_rng(8380)
    cam = CameraModel(width=64, height=48, K=[[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]], dist=[0.1, 0, 0, 0, 0])
    laser_in_base = transform_from_se2([0.2, 0.0, 0.1], z=0.3)
    camera_in_base = transform_from_xyzrpy(0.05, 0.0, 0.4, math.pi, 0.0, -math.pi / 2)
    marker = transform_from_xyzrpy(0.1, -0.2, 2.1, 0.0, 0.0, 0.7)
    gray = rng.integers(0, 255, (48, 64), dtype=np.uint8)
    color = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    ranges = rng.uniform(0.1, 5.0, (5, 90)).astype(np.float32)
    poses = np.array([[0.1 * i, 0.0, 0.05 * i] for i in range(6)])
    with RecordingWriter(path, fmt) as w:
        w.tf(0.0, [("base_link", "laser", laser_in_base), ("base_link", "camera", camera_in_base)],
             topic="/tf_static")
        for i in range(6):
            w.odom(1.0 + i, poses[i])
            w.odom(1.0 + i, poses[i] + [1, 2, 0], topic="/base_pose_ground_truth", frame_id="map")
        for i in range(5):
            w.scan(1.5 + i, ranges[i], -1.5, 0.033, 0.05, 4.0)
        w.camera_info(1.2, cam)
        w.image(1.3, gray)
        w.compressed_image(1.4, color)
        w.fiducials(2.1, [(7, marker)])
        w.alvar(2.2, [(3, marker)], topic="/ar_pose_marker")
    return dict(cam=cam, laser_in_base=laser_in_base, camera_in_base=camera_in_base, marker=marker, gray=gray,
                color=color, ranges=ranges, poses=poses)


@pytest.mark.parametrize("fmt", ["ros1", "ros2-sqlite3", "ros2-mcap"])
def test_every_kind_reads_back(tmp_path, fmt):
    path = tmp_path / ("run.bag" if fmt == "ros1" else "run")
    w = _write_everything(path, fmt)
    _check_everything(Recording(path), w, alvar=False)
    _check_everything(Recording(path, topics={"fiducials": "/ar_pose_marker",
                                              "image": "/camera/image_raw/compressed"}), w, alvar=True)


def test_bare_mcap_file_reads(tmp_path):
    w = _write_everything(tmp_path / "run", "ros2-mcap")
    (mcap,) = (tmp_path / "run").glob("*.mcap")
    _check_everything(Recording(mcap, topics={"fiducials": "/fiducial_transforms"}), w, alvar=False)


def _check_everything(rec, w, alvar):
    with rec:
        np.testing.assert_allclose(rec.laser_in_base("laser"), [0.2, 0.0, 0.1], atol=1e-12)
        np.testing.assert_allclose(rec.frame_in_base("camera"), w["camera_in_base"], atol=1e-12)
        events = list(rec.replay())
    scans = [e for e in events if isinstance(e, Scan)]
    assert [e.stamp for e in events] == sorted(e.stamp for e in events)
    assert len(scans) == 5
    for i, s in enumerate(scans):
        np.testing.assert_array_equal(s.ranges, w["ranges"][i])
        # half-way between odometry i and i + 1
        np.testing.assert_allclose(s.base_in_odom, (w["poses"][i] + w["poses"][i + 1]) / 2, atol=1e-12)
        assert s.angle_min == np.float32(-1.5) and s.angle_increment == np.float32(0.033)
        assert s.valid.sum() == np.count_nonzero(w["ranges"][i] <= 4.0)
    (info,) = [e for e in events if isinstance(e, CameraInfo)]
    np.testing.assert_array_equal(info.k, w["cam"].K)
    np.testing.assert_array_equal(info.d, w["cam"].dist)
    assert (info.width, info.height, info.frame_id, info.distortion_model) == (64, 48, "camera", "plumb_bob")
    (image,) = [e for e in events if isinstance(e, Image)]  # image_raw unless the compressed one is chosen
    np.testing.assert_array_equal(image.image, w["color"] if alvar else w["gray"])
    (fix,) = [e for e in events if isinstance(e, Fixes)]
    assert fix.stamp == (2.2 if alvar else 2.1)
    assert fix.observations[0][0] == (3 if alvar else 7)
    np.testing.assert_allclose(fix.observations[0][1], w["marker"], atol=1e-12)
    truth = [e for e in events if isinstance(e, GroundTruth)]
    assert len(truth) == 6
    np.testing.assert_allclose(truth[2].base_in_map, w["poses"][2] + [1, 2, 0], atol=1e-12)
    odom = [e for e in events if isinstance(e, Odom)]
    np.testing.assert_allclose([o.base_in_odom for o in odom], w["poses"], atol=1e-12)


def test_odometry_from_tf_chain(tmp_path):
    path = tmp_path / "tf.bag"
    with RecordingWriter(path, "ros1") as w:
        w.tf(0.0, [("base_footprint", "base_link", transform_from_se2([0.0, 0.0, 0.5]))], topic="/tf_static")
        for i in range(3):
            w.tf(float(i), [("odom", "base_footprint", transform_from_se2([i, 0.0, 0.0]))])
    with Recording(path) as rec:
        odom = list(rec.events(["odom"]))
    assert [o.stamp for o in odom] == [0.0, 1.0, 2.0]
    np.testing.assert_allclose(odom[2].base_in_odom, [2.0, 0.0, 0.5], atol=1e-12)


def test_out_of_order_stamps_sorted_within_window_late_dropped(tmp_path):
    path = tmp_path / "shuffled.bag"
    # 1.1 is put back in order within a 0.5 s window; 0.2 comes after 1.3 was handed out: dropped
    stamps = [1.0, 1.2, 1.1, 1.3, 1.4, 1.6, 1.8, 0.2, 1.9]
    with RecordingWriter(path, "ros1") as w:
        for i, t in enumerate(stamps):
            # the header stamp is out of order; the receive time (bag order) is not
            w.write("/odom", "nav_msgs/msg/Odometry", 10.0 + i,
                    {"header": {"stamp": {"sec": int(t), "nanosec": round((t % 1) * 1e9)}, "frame_id": "odom"},
                     "pose": {"pose": pose([t, 0.0, 0.0])}})
    stats = ReadStats()
    with Recording(path) as rec, pytest.warns(UserWarning, match="1 messages more than 0.5 s out of order"):
        out = [e.stamp for e in rec.events(["odom"], window=0.5, stats=stats)]
    np.testing.assert_allclose(out, [1.0, 1.1, 1.2, 1.3, 1.4, 1.6, 1.8, 1.9])
    assert (stats.reordered, stats.late) == (1, 1)


def test_missing_topic_lists_the_topics(tmp_path):
    path = tmp_path / "odom.bag"
    with RecordingWriter(path, "ros1") as w:
        w.odom(1.0, [0, 0, 0])
    with Recording(path) as rec, pytest.raises(InputError, match=r"no .*LaserScan topic for scan; topics there: "
                                               r"/odom \(nav_msgs/msg/Odometry, 1 msgs\)"):
        rec.require("scan")
    with pytest.raises(InputError, match=r"no topic '/laser' for scan; topics there: /odom"):
        Recording(path, topics={"scan": "/laser"})
    path = tmp_path / "two.bag"
    with RecordingWriter(path, "ros1") as w:
        w.scan(1.0, [1.0], 0.0, 0.1, 0.1, 5.0, topic="/front_laser")
        w.scan(1.0, [2.0], 0.0, 0.1, 0.1, 5.0, topic="/rear_laser")
    with pytest.raises(InputError, match=r"scan could be any of /front_laser, /rear_laser; choose one \(--scan-topic"):
        Recording(path)
    with Recording(path, topics={"scan": "/rear_laser"}) as rec:
        assert [e.ranges[0] for e in rec.events(["scan"])] == [2.0]


def test_truncated_bag_is_one_line_format_error(tmp_path):
    src = shared_path(*INTEL_BAG)
    path = tmp_path / "cut.bag"
    with open(src, "rb") as fh:
        path.write_bytes(fh.read(1_000_000))
    with pytest.raises(FormatError, match=r"truncated: the bag header puts the index at byte 3\d{6} "
                                          r"but the file ends at byte 1000000") as err:
        Recording(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_corrupt_chunk_names_the_message(tmp_path):
    path = tmp_path / "corrupt.bag"
    shutil.copy(shared_path(*INTEL_BAG), path)
    path.chmod(0o644)
    with open(path, "r+b") as fh:  # overwrite bytes inside a bz2 chunk in the middle of the file
        fh.seek(2_000_000)
        fh.write(b"\x00" * 64)
    with pytest.raises(FormatError, match=r"corrupt or truncated at message \d+ of the selected topics") as err:
        with Recording(path) as rec:
            list(rec.events(["scan", "odom"]))
    assert "\n" not in str(err.value)


def test_not_a_recording(tmp_path):
    path = tmp_path / "x.bag"
    path.write_bytes(b"this is not a bag\n")
    with pytest.raises(FormatError, match=r"x.bag: not a readable recording"):
        Recording(path)


def test_equal_stamps_odometry_first_whatever_the_topic_order(tmp_path):
    path = tmp_path / "same.bag"
    with RecordingWriter(path, "ros1") as w:  # the image and the scan are written before the odometry
        w.image(1.0, np.zeros((4, 4), np.uint8))
        w.scan(1.0, [1.0, 2.0], 0.0, 0.1, 0.1, 5.0)
        w.odom(1.0, [0.5, 0.0, 0.0])
        w.odom(2.0, [1.5, 0.0, 0.0])
    with Recording(path) as rec:
        kinds = [type(e).__name__ for e in rec.events(["image", "scan", "odom"])]
        replayed = list(rec.replay({"image", "scan", "odom"}))
    assert kinds == ["Odom", "Scan", "Image", "Odom"]
    assert [type(e).__name__ for e in replayed] == ["Odom", "Scan", "Image", "Odom"]
    np.testing.assert_array_equal(replayed[1].base_in_odom, [0.5, 0.0, 0.0])


def test_fr_clinic_bag_reads_as_its_carmen_log():
    """The bag and the ROBOTLASER1 log give SLAM the same arrays, bit for bit (one data model, tagloc.io.laser).

    The one exception is the odometry heading: the bag stores it as a quaternion, and for 607 of the 6,917
    poses the yaw read back is one bit (2.2e-16 rad) off the log's text.
    """
    from tagloc.io.recordings import read_laser_log

    bag = read_laser_log(shared_path(*CLINIC_BAG))
    clf = read_carmen(shared_path("datasets", "fr-clinic", "fr-clinic_robotlaser.clf.bz2"))
    assert len(bag) == len(clf) == 6917 and bag.stats.odom_jumps == 0
    np.testing.assert_array_equal(bag.scan_times, clf.scan_times)
    assert bag.ranges.dtype == clf.ranges.dtype == np.float32
    np.testing.assert_array_equal(bag.ranges, clf.ranges)  # float32 of the log's text, padding 0
    np.testing.assert_array_equal(bag.angles, clf.angles)  # from float32 start and step, padding continues it
    np.testing.assert_array_equal(bag.valid, clf.valid)  # 81.91 m no-returns out, 81.83 m readings in, padding out
    np.testing.assert_array_equal(bag.laser_in_base, clf.laser_in_base)  # [0.22, 0, 0]
    np.testing.assert_array_equal(bag.odom_poses[:, :2], clf.odom_poses[:, :2])
    heading = np.abs(bag.odom_poses[:, 2] - clf.odom_poses[:, 2])
    assert heading.max() <= 2.3e-16 and np.count_nonzero(heading) <= 700
    # four interleaved beam geometries, as in PROVENANCE.md
    starts, counts = np.unique(np.round(np.degrees(bag.angles[:, 0]), 2), return_counts=True)
    assert dict(zip(starts.tolist(), counts.tolist(), strict=True)) == {-90.0: 1748, -89.75: 1709, -89.5: 1725,
                                                                         -89.25: 1735}


def _open_fds(path) -> int:
    """How many of this process's file descriptors point at ``path``."""
    target = str(path.resolve())
    n = 0
    for fd in os.listdir("/proc/self/fd"):
        try:
            n += os.readlink(f"/proc/self/fd/{fd}") == target
        except OSError:  # closed meanwhile (the listing's own descriptor)
            pass
    return n


def test_a_recording_that_fails_to_open_closes_its_file(tmp_path):
    """Opened, then refused (a topic override that is not there): no file is left open."""
    _write_everything(tmp_path / "run", "ros2-mcap")
    (path,) = (tmp_path / "run").glob("*.mcap")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(InputError, match="no topic '/laser'") as err:
            Recording(path, topics={"scan": "/laser"})
        assert _open_fds(path) == 0  # while the traceback (and the half-made Recording) is still alive
        del err
        gc.collect()
    assert not [w for w in caught if issubclass(w.category, ResourceWarning)]
    with Recording(path) as rec:
        assert _open_fds(path) >= 1 and rec.static  # the check above can see an open file
    assert _open_fds(path) == 0


def test_a_damaged_mcap_that_fails_to_open_closes_its_file(tmp_path):
    """The fuzz case of docs/reliability.md: a flipped byte in a type name fails the static transforms at open."""
    _write_everything(tmp_path / "run", "ros2-mcap")
    (path,) = (tmp_path / "run").glob("*.mcap")
    raw = path.read_bytes()
    refused = 0
    for k in [m.start() for m in re.finditer(rb"TransformStamped", raw)]:
        path.write_bytes(raw[:k + 1] + b"2" + raw[k + 2:])  # T2ansformStamped
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                Recording(path).close()
            except FormatError as err:
                assert "at message 1 of the selected topics (last topic /tf_static)" in str(err)
                refused += 1
            assert _open_fds(path) == 0
            gc.collect()
        assert not [w for w in caught if issubclass(w.category, ResourceWarning)]
    assert refused >= 1


def test_odometry_read_back_as_the_log_gave_it(tmp_path):
    """Yaw from a planar quaternion is 2·atan2(z, w), a scan at an odometry stamp gets that message's pose
    untouched, stamps come back as the floats written, and interpolation stays in [-pi, pi)."""
    rng = np.random.default_rng(11)
    stamps = 1.2e9 + np.round(np.cumsum(rng.uniform(0.1, 1.0, 300)), 6)  # Unix times to the microsecond
    poses = np.round(np.c_[rng.uniform(-80, 80, (300, 2)), rng.uniform(-math.pi, math.pi, 300)], 6)
    path = tmp_path / "log.bag"
    with RecordingWriter(path, "ros1") as w:
        for t, (x, y, yaw) in zip(stamps, poses, strict=True):
            # as tf's createQuaternionMsgFromYaw makes it
            q = {"x": 0.0, "y": 0.0, "z": math.sin(0.5 * yaw), "w": math.cos(0.5 * yaw)}
            w.write("/odom", "nav_msgs/msg/Odometry", t, {
                "header": header(t, "odom"), "child_frame_id": "base_link",
                "pose": {"pose": {"position": {"x": x, "y": y, "z": 0.0}, "orientation": q}}})
            w.scan(t, [1.0, 2.0], -0.5, 0.5, 0.1, 5.0)
        w.scan(stamps[-2] + 1e-3, [1.0, 2.0], -0.5, 0.5, 0.1, 5.0)  # between the last two messages
    with Recording(path) as rec:
        scans = [e for e in rec.replay(["scan"]) if isinstance(e, Scan)]
    assert len(scans) == 301
    at_odom = scans[:-2] + scans[-1:]
    np.testing.assert_array_equal([s.stamp for s in at_odom], stamps)  # the header's ns, correctly rounded
    got = np.array([s.base_in_odom for s in at_odom])
    np.testing.assert_array_equal(got[:, :2], poses[:, :2])
    off = np.abs(got[:, 2] - poses[:, 2])
    assert off.max() <= 4.5e-16 and np.count_nonzero(off) <= 0.2 * len(off)  # the last bit at worst
    between = scans[-2].base_in_odom
    assert -math.pi <= between[2] < math.pi
    assert math.hypot(*(between[:2] - poses[-2, :2])) < math.hypot(*(poses[-1, :2] - poses[-2, :2]))
