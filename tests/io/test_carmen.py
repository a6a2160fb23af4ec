import bz2
import math

import numpy as np
import pytest

from tagloc.errors import FormatError
from tagloc.io import read_carmen
from tagloc.io.carmen import beam_angles
from tests.conftest import shared_path


def _flaser(ranges, pose, odom, stamp):
    vals = " ".join(f"{r:.2f}" for r in ranges)
    p = " ".join(f"{v:.6f}" for v in (*pose, *odom))
    return f"FLASER {len(ranges)} {vals} {p} {stamp:.6f} nohost 0.0\n"


def test_synthetic_log_sorted_offset_and_sentinel(tmp_path):
    path = tmp_path / "toy.clf"
    r = [1.0, 2.0, 81.83, 3.0]
    path.write_text(
        "# comment\n"
        "PARAM robot_frontlaser_offset 0.25 nohost 0\n"
        + _flaser(r, (1.25, 0, 0), (1, 0, 0), 10.5)
        + "ODOM 1 0 0 0 0 0 10.4 nohost 0.1\n"
        + "TRUEPOS 0 0 0 0 0 0 10.45 nohost 0\n"
        + _flaser([81.83] * 4, (0.25, 0, 0), (0, 0, 0), 10.0)
    )
    log = read_carmen(path)
    assert list(log.scan_times) == [10.0, 10.5]
    np.testing.assert_allclose(log.odom_poses[1], [1, 0, 0])
    assert log.frontlaser_offset == 0.25
    assert log.max_range == pytest.approx(81.83)
    assert log.valid.sum() == 3
    assert log.skipped == {"TRUEPOS": 1}
    assert len(log.odom) == 1


def test_log_without_odom_uses_flaser_pose(tmp_path):
    path = tmp_path / "csail.clf"
    path.write_text(_flaser([1, 2, 3], (0.5, 0.1, 0.2), (0.5, 0.1, 0.2), 1.0))
    log = read_carmen(path)
    assert len(log.odom) == 0
    np.testing.assert_allclose(log.odom_poses, [[0.5, 0.1, 0.2]])
    assert math.isinf(log.max_range)


def test_beam_angles_gmapping_convention():
    a = beam_angles(180)
    assert a[0] == pytest.approx(-math.pi / 2) and a[1] - a[0] == pytest.approx(math.pi / 180)
    assert beam_angles(361)[-1] == pytest.approx(math.pi / 2 + math.pi / 360 * 0)
    assert beam_angles(5, fov=math.radians(240))[-1] == pytest.approx(math.radians(120))


@pytest.mark.parametrize(
    "bad, message",
    [
        ("FLASER 4 1 2 3\n", "bad.clf:2: FLASER with 4 beams needs 14 fields, got 4"),
        ("ODOM 1 0 x 0 0 0 1 nohost 0\n", "bad.clf:2: ODOM x y theta ipc_timestamp: 'x' is not a number"),
        ("ODOM 1 0 0 0 0\n", "bad.clf:2: ODOM needs 9 fields, got 5"),
        ("FLASER four 1\n", "bad.clf:2: FLASER beam count 'four' is not an integer"),
        ("FLASER 1 1e39 0 0 0 0 0 0 2 nohost 0\n", "bad.clf:2: FLASER ranges: a reading beyond float32"),
    ],
)
def test_corrupt_line_names_line_number(tmp_path, bad, message):
    path = tmp_path / "bad.clf"
    path.write_text(_flaser([1, 2, 3, 4], (0, 0, 0), (0, 0, 0), 1.0) + bad)
    with pytest.raises(FormatError, match=message):
        read_carmen(path)


def test_truncated_bz2(tmp_path):
    path = tmp_path / "cut.clf.bz2"
    data = bz2.compress(("".join(_flaser([1, 2, 3], (0, 0, 0), (0, 0, 0), t) for t in range(200))).encode())
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(FormatError, match="truncated"):
        read_carmen(path)


def test_intel_log():
    log = read_carmen(shared_path("datasets", "intel-lab", "intel.clf.bz2"))
    assert log.ranges.shape == (13631, 180)
    assert len(log.odom) == 26915
    assert np.all(np.diff(log.scan_times) >= 0)
    assert log.max_range == pytest.approx(81.83)
    assert log.ranges[log.valid].max() == pytest.approx(26.37)
    assert log.duration == pytest.approx(2691.3, abs=0.1)
    np.testing.assert_array_equal(log.laser_poses, log.odom_poses)


def test_aces_log():
    log = read_carmen(shared_path("datasets", "aces", "aces.clf.bz2"))
    assert log.ranges.shape == (7374, 180)
    assert log.max_range == pytest.approx(50.0)
    assert log.ranges[log.valid].max() == pytest.approx(49.91)
    assert log.scan_times[0] == pytest.approx(70.29, abs=0.01)


def _robotlaser(ranges, start, robot, stamp, offset=0.22):
    x, y, th = robot
    laser = (x + offset * math.cos(th), y + offset * math.sin(th), th)
    vals = " ".join(f"{r:.3f}" for r in ranges)
    pose = " ".join(f"{v:.6f}" for v in (*laser, *robot))
    return (f"ROBOTLASER1 0 {start:.6f} 3.141593 0.017453 81.900000 0.010000 0 {len(ranges)} {vals} 0 {pose} "
            f"0 0 0 0 0 {stamp:.6f} nohost 0.0\n")


def test_robotlaser_lines_with_varying_geometry(tmp_path):
    path = tmp_path / "clinic.clf"
    path.write_text(_robotlaser([1, 2, 81.91], -1.570796, (0, 0, 0), 2.0)
                    + _robotlaser([3, 4], -1.566433, (1.0, 2.0, 0.5), 1.0))
    log = read_carmen(path)
    assert list(log.scan_times) == [1.0, 2.0]
    assert log.ranges.shape == log.angles.shape == (2, 3)
    np.testing.assert_allclose(log.angles[0, :2], [-1.566433, -1.566433 + 0.017453])
    np.testing.assert_allclose(log.angles[1], -1.570796 + 0.017453 * np.arange(3))
    np.testing.assert_array_equal(log.valid, [[True, True, False], [True, True, False]])  # padding, >= 81.9
    assert log.max_range == pytest.approx(81.9)
    assert log.frontlaser_offset == pytest.approx(0.22, abs=1e-6)
    np.testing.assert_allclose(log.odom_poses[0], [1.0, 2.0, 0.5])
    assert len(log.odom) == 0


def test_robotlaser_errors(tmp_path):
    path = tmp_path / "bad.clf"
    line = _robotlaser([1, 2], 0.0, (0, 0, 0), 1.0)
    path.write_text(line + line.rsplit(" ", 6)[0] + "\n")
    with pytest.raises(FormatError, match="bad.clf:2: ROBOTLASER1 with 2 beams and 0 remissions needs 25 fields, "
                                          "got 19"):
        read_carmen(path)
    path.write_text(line + _robotlaser([1, 2], 0.0, (0, 0, 0), 2.0, offset=0.3))
    with pytest.raises(FormatError, match="not at one fixed offset"):
        read_carmen(path)


def test_fr_clinic_log_reproduces_odometry_baseline():
    from tagloc.eval import relation_errors
    from tagloc.io import read_relations

    log = read_carmen(shared_path("datasets", "fr-clinic", "fr-clinic_robotlaser.clf.bz2"))
    assert log.ranges.shape == (6917, 181)
    assert sorted(np.unique(np.round(log.angles[:, 0], 6))) == [-1.570796, -1.566433, -1.56207, -1.557706]
    assert log.valid.sum() == 6917 * 181 - 5169 - 150066  # minus padding of the 180-beam scans and 81.91 m
    rel = read_relations(shared_path("datasets", "fr-clinic", "fr-clinic.relations"))
    err = relation_errors(log.scan_times, log.odom_poses, rel)
    assert err.relations_used == 2820
    assert err.trans_abs_mean_m == pytest.approx(0.615, abs=0.001)  # PROVENANCE.md's check
    assert err.rot_abs_mean_deg == pytest.approx(0.64, abs=0.005)
