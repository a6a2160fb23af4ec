"""Ctrl-C during ``tagloc map`` and ``tagloc localize`` leaves complete, valid outputs or none (issue 16, part 5).

A real SIGINT goes to a child process running the CLI on a short simulator run, once while it works
(at its first progress line) and once while it writes (as soon as a temporary output file appears
in its folder). Whatever it leaves must read back, in the order the command writes its outputs, and
no temporary file may be left behind. ``tagloc`` catches the KeyboardInterrupt, prints
"interrupted" and returns 130, yet a ``localize`` child was seen to end by SIGINT (-2) after printing
it (CPython re-raises SIGINT at exit when it counts a KeyboardInterrupt as unhandled; what makes it
do so here is not pinned down). Both codes count as interrupted.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tagloc.io.tum import read_tum
from tagloc.maps import load_map, save_map

INTERRUPTED = (130, -signal.SIGINT)
# ``python -m tagloc`` as a terminal runs it: a job started in the background of a shell inherits
# SIGINT ignored, and Python then installs no KeyboardInterrupt handler, so install it.
CHILD = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
         "from tagloc.cli import main; sys.exit(main(sys.argv[1:]))")
MAP_OUTPUTS = ["map.yaml", "map.pgm", "trajectory.tum", "stats.json"]  # in the order tagloc map writes them
LOCALIZE_OUTPUTS = ["run.mcap", "trajectory.tum", "stats.json", "trajectory.png"]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    from tagloc.experiments.recordings import write_run_bag
    from tagloc.sim.log import load_run, simulate
    from tagloc.sim.simulation import SimConfig
    from tagloc.sim.world import load_world, rasterize

    tmp = tmp_path_factory.mktemp("interrupt")
    simulate(tmp / "run", route="1", seed=4, sim_config=SimConfig(max_duration=8.0))
    write_run_bag(load_run(tmp / "run"), tmp / "run.bag")
    save_map(rasterize(load_world("cedri"), 0.05), tmp / "cedri.yaml")
    return tmp


def interrupt(argv: list[str], out: Path, when: str) -> tuple[int, str]:
    """Run ``tagloc argv`` and SIGINT it ``when`` ("working" or "writing"); returns its exit code and stderr."""
    err = out.with_name(out.name + ".stderr")
    with open(err, "wb") as fh:
        child = subprocess.Popen([sys.executable, "-c", CHILD, *argv], stdout=subprocess.DEVNULL, stderr=fh,
                                 env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
        deadline = time.monotonic() + 300.0
        while child.poll() is None and time.monotonic() < deadline:
            if when == "working" and b"scan" in err.read_bytes():  # the progress bar: "0/750 [...scan/s]"
                break
            if when == "writing" and out.is_dir() and any(p.name.startswith(".") for p in out.iterdir()):
                break
            time.sleep(0.002)
        child.send_signal(signal.SIGINT)
        rc = child.wait(timeout=120)
    return rc, err.read_text()


def check_outputs(out: Path, order: list[str]) -> list[str]:
    """The outputs present, checked to read back; they must be the first ones of ``order``, nothing else."""
    present = [name for name in order if (out / name).exists()] if out.is_dir() else []
    left = sorted(p.name for p in out.iterdir() if p.name not in order) if out.is_dir() else []
    assert not left, f"left behind: {left}"
    assert present == order[:len(present)], f"outputs {present} are not a prefix of {order}"
    for name in present:
        path = out / name
        if name == "map.yaml":
            assert load_map(path).data.size > 0
        elif name == "trajectory.tum":
            times, poses = read_tum(path)
            assert len(times) > 0 and np.all(np.isfinite(poses))
        elif name == "stats.json":
            assert json.loads(path.read_text())["duration_s"] > 0
        elif name == "run.mcap":
            from mcap.reader import make_reader

            with open(path, "rb") as fh:
                assert sum(1 for _ in make_reader(fh).iter_messages()) > 0
        elif name == "trajectory.png":
            import cv2

            assert cv2.imread(str(path)) is not None
    return present


@pytest.mark.parametrize("when", ["working", "writing"])
def test_ctrl_c_during_tagloc_map(inputs, when):
    out = inputs / f"map_{when}"
    rc, err = interrupt(["map", str(inputs / "run"), "--out", str(out), "--resolution", "0.1"], out, when)
    present = check_outputs(out, MAP_OUTPUTS)
    if when == "working":  # mid-SLAM: nothing is written yet
        assert rc == 130 and "tagloc: interrupted" in err and present == []
    else:
        assert rc == 0 and present == MAP_OUTPUTS or rc in INTERRUPTED, err


@pytest.mark.parametrize("when", ["working", "writing"])
def test_ctrl_c_during_tagloc_localize(inputs, when):
    out = inputs / f"localize_{when}"
    rc, err = interrupt(["localize", str(inputs / "run.bag"), "--map", str(inputs / "cedri.yaml"), "--out", str(out),
                         "--initial-pose=0,0,0"], out, when)
    present = check_outputs(out, LOCALIZE_OUTPUTS)
    if when == "working":  # mid-replay: the live record of the run so far is closed and kept, nothing else
        assert rc in INTERRUPTED and "tagloc: interrupted" in err and present in ([], ["run.mcap"])
    else:
        assert rc == 0 and present == LOCALIZE_OUTPUTS or rc in INTERRUPTED, err
