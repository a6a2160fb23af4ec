import json
import math

import numpy as np
import pytest

from tagloc.cli import main
from tagloc.errors import InputError
from tagloc.eval import match_times, relation_errors
from tagloc.io import read_carmen, read_relations, write_tum
from tagloc.io.relations import Relations
from tests.conftest import shared_path


def _rel(rows):
    a = np.array(rows, float)
    return Relations(t1=a[:, 0], t2=a[:, 1], delta=a[:, 2:5], lines=np.arange(1, len(a) + 1))


def test_hand_computed_case():
    # pose(1) = (1, 0, 90°), pose(2) = (1, 2, 90°): δ_est = (2, 0, 0) in the frame of pose(1).
    times = np.array([2.0, 1.0, 3.0])
    poses = np.array([[1.0, 2.0, math.pi / 2], [1.0, 0.0, math.pi / 2], [0.0, 0.0, 0.0]])
    # δ_ref = (2, 0.3, 10°): ε = δ_ref⁻¹ ⊕ δ_est has |ε_xy| = 0.3 m and |ε_yaw| = 10°.
    # δ_ref = (0, 0, 0) between t=1 and t=3: pose(3) in pose(1) = (0, 1, -90°) → 1 m, 90°.
    rel = _rel([[1.0, 2.0, 2.0, 0.3, math.radians(10)], [1.00005, 3.0, 0, 0, 0], [1.0, 7.0, 0, 0, 0]])
    res = relation_errors(times, poses, rel)
    assert res.relations_used == 2
    assert res.relations_unmatched == 1 and res.unmatched_lines == (3,)
    assert res.trans_abs_mean_m == pytest.approx((0.3 + 1.0) / 2)
    assert res.trans_abs_std_m == pytest.approx(0.35)
    assert res.trans_sq_mean_m2 == pytest.approx((0.09 + 1.0) / 2)
    assert res.rot_abs_mean_deg == pytest.approx(50.0)
    assert res.rot_abs_std_deg == pytest.approx(40.0)
    assert res.rot_sq_mean_deg2 == pytest.approx((100 + 8100) / 2)


def test_match_times_tolerance():
    idx = match_times([0.99995, 2.0003, 3.0], [1.0, 2.0, 3.0], tolerance=1e-4)
    assert list(idx) == [0, -1, 2]


def test_nothing_matches_is_an_error():
    with pytest.raises(InputError, match="no relation matches"):
        relation_errors([0.0, 1.0], np.zeros((2, 3)), _rel([[5.0, 6.0, 0, 0, 0]]))


@pytest.mark.parametrize(
    "folder, name, trans, rot, n",
    [("intel-lab", "intel", 7.370, 39.17, 2984), ("aces", "aces", 0.549, 2.33, 1279)],
)
def test_raw_odometry_baseline_via_cli(tmp_path, capsys, folder, name, trans, rot, n):
    log = read_carmen(shared_path("datasets", folder, f"{name}.clf.bz2"))
    rel_path = shared_path("datasets", folder, f"{name}.relations")
    traj = write_tum(tmp_path / "odom.tum", log.scan_times, log.odom_poses)
    out = tmp_path / "err.json"
    assert main(["eval", "relations", str(traj), "--relations", str(rel_path), "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["trans_abs_mean_m"] == pytest.approx(trans, rel=0.01)
    assert res["rot_abs_mean_deg"] == pytest.approx(rot, rel=0.01)
    assert res["relations_used"] == n and res["relations_unmatched"] == 0
    assert len(read_relations(rel_path)) == n
    assert "relations used" in capsys.readouterr().out
