"""``tagloc simulate``: run.mcap in the run directory, and ``--live`` to a real Foxglove WebSocket client."""

import math
import subprocess
import sys
import time

import numpy as np
import pytest

from tagloc.cli import main
from tagloc.geometry import transform_points
from tagloc.sim.log import load_run
from tests.io.foxglove_client import collect, decoder
from tests.io.test_runview import _read


def _every(stamps, period):
    """Indices kept by 'at least ``period`` of data since the last one kept'."""
    kept, last = [], -math.inf
    for k, t in enumerate(stamps):
        if t - last >= period:
            kept.append(k)
            last = t
    return kept


def test_simulate_writes_run_mcap(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--out", str(out), "--max-duration", "2", "--camera", "d435i_480", "--camera-rate", "5",
                 "--no-progress"]) in (0, 1)  # a 2 s cut does not reach the goal
    run = load_run(out)
    got = _read(out / "run.mcap")
    assert not list(tmp_path.glob(".*"))  # no partial file left beside the run
    scans = _every(run.scans["stamp"], 0.2)
    frames = _every(run.camera["stamp"], 1.0)
    assert {t: len(v) for t, v in got.items()} == {
        "/map": 1, "/markers": 1, "/ground_truth": len(run.ground_truth["stamp"]), "/scan": len(scans),
        "/tf": len(scans), "/camera/image": len(frames), "/camera/annotations": len(frames)}
    _, t, truth = got["/ground_truth"][-1]
    assert t == round(run.ground_truth["stamp"][-1] * 1e9)
    assert truth.pose.position.x == pytest.approx(run.ground_truth["base_in_map"][-1, 0], abs=1e-12)
    # the last scan kept, in map at ground truth
    k = scans[-1]
    lz = run.scans
    angles = float(lz["angle_min"]) + float(lz["angle_increment"]) * np.arange(lz["ranges"].shape[1])
    r = lz["ranges"][k].astype(float)
    ok = (r >= float(lz["range_min"])) & (r < float(lz["range_max"]))
    laser = np.column_stack([r[ok] * np.cos(angles[ok]), r[ok] * np.sin(angles[ok])])
    want = transform_points(lz["base_in_map"][k], transform_points(lz["laser_in_base"], laser))
    cloud = np.frombuffer(got["/scan"][-1][2].data, np.float32).reshape(-1, 3)
    np.testing.assert_allclose(cloud[:, :2], want, atol=1e-4)
    # tf: map->odom composed with odom->base_link is ground truth at the scan
    tf = got["/tf"][-1][2].transforms
    assert tf[1].translation.x == pytest.approx(lz["base_in_odom"][k, 0])
    assert len(got["/markers"][0][2].entities) == len(run.meta["markers"])
    # the annotated frames show the markers the detector finds in the logged frame
    from tagloc.markers.camera import camera_preset
    from tagloc.markers.detection import DetectorConfig, MarkerDetector

    detector = MarkerDetector(DetectorConfig(dictionary=run.meta["marker_dictionary"]), camera_preset("d435i_480"))
    ids = [[t.text for t in m[2].texts] for m in got["/camera/annotations"]]
    assert ids == [[str(d.id) for d in detector.detect(run.camera_frame(k))] for k in frames]
    assert any(ids)


def test_simulate_live_serves_a_real_client(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "tagloc", "simulate", "--out", str(out), "--max-duration", "4",
                             "--no-progress", "--live", "0"], stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline()
        assert line.startswith("live view: Foxglove WebSocket on ws://127.0.0.1:"), line
        port = int(line.rsplit(":", 1)[1])
        channels, got = collect(port, {"/ground_truth": 20, "/map": 1, "/scan": 2}, timeout=60)  # setup is slow
        t0 = time.monotonic()
        _, err = proc.communicate(timeout=60)
        wall = time.monotonic() - t0
    finally:
        proc.kill()
    assert proc.returncode in (0, 1), err
    run = load_run(out)
    truth = decoder(channels["/ground_truth"])
    stamps = [t for t, _ in got["/ground_truth"]]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    k = int(np.argmin(np.abs(run.ground_truth["stamp"] - stamps[-1] * 1e-9)))
    assert truth(got["/ground_truth"][-1][1]).pose.position.x == pytest.approx(run.ground_truth["base_in_map"][k, 0])
    grid = decoder(channels["/map"])(got["/map"][0][1])
    assert grid.frame_id == "map" and grid.cell_size.x == 0.05
    # paced at the simulated clock: after the 20th pose (0.4 s) the run goes on for 3.6 s of data
    assert wall >= 3.6 - (stamps[-1] * 1e-9 - 0.4)
    assert (out / "run.mcap").is_file()
