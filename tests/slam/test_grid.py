import numpy as np
import pytest

from tagloc.slam.grid import ProbabilityGrid


def test_frozen_grid_keeps_probabilities_and_refuses_scans():
    g = ProbabilityGrid((0.0, 0.0), (20, 20), 0.1, hit_probability=0.65, miss_probability=0.45)
    g.insert(np.array([0.05, 0.05]), np.array([[1.05, 0.05]]), np.zeros((0, 2)))
    assert g.prob[0, 10] == pytest.approx(0.65, abs=1e-6)  # one hit: the hit probability
    assert g.prob[0, 5] == pytest.approx(0.45, abs=1e-6)  # crossed once: the miss probability
    before = g.prob.copy()
    g.freeze()
    np.testing.assert_array_equal(g.prob, before)
    with pytest.raises(ValueError, match="frozen"):
        g.insert(np.array([0.05, 0.05]), np.array([[1.05, 0.05]]), np.zeros((0, 2)))
