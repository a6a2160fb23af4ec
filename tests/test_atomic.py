"""Atomic writers: a writer that fails part-way leaves the old file whole and no temporary file behind.

The failure is real, not mocked: ``RLIMIT_FSIZE`` caps the size of any file the process writes, so
the write fails with EFBIG after that many bytes (Python ignores SIGXFSZ), as on a full disk.
"""

from __future__ import annotations

import resource
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from tagloc.atomic import atomic_path, write_bytes_atomic, write_text_atomic
from tagloc.errors import TaglocError
from tagloc.io.tum import write_tum
from tagloc.maps import OccupancyGrid, save_map
from tagloc.markers.camera import CameraModel, save_camera_info, save_opencv_calibration
from tagloc.markers.database import Marker, MarkerDatabase, save_marker_db


@contextmanager
def file_size_limit(nbytes: int):
    """Make every file write of this process fail beyond ``nbytes`` bytes (EFBIG)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))


def camera(f: float) -> CameraModel:
    return CameraModel(640, 480, [[f, 0.0, 319.5], [0.0, f, 239.5], [0.0, 0.0, 1.0]], [0.1, -0.2, 0.0, 0.0, 0.01])


def grid(value: int) -> OccupancyGrid:
    return OccupancyGrid(np.full((40, 30), value, np.int8), 0.05, (1.0, 2.0, 0.0))


def markers(n: int) -> MarkerDatabase:
    return MarkerDatabase([Marker(i, 1.5 * i, 0.0, 2.5, yaw=0.1 * i) for i in range(n)])


def tum(n: int):
    return lambda path: write_tum(path, np.arange(n) * 0.1, np.c_[np.arange(n), np.zeros(n), np.ones(n)])


# name -> (file written, files the writer touches, old writer, new writer)
WRITERS = {
    "save_map": ("m.yaml", ["m.yaml", "m.pgm"], lambda p: save_map(grid(0), p), lambda p: save_map(grid(100), p)),
    "save_marker_db": ("db.yaml", ["db.yaml"], lambda p: save_marker_db(markers(2), p),
                       lambda p: save_marker_db(markers(12), p)),
    "save_camera_info": ("cam.yaml", ["cam.yaml"], lambda p: save_camera_info(camera(500.0), p),
                         lambda p: save_camera_info(camera(612.25), p)),
    "save_opencv_calibration yaml": ("cam.yml", ["cam.yml"], lambda p: save_opencv_calibration(camera(500.0), p),
                                     lambda p: save_opencv_calibration(camera(612.25), p)),
    "save_opencv_calibration xml": ("cam.xml", ["cam.xml"], lambda p: save_opencv_calibration(camera(500.0), p),
                                    lambda p: save_opencv_calibration(camera(612.25), p)),
    "write_tum": ("t.tum", ["t.tum"], tum(3), tum(40)),
}


def snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.mark.parametrize("name", list(WRITERS))
def test_writer_failing_part_way_keeps_the_old_file(tmp_path, name):
    target, touched, write_old, write_new = WRITERS[name]
    (tmp_path / "new").mkdir()
    write_new(tmp_path / "new" / target)
    new = snapshot(tmp_path / "new")
    old_dir = tmp_path / "old"
    old_dir.mkdir()
    write_old(old_dir / target)
    old = snapshot(old_dir)
    assert sorted(old) == sorted(new) == sorted(touched) and old != new
    largest = max(len(b) for b in new.values())
    # Cut the write at 0 bytes, 1 byte, and at 30 points up to one byte short of the largest file.
    for limit in sorted({0, 1, *np.linspace(2, largest - 1, 30).astype(int)}):
        with pytest.raises((OSError, TaglocError)):
            with file_size_limit(int(limit)):
                write_new(old_dir / target)
        assert snapshot(old_dir) == old, f"cut at {limit} bytes changed the old files"
    write_new(old_dir / target)
    assert snapshot(old_dir) == new


def test_atomic_path_replaces_only_on_success(tmp_path):
    path = tmp_path / "a.txt"
    write_text_atomic(path, "old")
    with pytest.raises(RuntimeError):
        with atomic_path(path) as tmp:
            tmp.write_text("half")
            raise RuntimeError("writer failed")
    assert path.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["a.txt"]
    with atomic_path(path) as tmp:
        assert tmp.parent == path.parent and tmp.suffix == ".txt" and tmp.name.startswith(".a.txt.")
        tmp.write_text("new")
    assert path.read_text() == "new"
    write_bytes_atomic(path, b"\x00\xff")
    assert path.read_bytes() == b"\x00\xff" and [p.name for p in tmp_path.iterdir()] == ["a.txt"]
