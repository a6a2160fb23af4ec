"""The consistency check with a surveyed marker's own covariance.

A fix of a surveyed marker carries the marker's covariance (``MarkerObservation.marker_cov``,
tagloc.markers.localize), and MarkerCorrector.screen judges the fix with it: a misplaced marker is
still flagged, a marker that is off by less than its survey says is not.
"""

import dataclasses
import math

import numpy as np
import pytest

from tagloc.correction.policies import PolicyConfig, floored_cov
from tagloc.correction.triggers import CorrectorConfig, MarkerCorrector
from tagloc.geometry import invert, transform_from_se2, transform_from_xyzrpy
from tagloc.markers.camera import camera_preset
from tagloc.markers.database import Marker, MarkerDatabase
from tagloc.markers.detection import Detection
from tagloc.markers.localize import MarkerLocalizer, MarkerLocalizerConfig

CAM = camera_preset("d435i_480")
CAMERA_IN_BASE = transform_from_xyzrpy(0.0, 0.0, 0.3, 0.0, 0.0, 0.0)
TRUE = Marker(7, 10.5, 0.0, 2.5)
POSES = [np.array(p) for p in ([10.0, -0.2, 0.1], [10.3, 0.3, -0.4], [10.8, 0.1, 0.2], [11.0, -0.3, 3.0])]
ESTIMATE_COV = np.diag([0.01**2, 0.01**2, 0.005**2])


def _detection(base):
    world_in_cam = invert(transform_from_se2(base) @ CAMERA_IN_BASE)
    px = CAM.project(TRUE.corners_in_map() @ world_in_cam[:3, :3].T + world_in_cam[:3, 3])
    side = float(np.mean(np.linalg.norm(px - np.roll(px, 1, axis=0), axis=1)))
    return Detection(TRUE.id, px, side, 190.0, 0.01)


class _Filter:
    """A filter well localized at ``pose``: all MarkerCorrector.screen asks of it."""

    def __init__(self, pose):
        self.pose, self.cov = np.asarray(pose, float), ESTIMATE_COV

    def estimate(self):
        return self


def _flagged(entry: Marker, sigmas, mode="screen") -> tuple[bool, list[float]]:
    """Screen the database ``entry`` (the marker really at TRUE) from POSES, the filter at the truth;
    returns whether it ends flagged and the fixes' d² (floored as the screen floors them)."""
    cov = None if sigmas is None else {entry.id: np.diag(np.square(sigmas))}
    db = MarkerDatabase([entry], pose_covariances=cov)
    loc = MarkerLocalizer(MarkerLocalizerConfig(survey_covariance=mode), CAM, CAMERA_IN_BASE, db)
    policy, corrector, d2 = PolicyConfig(), MarkerCorrector(CorrectorConfig(), np.random.default_rng(0)), []
    for base in POSES:
        o = loc.observe_one(_detection(base))
        assert o.accepted
        corrector.screen(_Filter(base), [o])
        fix_cov = floored_cov(o.screen_cov, policy.min_std_xy, policy.min_std_yaw)
        r = o.base_in_map - base
        d2.append(float(r @ np.linalg.solve(fix_cov + ESTIMATE_COV, r)))
    return corrector.monitor.is_flagged(entry.id), d2


SURVEYED = [0.010, 0.010, 0.002, 0.002, 0.002, math.radians(0.1)]  # a good survey: 1 cm, 0.1°


def test_misplaced_surveyed_marker_is_still_flagged():
    """Marker 7 entered 0.3 m and 10° off (experiment E3's fault), with a 1 cm survey covariance."""
    moved = dataclasses.replace(TRUE, x=TRUE.x + 0.3, yaw=math.radians(10.0))
    assert _flagged(moved, SURVEYED)[0]
    assert _flagged(moved, None)[0]


def test_surveyed_marker_within_its_own_sigma_is_not_flagged():
    """Marker 7 off by 0.15 m where its survey says 0.08 m (1.9 σ): flagged when its fixes ignore
    the survey covariance (d² above χ²₃ 99.9 % at every pose), not with it (d² below 7.81)."""
    off = dataclasses.replace(TRUE, x=TRUE.x + 0.15)
    loose = [0.08, 0.02, 0.002, 0.002, 0.002, math.radians(0.1)]
    flagged, d2 = _flagged(off, None)
    assert flagged and min(d2) > 16.27
    assert _flagged(off, loose, mode="off")[0]
    for mode in ("screen", "fuse"):
        flagged, d2 = _flagged(off, loose, mode)
        assert not flagged and max(d2) < 7.81


@pytest.mark.parametrize("sigmas", [None, SURVEYED])
def test_true_marker_is_not_flagged(sigmas):
    flagged, d2 = _flagged(TRUE, sigmas)
    assert not flagged and max(d2) < 1.0
