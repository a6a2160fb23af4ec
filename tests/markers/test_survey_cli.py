"""``tagloc markers survey|check`` on a short simulated drive (markers 0, 1 and 3 in view)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from tagloc.cli import main
from tagloc.markers.database import MarkerDatabase, load_fiducial_map, load_marker_db, save_marker_db
from tagloc.sim.camera import CeilingCameraConfig
from tagloc.sim.log import simulate


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("survey") / "run"
    simulate(out, route="0:3", lidar=None, camera=CeilingCameraConfig())
    return out


def test_survey_writes_a_database_close_to_the_truth(run, tmp_path, capsys):
    out = tmp_path / "markers.yaml"
    # One way only: the tilt cannot be told from the markers' positions, and the survey says so.
    assert main(["markers", "survey", str(run), "--out", str(out)]) == 1
    assert "not observable" in capsys.readouterr().err
    assert main(["markers", "survey", str(run), "--out", str(out), "--no-tilt"]) == 0
    assert "3 markers" in capsys.readouterr().out
    db, truth = load_marker_db(out), load_marker_db("cedri")
    assert db.ids == (0, 1, 3)
    for m in db:
        assert math.hypot(m.x - truth[m.id].x, m.y - truth[m.id].y) < 0.002
        assert abs(m.z - truth[m.id].z) < 0.005
    txt = tmp_path / "map.txt"
    anchor = "1=3.0,0.0,2.5,0,0,90"
    assert main(["markers", "survey", str(run), "--out", str(txt), "--no-tilt", "--anchor", anchor]) == 0
    turned, _, counts = load_fiducial_map(txt)
    # Marker 1 anchored with yaw 90°: marker 3 is 3 m from it along map +y.
    assert turned[1].x == pytest.approx(3.0) and math.degrees(turned[1].yaw) == pytest.approx(90.0)
    assert turned[3].x == pytest.approx(3.0, abs=0.003) and turned[3].y == pytest.approx(3.0, abs=0.003)
    assert counts[1] >= 3
    assert main(["markers", "survey", str(run), "--out", str(txt), "--no-tilt"]) == 1
    assert "exists" in capsys.readouterr().err


def test_check_exit_code(run, tmp_path, capsys):
    truth = load_marker_db("cedri")
    seen = MarkerDatabase([truth[i] for i in (0, 1, 3)], "seen")
    good, bad = tmp_path / "good.yaml", tmp_path / "bad.yaml"
    save_marker_db(seen, good)
    save_marker_db(MarkerDatabase([truth[0], dataclasses.replace(truth[1], x=3.3), truth[3]]), bad)
    assert main(["markers", "check", str(good), str(run), "--no-tilt"]) == 0
    assert "3 of 3 ok" in capsys.readouterr().out
    assert main(["markers", "check", str(bad), str(run), "--no-tilt"]) == 1
    text = capsys.readouterr().out
    assert "not ok: 1" in text and text.count("wrong") == 1
    # Markers of the database that the drive never saw are not ok either.
    assert main(["markers", "check", "cedri", str(run), "--no-tilt"]) == 1
    assert "unseen" in capsys.readouterr().out


def test_survey_of_the_run_as_a_bag(run, tmp_path, capsys):
    """The same drive written as a ROS 1 bag (images, camera_info, /tf_static, odometry, ground truth)."""
    from tagloc.experiments.recordings import write_run_bag
    from tagloc.sim.log import load_run

    bag = tmp_path / "run.bag"
    write_run_bag(load_run(run), bag)
    from_dir, from_bag = tmp_path / "dir.yaml", tmp_path / "bag.yaml"
    assert main(["markers", "survey", str(run), "--out", str(from_dir), "--no-tilt"]) == 0
    assert main(["markers", "survey", str(bag), "--out", str(from_bag), "--no-tilt", "--db", "cedri"]) == 0
    a, b = load_marker_db(from_dir), load_marker_db(from_bag)
    assert a.ids == b.ids == (0, 1, 3)
    for m in a:
        assert math.hypot(m.x - b[m.id].x, m.y - b[m.id].y) < 1e-4 and abs(m.z - b[m.id].z) < 1e-4
    capsys.readouterr()
    assert main(["markers", "survey", str(bag), "--out", str(tmp_path / "x.yaml"), "--poses", "none"]) == 1
    assert "anchor" in capsys.readouterr().err


def test_survey_of_detections_made_elsewhere(run, tmp_path, capsys):
    """A bag without images: aruco_detect's FiducialTransformArray (from the true poses, 1 mm and
    0.1° of noise), camera_info, /tf_static, odometry and ground truth. The markers come out as
    from the images."""
    import numpy as np

    from tagloc.geometry import invert, matrix_from_rpy, transform_from_se2, transform_from_xyzrpy
    from tagloc.io.bagwriter import RecordingWriter
    from tagloc.markers.camera import camera_preset
    from tagloc.sim.log import load_run

    log = load_run(run)
    cam = log.meta["camera"]
    camera_in_base = transform_from_xyzrpy(*cam["camera_in_base"])
    gt_t, gt = log.ground_truth["stamp"], log.ground_truth["base_in_map"]
    truth = load_marker_db("cedri")
    rng = np.random.default_rng(5)
    bag = tmp_path / "fiducials.bag"
    with RecordingWriter(bag, "ros1") as w:
        w.tf(gt_t[0], [("base_link", "camera", camera_in_base)], topic="/tf_static")
        w.camera_info(gt_t[0], camera_preset(cam["camera"]))
        for k, t in enumerate(log.odom["stamp"]):
            w.odom(t, log.odom["base_in_odom"][k])
            w.odom(t, gt[k], topic="/base_pose_ground_truth", frame_id="map")
        for t in log.camera["stamp"]:
            camera_in_map = transform_from_se2(gt[int(np.argmin(np.abs(gt_t - t)))]) @ camera_in_base
            seen = []
            for m in truth:
                rel = invert(camera_in_map) @ m.marker_in_map()
                if np.hypot(*rel[:2, 3]) < 1.5:  # the survey drops corners outside the image
                    rel[:3, :3] = rel[:3, :3] @ matrix_from_rpy(*rng.normal(0.0, math.radians(0.1), 3))
                    rel[:3, 3] += rng.normal(0.0, 0.001, 3)
                    seen.append((m.id, rel))
            w.fiducials(t, seen)
    out = tmp_path / "fid.yaml"
    assert main(["markers", "survey", str(bag), "--out", str(out), "--no-tilt", "--origin", "poses"]) == 0
    assert "3 markers" in capsys.readouterr().out
    db = load_marker_db(out)
    assert db.ids == (0, 1, 3)
    for m in db:  # a few steady sightings each, with 1 mm and 0.1° of noise
        assert math.hypot(m.x - truth[m.id].x, m.y - truth[m.id].y) < 0.005
        assert abs(m.z - truth[m.id].z) < 0.005 and abs(math.degrees(m.yaw - truth[m.id].yaw)) < 0.2


def test_bad_input(run, tmp_path, capsys):
    out = str(tmp_path / "m.yaml")
    assert main(["markers", "survey", str(tmp_path / "drive.bag"), "--out", out]) == 1
    assert "no such recording" in capsys.readouterr().err
    assert main(["markers", "survey", str(run), "--out", out, "--anchor", "1=3,0"]) == 1
    assert "ID=X,Y,Z,ROLL,PITCH,YAW" in capsys.readouterr().err
    assert main(["markers", "survey", str(run), "--out", str(tmp_path / "m.json")]) == 1
    assert main(["markers", "survey", str(run), "--out", out, "--poses", str(tmp_path / "none.tum")]) == 1
    assert "cannot read" in capsys.readouterr().err


def test_camera_calibrate_reads_a_run(run, tmp_path, capsys):
    """``tagloc camera calibrate RUN`` reads the run's frames; a ceiling drive shows no board."""
    assert main(["camera", "calibrate", str(run), "--every", "10", "--out", str(tmp_path / "c.yaml")]) == 1
    assert "only 0 view(s) show the board" in capsys.readouterr().err
    assert not (tmp_path / "c.yaml").exists()
    assert main(["camera", "calibrate", str(run), "--every", "0", "--out", str(tmp_path / "c.yaml")]) == 1
    assert "--every 0" in capsys.readouterr().err
