import json

import numpy as np
import pytest

from tagloc.cli import main
from tagloc.sim.camera import CeilingCameraConfig
from tagloc.sim.log import simulate


@pytest.fixture(scope="module")
def route1_run(tmp_path_factory):
    """Route 1 of cedri (about 15 s), LiDAR and the 640×480 ceiling camera."""
    out = tmp_path_factory.mktemp("sim") / "run"
    simulate(out, route="1", seed=3, camera=CeilingCameraConfig(camera="d435i_480"))
    return out


def test_map_sim_run_aligned_to_markers(route1_run, tmp_path):
    out = tmp_path / "map"
    assert main(["map", str(route1_run), "--out", str(out), "--quiet"]) == 0
    stats = json.loads((out / "stats.json").read_text())
    assert stats["config"]["ceres_translation_weight"] == 10.0  # the sim preset is the default for runs
    al = stats["alignment"]
    assert len(al["marker_ids"]) >= 3
    assert al["marker0_offset_m"] < 0.05
    assert al["rms_residual_m"] < 0.05
    assert stats["trajectory_rms_m"] < 0.05
    assert stats["walls"]["wall_rms_m"] < 0.05
    assert stats["walls"]["wall_far_fraction"] < 0.01
    assert stats["marker_frames"]["frames_with_markers"] > 10
    traj = np.loadtxt(out / "trajectory.tum")
    assert traj.shape[1] == 8 and np.all(np.diff(traj[:, 0]) > 0)


def test_sim_run_without_camera_is_not_aligned(tmp_path):
    run = tmp_path / "run"
    simulate(run, route="0:1", seed=1)
    out = tmp_path / "map"
    assert main(["map", str(run), "--out", str(out), "--preset", "sim", "--quiet"]) == 0
    stats = json.loads((out / "stats.json").read_text())
    assert stats["alignment"] is None
    assert stats["marker_frames"] == {"frames": 0}
