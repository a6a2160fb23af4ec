import numpy as np
import pytest

from tagloc.errors import FormatError, InputError
from tagloc.io import read_relations, read_tum, write_tum
from tests.conftest import shared_path


def test_tum_roundtrip(tmp_path):
    rng = np.random.default_rng(4)
    times = 976052857.337530 + np.arange(50) * 0.2
    poses = np.column_stack([rng.normal(size=(50, 2)) * 10, rng.uniform(-np.pi, np.pi, 50)])
    path = write_tum(tmp_path / "t.tum", times, poses, header="test")
    t2, p2 = read_tum(path)
    np.testing.assert_allclose(t2, times, atol=1e-6, rtol=0)
    np.testing.assert_allclose(p2[:, :2], poses[:, :2], atol=1e-9)
    np.testing.assert_allclose(np.angle(np.exp(1j * (p2[:, 2] - poses[:, 2]))), 0, atol=1e-8)


def test_tum_bad_rows(tmp_path):
    path = tmp_path / "bad.tum"
    path.write_text("# c\n1 0 0 0 0 0 0 1\n2 0 0 0 0 0\n")
    with pytest.raises(FormatError, match="bad.tum:3: TUM row needs 8 numbers"):
        read_tum(path)
    path.write_text("1 0 0 0 0 0 0 0\n")
    with pytest.raises(FormatError, match=":1: zero quaternion"):
        read_tum(path)
    with pytest.raises(InputError):
        write_tum(tmp_path / "x.tum", [0.0], [[0.0, np.nan, 0.0]])


def test_relations_bad_line(tmp_path):
    path = tmp_path / "r.relations"
    path.write_text("1 2 0 0 0 0 0 0\n3 4 0 0 0\n")
    with pytest.raises(FormatError, match="r.relations:2: a relation needs 8 numbers"):
        read_relations(path)


def test_intel_relations():
    rel = read_relations(shared_path("datasets", "intel-lab", "intel.relations"))
    assert len(rel) == 2984
    assert rel.t1[0] == pytest.approx(976052905.167303)
    np.testing.assert_allclose(rel.delta[0], [-0.056990, -0.128430, -1.682210])
