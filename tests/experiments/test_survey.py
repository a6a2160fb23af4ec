"""Checking a marker database against a survey (``tagloc markers check``)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tagloc.errors import InputError
from tagloc.experiments.survey import accelerations, check_database, frame_poses
from tagloc.markers.database import MarkerDatabase, load_marker_db
from tests.markers.test_survey import _markers, _survey


def test_check_flags_the_moved_and_the_turned_marker_only():
    """The issue's test: one marker moved 0.3 m, one rotated 10°: each is flagged, no other."""
    db = _markers()
    result = _survey(db, (0.0, 1.0), origin="poses")
    wrong = MarkerDatabase(
        [
            dataclasses.replace(m, x=m.x + 0.3)
            if m.id == 3
            else dataclasses.replace(m, yaw=m.yaw + math.radians(10.0))
            if m.id == 5
            else m
            for m in db
        ]
        + [load_marker_db("cedri")[19]],
        "hand survey",
    )
    rows = {r["id"]: r for r in check_database(wrong, result)}
    assert rows[3]["verdict"] == "wrong" and rows[3]["offset"][0] == pytest.approx(0.3, abs=0.003)
    assert rows[5]["verdict"] == "wrong" and math.degrees(rows[5]["offset"][5]) == pytest.approx(10.0, abs=0.05)
    assert rows[19]["verdict"] == "unseen"
    assert all(rows[i]["verdict"] == "ok" for i in (0, 1, 2))
    # With a hand survey good to 2 cm per axis: 3 cm is ok (d² 2.25), 8 cm suspect (16), 12 cm wrong (36).
    for dy, verdict in ((0.03, "ok"), (0.08, "suspect"), (0.12, "wrong")):
        moved = MarkerDatabase([dataclasses.replace(m, y=m.y + dy) if m.id == 1 else m for m in db], "t")
        assert {r["id"]: r["verdict"] for r in check_database(moved, result)}[1] == verdict


def _run_log(tmp_path, stamps, base_in_odom, base_in_map):
    from tagloc.sim.log import RunLog

    camera = {
        "stamp": np.asarray(stamps, float),
        "base_in_odom": np.asarray(base_in_odom, float),
        "base_in_map": np.asarray(base_in_map, float),
    }
    return RunLog(tmp_path, {}, {}, {}, {}, {}, None, camera)


def test_frame_poses_interpolates_a_tum_trajectory(tmp_path):
    from tagloc.io.tum import write_tum

    t = np.arange(0.0, 5.01, 0.5)
    # Turning through ±π: the yaw is interpolated the short way round.
    traj = np.c_[t, 2.0 * t, np.pi - 0.1 + 0.05 * t]
    path = write_tum(tmp_path / "traj.tum", t, traj)
    stamps = np.array([0.25, 2.0, 3.9])
    run = _run_log(tmp_path, stamps, np.zeros((3, 3)), np.zeros((3, 3)))
    poses = frame_poses(run, str(path))
    np.testing.assert_allclose(poses[:, :2], np.c_[stamps, 2.0 * stamps], atol=1e-6)
    np.testing.assert_allclose(np.cos(poses[:, 2] - (np.pi - 0.1 + 0.05 * stamps)), 1.0, atol=1e-9)
    late = _run_log(tmp_path, [1.0, 9.0], np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(InputError, match="covers"):
        frame_poses(late, str(path))
    assert np.all(frame_poses(run, "truth") == run.camera["base_in_map"])


def test_accelerations_match_the_motion():
    """Constant forward acceleration a on a straight line, then a constant turn at speed v and rate w:
    the magnitude is a, then v·w (centripetal)."""
    t = np.arange(0.0, 4.0, 0.1)
    x = 0.5 * 0.4 * t**2
    acc = accelerations(t, np.c_[x, 0 * t, 0 * t])
    np.testing.assert_allclose(acc[2:-2], 0.4, rtol=1e-6)
    v, w = 0.5, 0.3
    arc = np.c_[v / w * np.sin(w * t), v / w * (1 - np.cos(w * t)), w * t]
    np.testing.assert_allclose(accelerations(t, arc)[2:-2], v * w, rtol=0.01)
