"""The fault matrix's recovery measure (the runs themselves: benchmarks/faults.py, minutes each)."""

import numpy as np

from tagloc.bench.faults import FAULTS, recovery


def test_recovery_is_the_first_time_the_error_stays_below_0_1_m():
    t = np.arange(0.0, 10.0, 0.5)
    err = np.full(t.size, 0.05)
    err[(t >= 2.0) & (t < 6.0)] = 0.4
    err[t == 4.0] = 0.05  # a dip that does not last
    assert recovery(t, err, start=3.0, fix_t=5.0) == (3.0, 1.0)  # back at t = 6
    assert recovery(t, err, start=7.0, fix_t=None) == (0.0, None)
    err[-1] = 0.2
    assert recovery(t, err, start=3.0, fix_t=5.0) == (None, None)
    assert sorted(FAULTS) == [f"F{k}" for k in range(1, 9)]
