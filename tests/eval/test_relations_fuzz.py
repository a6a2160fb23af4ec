"""Regressions the fuzzing of the relation metric found (property tests: tests/io/test_relations_tum_fuzz.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tagloc.errors import InputError
from tagloc.eval.relations import relation_errors
from tagloc.io.relations import Relations

REL = Relations(np.array([0.0]), np.array([1.0]), np.array([[1.0, 0.0, 0.0]]), np.array([1]))


@pytest.mark.parametrize("where", [(0, 0), (1, 2)])
def test_non_finite_pose_is_an_input_error(where):
    # A NaN/inf pose gave a RuntimeWarning and NaN errors in the report.
    poses = np.zeros((2, 3))
    poses[where] = math.inf
    with pytest.raises(InputError, match="must be finite"):
        relation_errors([0.0, 1.0], poses, REL)


@pytest.mark.parametrize("tolerance", [math.nan, -1.0])
def test_bad_tolerance_is_an_input_error(tolerance):
    with pytest.raises(InputError, match="tolerance"):
        relation_errors([0.0, 1.0], np.zeros((2, 3)), REL, tolerance)
