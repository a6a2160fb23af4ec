"""A simulator run written as a ROS 1 bag (``tagloc simulate --bag``), read back and localized with markers."""

import math

import numpy as np
import pytest

from tagloc.experiments.recordings import localize_recording, trajectory_errors, write_run_bag
from tagloc.io.recordings import CameraInfo, GroundTruth, Image, Recording, Scan


@pytest.fixture(scope="module")
def sim_bag(tmp_path_factory):
    from tagloc.sim.camera import CeilingCameraConfig
    from tagloc.sim.log import load_run, simulate
    from tagloc.sim.simulation import SimConfig

    tmp = tmp_path_factory.mktemp("simbag")
    simulate(tmp / "run", route="1", seed=3, camera=CeilingCameraConfig(camera="d435i_480", rate_hz=5.0),
             sim_config=SimConfig(max_duration=8.0))
    run = load_run(tmp / "run")
    counts = write_run_bag(run, tmp / "run.bag")
    return tmp, run, counts


def test_run_bag_carries_the_run(sim_bag):
    tmp, run, counts = sim_bag
    n_odom, n_scans, n_frames = len(run.odom["stamp"]), len(run.scans["stamp"]), len(run.camera["stamp"])
    assert counts == {"/tf_static": 1, "/odom": n_odom, "/tf": n_odom, "/base_pose_ground_truth": n_odom,
                      "/scan": n_scans, "/camera/camera_info": n_frames, "/camera/image_raw": n_frames}
    with Recording(tmp / "run.bag") as rec:
        np.testing.assert_allclose(rec.laser_in_base("laser"), run.scans["laser_in_base"], atol=1e-12)
        np.testing.assert_allclose(rec.camera_in_base("camera"), run.meta["camera"]["camera_in_base"], atol=1e-12)
        events = list(rec.events())
    scans = [e for e in events if isinstance(e, Scan)]
    np.testing.assert_array_equal(np.array([s.ranges for s in scans]), run.scans["ranges"])  # inf kept
    np.testing.assert_allclose([s.stamp for s in scans], run.scans["stamp"], atol=1e-9)
    images = [e for e in events if isinstance(e, Image)]
    np.testing.assert_array_equal(images[3].image, run.camera_frame(3))
    info = next(e for e in events if isinstance(e, CameraInfo))
    assert (info.width, info.height) == (640, 480)
    truth = [e for e in events if isinstance(e, GroundTruth)]
    np.testing.assert_allclose(truth[-1].base_in_map, run.ground_truth["base_in_map"][-1], atol=1e-12)


def test_localize_reports_the_camera_tilt_estimate(sim_bag):
    """``tilt_estimation`` on: ``stats.json`` has ``camera_tilt`` in degrees; the true mount is not flagged."""
    import dataclasses
    import json

    from tagloc.correction.tilt import TiltConfig
    from tagloc.localizer import LocalizerConfig, preset_path
    from tagloc.markers.database import load_marker_db
    from tagloc.sim.world import load_world, rasterize

    tmp, run, _ = sim_bag
    cfg = dataclasses.replace(LocalizerConfig.from_yaml(preset_path("cedri_tracking")),
                              tilt_estimation=TiltConfig(enabled=True, min_heading_change=0.0))
    res = localize_recording(tmp / "run.bag", rasterize(load_world("cedri")), tmp / "out_tilt", cfg,
                             markers=load_marker_db("cedri"), initial_pose=run.ground_truth["base_in_map"][0], seed=5)
    tilt = json.loads((tmp / "out_tilt" / "stats.json").read_text())["camera_tilt"]
    assert tilt == res.stats["camera_tilt"]
    assert tilt["configured_roll_deg"] == 0.0 and tilt["configured_pitch_deg"] == 0.0
    assert tilt["flagged"] is False and tilt["applied_deg"] is None and tilt["fixes"] >= 2


def _in_process(run, grid, db, cfg, start, seed):
    """The run's events fed straight to a Localizer (no bag): trajectory errors against ground truth."""
    from tagloc.localizer import LaserSpec, Localizer
    from tagloc.markers.camera import camera_preset

    lz = run.scans
    angles = float(lz["angle_min"]) + float(lz["angle_increment"]) * np.arange(lz["ranges"].shape[1])
    loc = Localizer(cfg, grid, LaserSpec(angles, float(lz["range_min"]), float(lz["range_max"]),
                                         tuple(lz["laser_in_base"])),
                    markers=db, camera=camera_preset(run.meta["camera"]["camera"]),
                    camera_in_base=run.meta["camera"]["camera_in_base"], rng=np.random.default_rng(seed))
    events = sorted([(t, 0, k) for k, t in enumerate(run.odom["stamp"])]
                    + [(t, 1, k) for k, t in enumerate(lz["stamp"])]
                    + [(t, 2, k) for k, t in enumerate(run.camera["stamp"])])
    times, poses, started = [], [], False
    for t, kind, k in events:
        if kind == 0:
            loc.on_odom(t, run.odom["base_in_odom"][k])
            if not started:
                a = cfg.amcl
                loc.set_pose(start, np.diag([a.initial_cov_xx, a.initial_cov_yy, a.initial_cov_aa]), stamp=t)
                started = True
        elif kind == 1:
            loc.on_scan(t, lz["ranges"][k], base_in_odom=lz["base_in_odom"][k])
            times.append(t)
            poses.append(loc.base_in_map(lz["base_in_odom"][k]))
        else:
            loc.on_image(t, run.camera_frame(k))
    err = trajectory_errors(np.array(times), np.array(poses), run.ground_truth["stamp"],
                            run.ground_truth["base_in_map"])
    return err["err_mean_m"], loc.status().fixes_applied


def _check_images(path, run):
    """run.mcap holds one camera image per second of data, annotated with the markers detected in it."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(path, "rb") as fh:
        notes = [m for _, c, _, m in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
            topics=["/camera/annotations"])]
    stamps = run.camera["stamp"]
    assert len(notes) == int((stamps[-1] - stamps[0]) // 1.0) + 1
    seen = [t.text for n in notes for t in n.texts]
    assert seen and all(0 <= int(i) < 20 for i in seen)  # CeDRI's markers 0-19
    assert all(len(p.points) == 4 for n in notes for p in n.points)


def test_sim_bag_localizes_as_in_process(sim_bag):
    """``tagloc localize`` on the bag: the error of the same run fed to a Localizer directly, within 10 %.

    The bag's scans get their odometry by interpolation (as a tf lookup), the direct run the
    simulator's exact value, so single runs differ by chance; the mean over seeds is compared.
    """
    from tagloc.localizer import LocalizerConfig, preset_path
    from tagloc.markers.database import load_marker_db
    from tagloc.sim.world import load_world, rasterize

    tmp, run, _ = sim_bag
    grid = rasterize(load_world("cedri"))
    db = load_marker_db("cedri")
    cfg = LocalizerConfig.from_yaml(preset_path("cedri_tracking"))
    start = run.ground_truth["base_in_map"][0] + [0.15, -0.1, math.radians(4.0)]
    bag_err, direct_err, fixes = [], [], []
    for seed in (5, 6, 7, 8):
        res = localize_recording(tmp / "run.bag", grid, tmp / f"out{seed}", cfg, markers=db, initial_pose=start,
                                 seed=seed)
        s = res.stats
        assert s["frames"] == len(run.camera["stamp"]) and s["fixes_applied"] >= 1
        assert s["err_scored"] == s["scans"] == len(run.scans["stamp"])
        if seed == 5:
            _check_images(tmp / f"out{seed}" / "run.mcap", run)
        err, applied = _in_process(run, grid, db, cfg, start, seed)
        bag_err.append(s["err_mean_m"])
        direct_err.append(err)
        fixes.append((s["fixes_applied"], applied))
    assert np.mean(bag_err) == pytest.approx(np.mean(direct_err), rel=0.10)
    bag_fixes, direct_fixes = np.sum(fixes, axis=0)
    assert bag_fixes == pytest.approx(direct_fixes, rel=0.10)


def test_markers_detect_on_the_bag(sim_bag, capsys):
    """``tagloc markers detect RUN.bag``: one record per frame; the fixes agree with the simulator's ground truth."""
    import json

    from tagloc.cli import main

    tmp, run, _ = sim_bag
    assert main(["markers", "detect", str(tmp / "run.bag"), "--db", "cedri", "--json"]) == 0
    records = json.loads(capsys.readouterr().out)
    stamps = run.camera["stamp"]
    assert len(records) == len(stamps)
    np.testing.assert_allclose([r["stamp"] for r in records], stamps, atol=1e-9)
    fixed = [(r["stamp"], r["base_in_map"]) for r in records if r["base_in_map"] is not None]
    assert len(fixed) >= len(records) // 2
    gt_t, gt = run.ground_truth["stamp"], run.ground_truth["base_in_map"]
    for t, pose in fixed:
        k = int(np.argmin(np.abs(gt_t - t)))
        assert np.hypot(pose[0] - gt[k, 0], pose[1] - gt[k, 1]) < 0.1
    assert main(["markers", "detect", str(tmp / "run.bag"), "nope.png"]) == 1  # image files need --camera
    assert "--camera is required" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["fiducials", "alvar"])
def test_detections_made_elsewhere_correct_the_filter(sim_bag, kind):
    """A bag with FiducialTransformArray (aruco_detect) or AlvarMarkers (ar_track_alvar) instead of images:
    each message goes to ``on_fix``; exact detections from ground truth (0.023 m mean error, against 0.076 m for
    AMCL alone from the same 0.36 m start error)."""
    from tagloc.geometry import invert, transform_from_se2, transform_from_xyzrpy
    from tagloc.io.bagwriter import RecordingWriter
    from tagloc.localizer import LocalizerConfig, preset_path
    from tagloc.markers.camera import camera_preset
    from tagloc.markers.database import load_marker_db
    from tagloc.sim.world import load_world, rasterize

    tmp, run, _ = sim_bag
    db = load_marker_db("cedri")
    cam = run.meta["camera"]
    camera_in_base = transform_from_xyzrpy(*cam["camera_in_base"])
    lz = run.scans
    path = tmp / f"{kind}.bag"
    gt_t, gt = run.ground_truth["stamp"], run.ground_truth["base_in_map"]
    with RecordingWriter(path, "ros1") as w:
        w.tf(gt_t[0], [("base_link", "laser", transform_from_se2(lz["laser_in_base"])),
                       ("base_link", "camera", camera_in_base)], topic="/tf_static")
        w.camera_info(gt_t[0], camera_preset(cam["camera"]))
        for k, t in enumerate(run.odom["stamp"]):
            w.odom(t, run.odom["base_in_odom"][k])
            w.odom(t, gt[k], topic="/base_pose_ground_truth", frame_id="map")
        for k, t in enumerate(lz["stamp"]):
            w.scan(t, lz["ranges"][k], float(lz["angle_min"]), float(lz["angle_increment"]),
                   float(lz["range_min"]), float(lz["range_max"]))
        for t in run.camera["stamp"]:
            camera_in_map = transform_from_se2(gt[int(np.argmin(np.abs(gt_t - t)))]) @ camera_in_base
            seen = [(m.id, invert(camera_in_map) @ m.marker_in_map()) for m in db]
            seen = [(i, m) for i, m in seen if np.hypot(*m[:2, 3]) < 1.0]
            (w.fiducials if kind == "fiducials" else w.alvar)(t, seen)
    cfg = LocalizerConfig.from_yaml(preset_path("cedri_tracking"))
    start = gt[0] + [0.3, -0.2, math.radians(5.0)]
    res = localize_recording(path, rasterize(load_world("cedri")), tmp / f"out_{kind}", cfg, markers=db,
                             initial_pose=start, seed=1)
    s = res.stats
    assert s["topics"]["fiducials"] == ("/fiducial_transforms" if kind == "fiducials" else "/ar_pose_marker")
    assert s["fixes_applied"] >= 5 and s["frames"] >= s["fixes_applied"]
    alone = localize_recording(path, rasterize(load_world("cedri")), tmp / f"out_{kind}_amcl", cfg,
                               initial_pose=start, seed=1).stats
    assert alone["fixes_applied"] == 0 and s["err_mean_m"] < 0.5 * alone["err_mean_m"]
