"""``tagloc map`` on the Freiburg hospital's ROS bag against its CARMEN log (issue 11: within 5 % in relation error).

The two readers give SLAM the same arrays (tests/io/test_recordings.py; the odometry headings up to one
bit apart), so the two runs must give the same trajectory, not just a close relation error. The whole
log takes minutes per input on a loaded 2-core machine, so the suite maps the first 300 scans (the
first ~5 min of data, 117 relations) of each through the same SLAM call; the full-log figures come
from ``benchmarks/recordings_vs_carmen.py`` (docs/recordings.md).
"""

import numpy as np
import pytest

from tagloc.eval import relation_errors
from tagloc.experiments.mapping import slam_config
from tagloc.io import read_carmen, read_relations
from tagloc.io.recordings import read_laser_log
from tagloc.slam.mapper import run_slam
from tests.conftest import shared_path

PREFIX = 300


def _prefix_run(log, relations):
    cfg = slam_config("default")
    n = PREFIX
    result = run_slam(log.scan_times[:n], log.ranges[:n], log.angles[:n], log.valid[:n], log.odom_poses[:n],
                      log.laser_in_base, cfg)
    return result, relation_errors(result.times, result.poses, relations)


def test_fr_clinic_bag_maps_as_its_carmen_log():
    folder = shared_path("datasets", "fr-clinic")
    relations = read_relations(folder / "fr-clinic.relations")
    bag_run, bag = _prefix_run(read_laser_log(folder / "fr-clinic_robotlaser.sort.bag"), relations)
    clf_run, clf = _prefix_run(read_carmen(folder / "fr-clinic_robotlaser.clf.bz2"), relations)
    assert bag.relations_used == clf.relations_used == 117
    np.testing.assert_array_equal(bag_run.times, clf_run.times)
    np.testing.assert_allclose(bag_run.poses, clf_run.poses, rtol=0, atol=1e-9)
    assert bag.trans_abs_mean_m == pytest.approx(clf.trans_abs_mean_m, rel=1e-6)  # the issue asks for 5 %
    assert bag.rot_abs_mean_deg == pytest.approx(clf.rot_abs_mean_deg, rel=1e-6)
