"""Property-based tests of the CARMEN log reader (docs/reliability.md)."""

from __future__ import annotations

import bz2
import gzip
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tagloc.errors import FormatError
from tagloc.io.carmen import CarmenLog, read_carmen
from tests.fuzzing import finite_floats, mutated_bytes, mutated_text, read_or_error

ranges = st.floats(0.0, 100.0, allow_subnormal=False)
stamps = st.integers(0, 10**6).map(lambda v: 1.0e9 + v / 1000)


@st.composite
def logs(draw):
    """The lines of a CARMEN log and the scans, laser poses, odometry poses and ODOM records in it."""
    beams = draw(st.integers(1, 12))
    lines, scans, odoms = [], [], []
    offset = draw(st.floats(-1.0, 1.0))
    lines.append(f"PARAM robot_frontlaser_offset {offset!r}")
    for _ in range(draw(st.integers(1, 6))):
        r = [draw(ranges) for _ in range(beams)]
        pose = [draw(finite_floats) for _ in range(6)]
        t = draw(stamps)
        scans.append((t, r, pose))
        lines.append(" ".join(["FLASER", str(beams), *map(repr, r), *map(repr, pose), repr(t), "host", repr(t)]))
        if draw(st.booleans()):
            odom = [draw(finite_floats) for _ in range(3)]
            t_odom = draw(stamps)
            odoms.append((*odom, t_odom))
            lines.append(" ".join(["ODOM", *map(repr, odom), "0.0 0.0 0.0", repr(t_odom), "host", repr(t_odom)]))
        if draw(st.booleans()):
            lines.append(draw(st.sampled_from(["# a comment", "", "TRUEPOS 1 2 3 4 5 6 7 host 8", "SYNC 1 2"])))
    return lines, offset, scans, odoms


def check_log(log: CarmenLog) -> None:
    n, b = log.ranges.shape
    assert n >= 1 and b >= 1 and log.angles.shape == (n, b) and np.all(np.isfinite(log.angles))
    assert log.scan_times.shape == (n,) and np.all(np.diff(log.scan_times) >= 0)
    assert log.laser_poses.shape == log.odom_poses.shape == (n, 3)
    for a in (log.scan_times, log.ranges, log.laser_poses, log.odom_poses, log.odom, log.odom_times):
        assert np.all(np.isfinite(a))
    assert math.isfinite(log.frontlaser_offset) and log.max_range > 0
    assert np.all(log.ranges[log.valid] > 0) and np.all(log.ranges[log.valid] < log.max_range)


COMPRESS = {".clf": lambda b: b, ".clf.gz": gzip.compress, ".clf.bz2": bz2.compress}


@given(log=logs(), suffix=st.sampled_from(list(COMPRESS)), data=st.data())
def test_carmen_round_trip_and_mutations(fuzz_dir, log, suffix, data):
    # Round trip: the lines read back as scans sorted by ipc_timestamp (ties keep file order).
    lines, offset, scans, odoms = log
    path = fuzz_dir / f"log{suffix}"
    text = "\n".join(lines) + "\n"
    path.write_bytes(COMPRESS[suffix](text.encode()))
    got = read_carmen(path)
    order = np.argsort([s[0] for s in scans], kind="stable")
    np.testing.assert_array_equal(got.scan_times, [scans[i][0] for i in order])
    np.testing.assert_array_equal(got.ranges, np.float32([scans[i][1] for i in order]))  # as in a LaserScan
    np.testing.assert_array_equal(np.c_[got.laser_poses, got.odom_poses], [scans[i][2] for i in order])
    odom = sorted(odoms, key=lambda o: o[3])
    np.testing.assert_array_equal(np.c_[got.odom, got.odom_times].reshape(-1, 4), np.array(odom).reshape(-1, 4))
    assert got.frontlaser_offset == offset and got.laser_in_base.tolist() == [offset, 0.0, 0.0]
    skipped = [line.split()[0] for line in lines if line.split() and line.split()[0] in ("TRUEPOS", "SYNC")]
    assert got.skipped == {k: skipped.count(k) for k in set(skipped)}
    check_log(got)

    # Mutation: damage the tokens or the bytes (compressed ones too).
    if data.draw(st.booleans()):
        raw = COMPRESS[suffix](data.draw(mutated_text(text)).encode())
    else:
        raw = data.draw(mutated_bytes(path.read_bytes()))
    path.write_bytes(raw)
    got = read_or_error(read_carmen, path)
    if got is not None:
        check_log(got)


LINE = "FLASER 2 1.0 2.0 0 0 0 0 0 0 100.5 host 100.5\n"

# Regressions: the smallest failing cases the fuzzing found.


def test_corrupt_gzip_stream(tmp_path):
    raw = bytearray(gzip.compress(LINE.encode() * 3))
    raw[10] ^= 0x01  # the first byte of the deflate data: zlib.error "invalid stored block lengths"
    (tmp_path / "log.clf.gz").write_bytes(bytes(raw))
    with pytest.raises(FormatError, match="corrupt compressed stream"):
        read_carmen(tmp_path / "log.clf.gz")


@pytest.mark.parametrize("name", ["log.clf", "log.clf.gz"])
def test_bytes_that_are_not_text(tmp_path, name):
    raw = (LINE + LINE[:8] + "\x8b" + LINE[8:]).encode("latin-1")  # was UnicodeDecodeError
    (tmp_path / name).write_bytes(gzip.compress(raw) if name.endswith(".gz") else raw)
    with pytest.raises(FormatError, match=r"log.clf(.gz)?: not a text log"):
        read_carmen(tmp_path / name)
