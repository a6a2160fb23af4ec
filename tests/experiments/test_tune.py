"""tagloc tune on a tiny budget: the study is stored, resumes, and writes a best config that loads; on the
simulator and on a prefix of a real log (Intel) against tagloc map's trajectory."""

import csv
import dataclasses
import logging
import shutil

import numpy as np
import pytest

from tagloc.errors import ConfigError, InputError
from tagloc.experiments.experiment import run_task
from tagloc.experiments.runner import RunSpec
from tagloc.experiments.scenarios import SCENARIOS
from tagloc.experiments.tune import base_amcl, log_score, parse_space, replay_task, score, tune, tune_log
from tagloc.localizer import LocalizerConfig
from tests.conftest import shared_path

SPACE = {"odom_alpha1": [0.01, 0.5], "laser_sigma_hit": [0.05, 0.3, "log"], "max_particles": [500, 3000]}


@pytest.fixture(scope="module")
def scheduler():
    """A real two-worker local cluster, reached by address as a lab's scheduler would be."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=":0",
                      silence_logs=logging.ERROR) as cluster:
        yield cluster.scheduler_address


def _study(out):
    import optuna

    return optuna.load_study(study_name="tagloc-tune", storage=f"sqlite:///{out / 'study.db'}")


def test_tune_stores_resumes_and_writes_the_best_config(scheduler, tmp_path):
    from optuna.trial import TrialState

    out = tmp_path / "tune"
    args = (parse_space(SPACE), SCENARIOS["S1"], [1], 1)
    first = tune(*args, 2, out, scheduler=scheduler, waypoints=3, progress=False)
    trials = _study(out).get_trials()
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 2
    values = [t.value for t in trials]
    assert values[0] != values[1]  # each trial's parameters reach its runs' Localizer
    assert first["best"]["value_tuning_seeds"] == min(values)
    # best.yaml is a Localizer config holding the best trial's parameters.
    cfg = LocalizerConfig.from_yaml(out / "best.yaml")
    best = first["best"]["params"]
    assert {k: getattr(cfg.amcl, k) for k in best} == best
    assert cfg.amcl == dataclasses.replace(base_amcl(SCENARIOS["S1"]), **best)
    # Its score comes back when the run is redone here, outside Dask.
    again = run_task((RunSpec(SCENARIOS["S1"], 1, 0, waypoints=3), cfg.amcl))
    assert score("mean", [again]) == first["best"]["value_tuning_seeds"]
    ev = first["evaluation"]
    assert ev["seeds_unseen"] == [1, 1] and ev["tuned_unseen"]["runs"] == 1
    assert 0 < ev["tuned_unseen"]["value"] < 0.2 and 0 < ev["preset_unseen"]["value"] < 0.2
    # An interrupted study: a trial left RUNNING is failed, not counted, and the study goes on to 3.
    _study(out).ask()
    tune(*args, 3, out, scheduler=scheduler, waypoints=3, progress=False)
    trials = _study(out).get_trials()
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 2 + [TrialState.FAIL, TrialState.COMPLETE]
    assert [t.value for t in trials[:2]] == values
    with open(out / "trials.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["state"] for r in rows] == ["COMPLETE", "COMPLETE", "FAIL", "COMPLETE"]
    assert [float(r["value"]) for r in rows[:2]] == values
    assert (out / "figures" / "history.png").stat().st_size > 1000
    assert (out / "figures" / "importances.png").stat().st_size > 1000
    with pytest.raises(ConfigError, match="another setup"):
        tune(*args, 3, out, objective="p95", scheduler=scheduler, waypoints=3, progress=False)


def test_score_mean_p95_and_goal():
    t = np.arange(20) * 0.1
    gt = np.zeros((20, 3))
    est = gt.copy()
    est[:, 0] = np.arange(20) * 0.01  # errors 0, 0.01, ..., 0.19 m
    runs = [({"goal_reached": True}, {"est": est, "gt": gt, "t": t}),
            ({"goal_reached": False}, {"est": gt, "gt": gt, "t": t})]
    err = np.concatenate([np.arange(20) * 0.01, np.zeros(20)])
    assert score("mean", runs) == pytest.approx(err.mean(), abs=1e-15)
    assert score("p95", runs) == pytest.approx(np.percentile(err, 95), abs=1e-15)
    assert score("goal", runs) == 0.5


def test_bad_search_spaces():
    with pytest.raises(ConfigError, match="unknown parameter 'odom_alpha9'"):
        parse_space({"odom_alpha9": [0, 1]})
    with pytest.raises(ConfigError, match="low < high"):
        parse_space({"odom_alpha1": [0.5, 0.1]})
    with pytest.raises(ConfigError, match="low > 0 with log"):
        parse_space({"odom_alpha1": [0.0, 0.1, "log"]})
    with pytest.raises(ConfigError, match="integer parameter"):
        parse_space({"max_particles": [100.5, 2000]})
    with pytest.raises(ConfigError, match="distinct str choices"):
        parse_space({"laser_model_type": ["beam", 3]})
    space = parse_space({"laser_model_type": ["beam", "likelihood_field"], "max_particles": [100, 2000]})
    assert [(p.kind, p.choices, p.low, p.high) for p in space] == [
        ("choice", ("beam", "likelihood_field"), None, None), ("int", (), 100.0, 2000.0)]


def test_tune_on_a_real_log_against_its_slam_trajectory(scheduler, tmp_path):
    """The Intel lab's first 60 s (3 m driven): tagloc map gives the map and the reference trajectory,
    and each trial replays the log through the Localizer (tagloc localize) and is scored against it."""
    from optuna.trial import TrialState

    from tagloc.experiments.recordings import cut_recording, map_recording
    from tagloc.io.tum import read_tum
    from tagloc.slam.config import SlamConfig

    bag = tmp_path / "intel60.bag"
    intel = shared_path("datasets", "intel-lab", "intel.sort.bag")
    with pytest.raises(InputError, match="need 0 <= start < end"):
        cut_recording(intel, bag, 60.0, 10.0)
    assert cut_recording(intel, bag, 0.0, 60.0) == 306
    map_recording(bag, tmp_path / "map", SlamConfig())
    ref = read_tum(tmp_path / "map" / "trajectory.tum")
    assert len(ref[0]) > 250
    space = parse_space({"laser_sigma_hit": [0.05, 0.3, "log"], "update_min_d": [0.05, 0.3]})
    out = tmp_path / "tune"
    args = (space, bag, tmp_path / "map" / "map.yaml", tmp_path / "map" / "trajectory.tum", 1)
    first = tune_log(*args, 2, out, scheduler=scheduler, progress=False)
    trials = _study(out).get_trials()
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 2
    values = [t.value for t in trials]
    assert values[0] != values[1] and first["best"]["value_tuning_seeds"] == min(values)
    # On its own SLAM map the replay follows the SLAM trajectory to centimetres.
    assert 0.005 < min(values) < 0.2
    cfg = LocalizerConfig.from_yaml(out / "best.yaml")
    assert cfg == dataclasses.replace(LocalizerConfig(), amcl=dataclasses.replace(
        LocalizerConfig().amcl, **first["best"]["params"]))
    # The best trial's score comes back from a replay here, outside Dask.
    again = replay_task((str(bag), str(tmp_path / "map" / "map.yaml"), cfg, tuple(ref[1][0]), 0))
    assert len(again[0]) == len(ref[0])
    assert log_score("mean", [again], *ref) == first["best"]["value_tuning_seeds"]
    ev = first["evaluation"]
    assert ev["tuned_unseen"]["err_scored"] == len(ref[0]) and 0 < ev["preset_unseen"]["value"] < 0.2
    # Resumed to 3 trials; another log, map or reference is another study.
    tune_log(*args, 3, out, scheduler=scheduler, progress=False)
    assert [t.value for t in _study(out).get_trials()][:2] == values and len(_study(out).get_trials()) == 3
    shutil.copy(tmp_path / "map" / "trajectory.tum", tmp_path / "other.tum")
    with pytest.raises(ConfigError, match="another setup"):
        tune_log(*args[:3], tmp_path / "other.tum", 1, 3, out, scheduler=scheduler, progress=False)
    with pytest.raises(ConfigError, match="on a recorded log, use mean or p95"):
        tune_log(*args, 3, tmp_path / "goal", objective="goal", scheduler=scheduler, progress=False)


def test_cli_keeps_the_simulator_and_the_log_apart(tmp_path, capsys):
    from tagloc.cli import main

    (tmp_path / "space.yaml").write_text("odom_alpha1: [0.01, 0.5]\n")
    base = ["tune", "--space", str(tmp_path / "space.yaml"), "--trials", "1", "--out", str(tmp_path / "out")]
    cases = [([], "give --scenario (simulated routes) or --log (a recording)"),
             (["--log", "x.bag", "--scenario", "S1", "--routes", "1"], "--scenario, --routes are for the simulator"),
             (["--log", "x.bag", "--map", "m.yaml"], "--log needs --map (the map_server YAML"),
             (["--scenario", "S1", "--reference", "r.tum"], "--reference and --config go with --log")]
    for extra, message in cases:
        assert main(base + extra) == 1
        err = capsys.readouterr().err
        assert message in err, err
    assert not (tmp_path / "out").exists()
