"""Replay of the shared hallway log, scored by our scorer and cross-checked with the peer's."""

import importlib.util

import numpy as np
import pytest

from tagloc.bench.amcl import aggregate, bench_config, load_log, replay, score_run
from tagloc.errors import FormatError, InputError
from tests.conftest import shared_path


@pytest.fixture(scope="module")
def log():
    return load_log(shared_path("bench", "data", "hallway_log.npz"))


def _peer_score_run():
    path = shared_path("bench", "peer_nav2_amcl.py")
    spec = importlib.util.spec_from_file_location("peer_nav2_amcl", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.score_run


def test_short_tracking_replay_is_accurate_and_scored_like_the_peer(log):
    cfg = bench_config("tracking", "likelihood_field", 500, 60)
    run = replay(log, cfg, "tracking", seed=1, max_updates=60)
    ours = score_run(log, run, len(log["scans"]))
    assert ours["updates"] == 60 and ours["full_route"] is False and ours["converged"] is None
    assert ours["err_m"]["mean"] < 0.05 and ours["err_m"]["max"] < 0.15
    assert ours["heading_err_deg"]["mean_abs"] < 1.5
    peer = _peer_score_run()(log, run, len(log["scans"]))
    assert ours == peer


def test_scorer_matches_the_peer_on_a_full_route_with_a_late_settle(log):
    k = len(log["scans"])
    rng = np.random.default_rng(9)
    est = log["gt_poses"] + rng.normal(0, 0.02, (k, 3))
    est[:40, :2] += 2.0  # lost for the first 40 updates
    run = dict(dt=rng.uniform(1e-4, 2e-3, k), est=est, cov_xy=rng.random(k))
    ours = score_run(log, run, k)
    assert ours == _peer_score_run()(log, run, k)
    assert ours["converged"] is True and ours["settled_at_update"] == 40
    summary = aggregate([dict(model="m", mode="global", particles=1, max_beams=2, beams_used=2,
                              particles_final=1, **ours)])
    assert summary[0]["converged"] == 1 and summary[0]["settled_median_m"] == ours["settled_at_distance_m"]


def test_bad_logs_are_one_line_errors(tmp_path):
    with pytest.raises(InputError, match="log not found"):
        load_log(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    np.savez(bad, map=np.zeros((2, 2)))
    with pytest.raises(FormatError, match="lacks key"):
        load_log(bad)
