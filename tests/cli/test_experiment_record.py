"""``tagloc experiment --record``: each run written to runs/<run>.mcap as it goes, read back with the mcap reader."""

import json
from collections import Counter

import numpy as np
import pytest

from tagloc.cli import main
from tests.io.test_runview import _read


def test_experiment_record_writes_each_run(tmp_path, capsys):
    out = tmp_path / "exp"
    assert main(["experiment", "--scenarios", "S2+", "--routes", "1", "--seeds", "1", "--waypoints", "2", "--map", "gt",
                 "--workers", "1", "--record", "--out", str(out)]) == 0
    capsys.readouterr()
    record = json.loads((out / "runs" / "S2+_r1_s0.json").read_text())
    got = _read(out / "runs" / "S2+_r1_s0.mcap")
    counts = {t: len(v) for t, v in got.items()}
    assert counts["/map"] == 1 and counts["/markers"] == 1
    assert counts["/estimate"] == counts["/scan"] == counts["/tf"] == record["laser_updates"]
    # ground truth at the 10 Hz scoring samples: the same poses as traj/<run>_gt.tum
    gt = np.loadtxt(out / "traj" / "S2+_r1_s0_gt.tum")
    assert counts["/ground_truth"] == len(gt)
    last = got["/ground_truth"][-1]
    assert last[1] == pytest.approx(gt[-1, 0] * 1e9, abs=1e3)
    assert (last[2].pose.position.x, last[2].pose.position.y) == pytest.approx(tuple(gt[-1, 1:3]), abs=1e-9)
    fates = Counter(m[2].entities[0].metadata[0].value for m in got["/fixes"])
    assert fates["applied"] == record["fixes_applied"] > 0
    assert 0 < counts["/camera/image"] == counts["/camera/annotations"] <= record["duration_s"] + 1
    assert any(m[2].texts for m in got["/camera/annotations"])  # markers detected in the logged frames
    assert all(len(m[2].poses) <= 2000 for m in got["/particles"])
    assert got["/map"][0][0] == "foxglove.Grid" and got["/estimate"][0][0] == "foxglove.PoseInFrame"
