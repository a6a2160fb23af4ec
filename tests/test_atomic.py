"""Atomic writers: a writer that fails part-way leaves the old file whole and no temporary file behind.

The failures are real, not mocked: ``RLIMIT_FSIZE`` caps the size of any file the process writes, so
the write fails with EFBIG after that many bytes (Python ignores SIGXFSZ), as on a full disk; and a
child process that writes in a loop is killed with SIGKILL at random moments while this one reads.
Ctrl-C during ``tagloc map`` and ``tagloc localize``: tests/cli/test_interrupt.py.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from tagloc.atomic import atomic_path, save_figure_atomic, write_bytes_atomic, write_text_atomic
from tagloc.errors import TaglocError
from tagloc.io.tum import write_tum
from tagloc.maps import OccupancyGrid, save_map
from tagloc.markers.camera import CameraModel, save_camera_info, save_opencv_calibration
from tagloc.markers.database import Marker, MarkerDatabase, save_fiducial_map, save_marker_db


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


def figure(n: int):
    def write(path):
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib import pyplot as plt

        fig, ax = plt.subplots(figsize=(3, 2))
        ax.plot(np.arange(n), np.sin(np.arange(n)))
        try:  # no creation date in the PDF: equal figures give equal bytes
            save_figure_atomic(fig, path, dpi=60, metadata={"CreationDate": None} if path.suffix == ".pdf" else None)
        finally:
            plt.close(fig)

    return write


def stats(n: int):
    return lambda path: write_text_atomic(path, json.dumps({"scans": n, "drops": {"scan_invalid": n}}, indent=2))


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
    "save_fiducial_map": ("map.txt", ["map.txt"], lambda p: save_fiducial_map(markers(2), p),
                          lambda p: save_fiducial_map(markers(12), p)),
    "stats.json": ("stats.json", ["stats.json"], stats(1), stats(10**40)),
    "save_figure_atomic png": ("f.png", ["f.png"], figure(3), figure(50)),
    "save_figure_atomic pdf": ("f.pdf", ["f.pdf"], figure(3), figure(50)),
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
        # OSError (EFBIG) or a tagloc error; matplotlib's PDF backend may raise AttributeError from its
        # own cleanup after EFBIG. What counts is the old file below.
        errors = (OSError, TaglocError, AttributeError) if target.endswith(".pdf") else (OSError, TaglocError)
        with pytest.raises(errors):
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


# The child writes the map (two files), a marker database and a TUM file, each in turn as version 0
# and version 1, until it is killed.
CHILD = """
import sys
import numpy as np
from tagloc.io.tum import write_tum
from tagloc.maps import OccupancyGrid, save_map
from tagloc.markers.database import Marker, MarkerDatabase, save_marker_db
out = sys.argv[1]
k = 0
print("ready", flush=True)
while True:
    v = k % 2
    save_map(OccupancyGrid(np.full((200, 150), 100 * v, np.int8), 0.05, (v, 0.0, 0.0)), out + "/m.yaml")
    save_marker_db(MarkerDatabase([Marker(i, 1.5 * i, v, 2.5) for i in range(5 + 20 * v)]), out + "/db.yaml")
    n = 10 + 2000 * v
    write_tum(out + "/t.tum", np.arange(n) * 0.1, np.c_[np.arange(n), np.zeros(n), np.full(n, v)])
    k += 1
"""


def test_writer_killed_at_random_moments_leaves_whole_files(tmp_path):
    versions: dict[str, set[bytes]] = {}
    names = ["m.yaml", "m.pgm", "db.yaml", "t.tum"]
    rng = np.random.default_rng(16)
    seen = 0
    for _ in range(4):
        out = tmp_path / "out"
        out.mkdir(exist_ok=True)
        child = subprocess.Popen([sys.executable, "-c", CHILD, str(out)], stdout=subprocess.PIPE, text=True,
                                 env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
        assert child.stdout.readline() == "ready\n"
        deadline = time.monotonic() + rng.uniform(0.2, 1.5)
        while time.monotonic() < deadline:  # read while it writes: each file is always one whole version
            for name in names:
                try:
                    data = (out / name).read_bytes()
                except FileNotFoundError:
                    continue
                versions.setdefault(name, set()).add(data)
                seen += 1
        child.send_signal(signal.SIGKILL)
        child.wait()
        for name in names:
            if (out / name).exists():
                versions.setdefault(name, set()).add((out / name).read_bytes())
    # Every read (and the files left by each kill) is one of exactly two versions per file.
    assert seen > 100
    assert all(len(v) <= 2 for v in versions.values()), {k: len(v) for k, v in versions.items()}
    assert sum(len(v) == 2 for v in versions.values()) >= 2  # both versions were really seen
    from tagloc.io.tum import read_tum
    from tagloc.maps import load_map
    from tagloc.markers.database import load_marker_db

    assert load_map(tmp_path / "out" / "m.yaml").data.shape == (200, 150)
    assert len(load_marker_db(tmp_path / "out" / "db.yaml")) in (5, 25)
    assert len(read_tum(tmp_path / "out" / "t.tum")[0]) in (10, 2010)
