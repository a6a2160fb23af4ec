"""``tagloc map`` on BreezySLAM Mines logs (no ground truth: the trajectory is measured against its own scans)."""

import json
import math

import numpy as np
import pytest

from tagloc.cli import main
from tagloc.errors import ConfigError, FormatError
from tagloc.experiments.mapping import map_log
from tagloc.experiments.scanfit import scan_fit
from tagloc.io import load_robot, read_mines, read_tum
from tests.conftest import shared_path

N_LINES = 150


@pytest.fixture(scope="module")
def exp1_prefix(tmp_path_factory):
    """The first 150 lines of exp1.dat (14.7 s)."""
    src = shared_path("datasets", "breezyslam-mines", "exp1.dat")
    with open(src) as fh:
        head = [next(fh) for _ in range(N_LINES)]
    path = tmp_path_factory.mktemp("mines") / "exp1_150.dat"
    path.write_text("".join(head))
    return path


def test_map_fits_the_scans_better_than_wheel_odometry(exp1_prefix, tmp_path):
    """SLAM's trajectory puts more scan end points on its map's walls than the raw odometry does on its own.

    Measured at 140c208: 0.667 of the end points against 0.380 (docs/slam.md, "BreezySLAM Mines logs").
    """
    result, stats = map_log(exp1_prefix, tmp_path / "out")
    assert stats["scans"] == N_LINES and stats["robot"]["half_axle"] == 0.165
    for name in ("map.yaml", "map.pgm", "trajectory.tum", "stats.json"):
        assert (tmp_path / "out" / name).is_file()
    log = read_mines(exp1_prefix)
    times, poses = read_tum(tmp_path / "out" / "trajectory.tum")
    np.testing.assert_allclose(times, log.scan_times, atol=1e-6)
    k = result.node_scans
    slam = scan_fit(poses[k], log.ranges[k], log.angles, log.valid[k], log.laser_in_base)
    odom = scan_fit(log.odom_poses[k], log.ranges[k], log.angles, log.valid[k], log.laser_in_base)
    assert slam["fit"] > odom["fit"] + 0.15, (slam, odom)


URG_FIRST = math.radians((44 - 384) * 360 / 1024)


@pytest.mark.parametrize("other, margin", [
    ({"first_beam_angle": -URG_FIRST, "beam_increment": -2 * math.pi / 1024}, 0.1),  # beams clockwise
    ({"laser_x": -0.145}, 0.05),  # laser behind the axle
    ({"detection_margin": 0}, 0.1),  # the outer beams, which see the rover's body, used
])
def test_odometry_agrees_best_with_the_upstream_geometry(exp1_prefix, other, margin):
    """The wheel odometry's scans fit their own map better with the documented geometry than with its mirror.

    Measured at 140c208 on the 150 lines (all scans): 0.459 against 0.258 (clockwise), 0.348 (laser
    behind), 0.275 (no detection margin).
    """
    fits = []
    for robot in (load_robot(), load_robot(None, other)):
        log = read_mines(exp1_prefix, robot)
        fits.append(scan_fit(log.odom_poses, log.ranges, log.angles, log.valid, log.laser_in_base)["fit"])
    assert fits[0] > fits[1] + margin, fits


def test_cli_robot_override(exp1_prefix, tmp_path):
    yaml = tmp_path / "rover.yaml"
    yaml.write_text("half_axle: 0.152  # a user's own measurement\n")
    out = tmp_path / "out"
    assert main(["map", str(exp1_prefix), "--out", str(out), "--robot", str(yaml), "--quiet"]) == 0
    stats = json.loads((out / "stats.json").read_text())
    assert stats["robot"]["half_axle"] == 0.152 and stats["robot"]["wheel_radius"] == 0.077
    assert main(["map", str(exp1_prefix), "--out", str(out), "--force", "--robot", "r2d2", "--quiet"]) == 1


def test_a_bad_line_is_named_through_tagloc_map(tmp_path):
    line = " ".join(["1000000"] + ["0"] * 706)
    path = tmp_path / "log.dat"
    path.write_text(line + "\n" + line + "\n")
    with pytest.raises(FormatError, match=r"log\.dat:2: timestamp 1000000 .* is not after"):
        map_log(path, tmp_path / "out")


def test_unknown_format_lists_the_formats_read(tmp_path):
    path = tmp_path / "scan.txt"
    path.write_text("1 2 3\n")
    with pytest.raises(FormatError, match=r"unsupported log format; tagloc map reads CARMEN logs .*BreezySLAM Mines "
                       r"logs .*recordings .*simulator run directories"):
        map_log(path, tmp_path / "out")


def test_robot_on_a_log_with_its_own_odometry_is_an_error(tmp_path, capsys):
    path = tmp_path / "log.clf"
    path.write_text("ODOM 0 0 0 0 0 0 1.0 host 1.0\n")
    with pytest.raises(ConfigError, match=r"--robot describes a BreezySLAM Mines log's rover"):
        map_log(path, tmp_path / "out", robot=load_robot())
    assert main(["map", str(path), "--out", str(tmp_path / "out2"), "--robot", "mines-rover", "--quiet"]) == 1
    assert "--robot describes" in capsys.readouterr().err
    assert not (tmp_path / "out").exists() and not (tmp_path / "out2").exists()
