import numpy as np
import pytest

from tagloc.experiments.metrics import aggregate, error_stats, first_converged, gain, run_metrics


def test_error_stats_hand_case():
    s = error_stats(np.array([0.0, 3.0, 4.0]))
    assert s["err_min_m"] == 0.0 and s["err_max_m"] == 4.0
    assert s["err_mean_m"] == pytest.approx(7 / 3)
    assert s["err_rmse_m"] == pytest.approx(np.sqrt(25 / 3))
    assert s["err_p95_m"] == pytest.approx(3.9)


def test_gain_matches_dissertation_table_6_1():
    # Table 6.1, trajectory 1: 0.56 -> 0.01 gives 98.21 %
    assert gain(0.56, 0.01) == pytest.approx(98.21, abs=0.01)
    assert gain(None, 0.1) is None


def test_first_converged_uses_covariance_or_fix():
    covs = np.stack([np.diag([4.0, 4.0, 1.0]), np.diag([0.01, 0.3, 0.001]), np.diag([0.01, 0.01, 0.001])])
    assert first_converged(covs) == 2
    assert first_converged(covs, fixes=np.array([False, True, False])) == 1
    assert first_converged(covs[:2]) is None


def test_run_metrics_starts_at_convergence_and_reports_the_stretch_before():
    t = np.arange(4.0)
    gt = np.zeros((4, 3))
    est = np.array([[5.0, 0, 0], [0.3, 0.4, 0], [0.0, 0.1, 0.1], [0, 0, -0.1]])
    m = run_metrics(t, est, gt, start=2, distance=np.array([0.0, 1.0, 2.0, 3.0]))
    assert m["err_mean_m"] == pytest.approx(0.05)
    assert m["err_max_m"] == pytest.approx(0.1)
    assert m["heading_err_mean_deg"] == pytest.approx(np.degrees(0.1))
    assert m["first_fix_s"] == 2.0 and m["first_fix_distance_m"] == 2.0
    assert m["before_fix_err_mean_m"] == pytest.approx(2.75)
    never = run_metrics(t, est, gt, start=None, distance=t)
    assert never["err_mean_m"] is None and never["first_fix_s"] is None


def test_aggregate_worst_max_and_mean_over_seeds():
    base = dict(scenario="S1", route=1, goal_reached=True, first_fix_s=0.0, corrections_accepted=0,
                corrections_rejected=0, err_min_m=0.0, err_rmse_m=0.1, err_p95_m=0.2, heading_err_mean_deg=1.0)
    runs = [dict(base, seed=0, err_mean_m=0.1, err_max_m=0.5), dict(base, seed=1, err_mean_m=0.3, err_max_m=0.4)]
    (s,) = aggregate(runs)
    assert s["seeds"] == 2 and s["err_max_m"] == 0.5
    assert s["err_mean_m"] == pytest.approx(0.2) and s["err_mean_std_m"] == pytest.approx(0.1)
