"""Rendered image -> detection -> marker fix -> correction of a (kidnapped) particle set."""

import numpy as np

from tagloc.correction.policies import PolicyConfig
from tagloc.correction.triggers import CorrectorConfig, MarkerCorrector
from tagloc.markers.database import load_marker_db
from tagloc.markers.detection import DetectorConfig, MarkerDetector
from tagloc.markers.localize import MarkerLocalizer, MarkerLocalizerConfig
from tagloc.sim.camera import CeilingCamera, CeilingCameraConfig
from tests.correction.particles import particle_filter


def test_kidnapped_filter_recovers_from_one_rendered_marker():
    db = load_marker_db("cedri")
    config = CeilingCameraConfig.realistic()
    cam = CeilingCamera(config, markers=db)
    loc = MarkerLocalizer(
        MarkerLocalizerConfig(), cam.camera, config.camera_in_base, db, MarkerDetector(DetectorConfig(), cam.camera)
    )
    rng = np.random.default_rng(61)
    truth = np.array([10.4, 0.1, 2.0])  # under marker 7 (10.5, 0)
    # The filter is sure the robot is 5 m away (kidnapped).
    f = particle_filter(truth + [-5.0, 0.0, 0.0] + rng.normal(0, [0.05, 0.05, 0.02], (1000, 3)), rng=rng)
    _, fix = loc.locate(cam.render(truth, rng, turn_rate=0.3))
    assert fix is not None and fix.marker_ids == (7,)
    corrector = MarkerCorrector(CorrectorConfig(trigger="always", policy=PolicyConfig(policy="fuse+inject")), rng)
    event = corrector.on_frame(f, fix)
    assert event.action == "inject"
    est = f.estimate()
    assert np.linalg.norm(est.pose[:2] - truth[:2]) < 0.02
    assert abs(est.pose[2] - truth[2]) < 0.02
    # The next frames fuse softly and keep it there.
    for _ in range(3):
        _, fix = loc.locate(cam.render(truth, rng))
        assert corrector.on_frame(f, fix).action == "fuse"
    assert np.linalg.norm(f.estimate().pose[:2] - truth[:2]) < 0.02
