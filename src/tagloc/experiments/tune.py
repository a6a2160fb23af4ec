"""``tagloc tune``: search the Localizer's AMCL parameters with Optuna, each trial's runs as Dask tasks.

A trial is one AMCL config: the scenario's preset (``tagloc/data/localizer/cedri_<init>.yaml``)
with the searched parameters replaced. It runs the scenario on every route with seeds
0..N-1 (:func:`tagloc.experiments.experiment.run_task`, one Dask task per run) and scores them
with one objective:

- ``mean`` / ``p95``: mean / 95th percentile of the position error against ground truth over
  every 10 Hz sample of every run, from the start of the run (a global-localization run that
  converges late, or never, counts its error before convergence too); minimised;
- ``goal``: the share of runs that reach their goal (global-localization scenarios); maximised.

:func:`tune_log` tunes on a recorded log instead (a ROS 1/2 bag or MCAP): a trial replays it
through the Localizer with seeds 0..N-1 (:func:`replay_task`, what ``tagloc localize`` does), on a
given map, tracking from the reference trajectory's first pose, and scores the mean or p95 position
error against that reference (a ``tagloc map`` trajectory of the same log, or any TUM file), at
the trajectory's stamps within 50 ms of a reference stamp
(:func:`tagloc.experiments.recordings.trajectory_errors`).

The study lives in ``DIR/study.db`` (Optuna's RDB storage on SQLite): running the same command
again resumes it up to ``--trials`` finished trials. Then the best config is run again on seeds
N..2N-1, which no trial saw, beside the preset on the same seeds (``DIR/tune.json``); on a log the
unseen seeds are the filter's only (the data is the same), and the preset is the starting config.

Outputs under ``DIR``: ``best.yaml`` (a Localizer config: the preset with the best trial's
parameters; ``tagloc experiment --config`` reads it), ``trials.csv``, ``tune.json``,
``figures/history.png`` and ``figures/importances.png``.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import sys
import uuid
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tagloc.atomic import save_figure_atomic
from tagloc.errors import ConfigError
from tagloc.experiments.experiment import run_task
from tagloc.experiments.scenarios import Scenario
from tagloc.filters.amcl import AmclConfig

#: Objective name -> Optuna direction.
OBJECTIVES = {"mean": "minimize", "p95": "minimize", "goal": "maximize"}
SAMPLERS = ("tpe", "random")
STUDY_NAME = "tagloc-tune"


@dataclass(frozen=True)
class Param:
    """One searched parameter: an AmclConfig field (ROS name) and its range or choices.

    ``kind`` is ``float`` or ``int`` (``low``..``high``, log-uniform with ``log``) or ``choice``
    (``choices``, for str and bool parameters).
    """

    name: str
    kind: str
    low: float | None = None
    high: float | None = None
    log: bool = False
    choices: tuple = ()


def parse_space(values, source: str = "search space") -> list[Param]:
    """The search space from its YAML mapping: ``name: [low, high]``, ``name: [low, high, log]`` or, for
    str and bool parameters, ``name: [choice, ...]``. Names are AmclConfig's (ROS amcl's)."""
    if not isinstance(values, dict) or not values:
        raise ConfigError(f"{source}: expected a non-empty mapping of parameter names to ranges")
    fields = {f.name: f.type for f in dataclasses.fields(AmclConfig)}
    space = []
    for name, spec in values.items():
        if name not in fields:
            raise ConfigError(f"{source}: unknown parameter {name!r} (the AMCL parameters of tagloc dump-config)")
        kind = fields[name]
        if not isinstance(spec, list) or not spec:
            raise ConfigError(f"{source}: {name}: expected a list, got {spec!r}")
        if kind in ("str", "bool"):
            bad = [c for c in spec if not isinstance(c, bool if kind == "bool" else str)]
            if bad or len(set(spec)) != len(spec):
                raise ConfigError(f"{source}: {name}: expected distinct {kind} choices, got {spec!r}")
            space.append(Param(name, "choice", choices=tuple(spec)))
            continue
        log = len(spec) == 3 and spec[2] == "log"
        bounds = spec[:2] if log else spec
        if len(bounds) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in bounds):
            raise ConfigError(f"{source}: {name}: expected [low, high] or [low, high, log], got {spec!r}")
        low, high = (float(v) for v in bounds)
        if not (math.isfinite(low) and math.isfinite(high) and low < high) or (log and low <= 0):
            raise ConfigError(f"{source}: {name}: need finite low < high (low > 0 with log), got {spec!r}")
        if kind == "int" and not (low.is_integer() and high.is_integer()):
            raise ConfigError(f"{source}: {name} is an integer parameter, got bounds {spec!r}")
        space.append(Param(name, kind, low, high, log))
    return space


def load_space(path) -> list[Param]:
    """:func:`parse_space` of a YAML file."""
    from tagloc.yamlio import read_yaml

    return parse_space(read_yaml(path, "search space", ConfigError), str(path))


def suggest(trial, space: list[Param]) -> dict:
    """The trial's values of every parameter of ``space``."""
    out = {}
    for p in space:
        if p.kind == "choice":
            out[p.name] = trial.suggest_categorical(p.name, list(p.choices))
        elif p.kind == "int":
            out[p.name] = trial.suggest_int(p.name, int(p.low), int(p.high), log=p.log)
        else:
            out[p.name] = trial.suggest_float(p.name, p.low, p.high, log=p.log)
    return out


def score(objective: str, runs: list[tuple[dict, dict]]) -> float:
    """The objective (module docstring) of a trial's runs: (record, traces) pairs."""
    if objective == "goal":
        return float(np.mean([rec["goal_reached"] for rec, _ in runs]))
    err = np.concatenate([np.hypot(*(tr["est"][:, :2] - tr["gt"][:, :2]).T) for _, tr in runs])
    if not err.size:
        return math.inf
    return float(np.mean(err)) if objective == "mean" else float(np.percentile(err, 95))


def base_amcl(scenario: Scenario) -> AmclConfig:
    """The AMCL part of the scenario's shipped preset, which the trials start from."""
    return _preset(scenario).amcl


def _preset(scenario: Scenario):
    from tagloc.localizer import LocalizerConfig, preset_path

    return LocalizerConfig.from_yaml(preset_path(f"cedri_{scenario.init}"))


@dataclass
class _Sim:
    """Trials on the simulated CeDRI routes: one :func:`run_task` per route and seed."""

    scenario: Scenario
    routes: list
    steer_from: str
    map_path: str | None
    waypoints: int | None

    def base(self):
        return _preset(self.scenario)

    def tasks(self, amcl: AmclConfig, seeds: range) -> list:
        from tagloc.experiments.runner import RunSpec

        return [(run_task, (RunSpec(self.scenario, r, s, steer_from=self.steer_from, map_path=self.map_path,
                                    waypoints=self.waypoints), amcl), f"route{r}-seed{s}")
                for r in self.routes for s in seeds]

    def score(self, objective: str, results: list) -> float:
        return score(objective, results)

    def extra(self, results: list) -> dict:
        return {"goal_reached": float(np.mean([rec["goal_reached"] for rec, _ in results]))}

    def describe(self) -> str:
        return f"scenario {self.scenario.name}, routes {self.routes}; the cedri_{self.scenario.init} preset"


@dataclass
class _Log:
    """Trials on a recorded log: one :func:`replay_task` per seed, scored against the reference."""

    recording: str
    map_path: str
    reference: tuple  # (times (M,), poses (M, 3))
    config: object  # LocalizerConfig the trials start from

    def base(self):
        return self.config

    def tasks(self, amcl: AmclConfig, seeds: range) -> list:
        cfg = dataclasses.replace(self.config, amcl=amcl)
        pose = tuple(float(v) for v in self.reference[1][0])
        return [(replay_task, (self.recording, self.map_path, cfg, pose, s), f"seed{s}") for s in seeds]

    def score(self, objective: str, results: list) -> float:
        return log_score(objective, results, *self.reference)

    def extra(self, results: list) -> dict:
        from tagloc.experiments.recordings import trajectory_errors

        times = np.concatenate([t for t, _ in results])
        return {"err_scored": trajectory_errors(times, np.concatenate([p for _, p in results]),
                                                *self.reference)["err_scored"], "scans": int(times.size)}

    def describe(self) -> str:
        return f"log {Path(self.recording).name} against {len(self.reference[0])} reference poses"


def replay_task(task: tuple) -> tuple[np.ndarray, np.ndarray]:
    """One Dask task: :func:`tagloc.experiments.recordings.localize_recording` of a recording.

    ``task`` is ``(recording path, map_server YAML, LocalizerConfig, initial pose (3,), seed)``; the
    map is loaded once per worker. The replay's files go to a temporary folder; returns its
    trajectory: stamps (K,) [s] and base_link in map (K, 3) at every scan.
    """
    import tempfile

    from tagloc.experiments.recordings import localize_recording
    from tagloc.experiments.runner import load_experiment_map

    recording, map_path, cfg, pose, seed = task
    with tempfile.TemporaryDirectory(prefix="tagloc-tune-") as tmp:
        res = localize_recording(recording, load_experiment_map(map_path), tmp, cfg, initial_pose=pose, seed=seed)
    return res.times, res.poses


def log_score(objective: str, results: list, ref_times, ref_poses) -> float:
    """Mean or p95 position error [m] of the trajectories ``results`` ((times, poses) pairs, pooled)
    against the reference; inf when no stamp of theirs is within 50 ms of a reference stamp."""
    from tagloc.experiments.recordings import trajectory_errors

    if objective not in ("mean", "p95"):
        raise ConfigError(f"--objective {objective!r}: on a recorded log, use mean or p95")
    err = trajectory_errors(np.concatenate([t for t, _ in results]), np.concatenate([p for _, p in results]),
                            ref_times, ref_poses)
    return err[f"err_{objective}_m"] if err["err_scored"] else math.inf


def tune(
    space: list[Param],
    scenario: Scenario,
    routes: list[int],
    seeds: int,
    trials: int,
    out: str | Path,
    *,
    objective: str = "mean",
    sampler: str = "tpe",
    scheduler: str | None = None,
    workers: int | None = None,
    steer_from: str = "estimate",
    map_path: str | None = None,
    waypoints: int | None = None,
    progress: bool = True,
) -> dict:
    """Run (or resume) the study in ``out`` until it has ``trials`` finished trials; write the outputs.

    Returns the content of ``tune.json``: the setup, the best trial (number, parameters, value on
    the tuning seeds) and the evaluation on the unseen seeds (tuned and preset).
    """
    from tagloc.experiments.runner import cedri_world, check_map_covers, load_experiment_map

    if objective not in OBJECTIVES:
        raise ConfigError(f"--objective {objective!r} is not one of {', '.join(OBJECTIVES)}")
    grid = load_experiment_map(map_path)
    for r in routes:
        check_map_covers(grid, cedri_world(), cedri_world().waypoints.route(str(r)))
    setup = {"space": [dataclasses.asdict(p) for p in space], "scenario": scenario.name, "routes": routes,
             "seeds": seeds, "objective": objective, "steer_from": steer_from,
             "map": "gt" if map_path is None else map_path,
             "waypoints": waypoints}
    problem = _Sim(scenario, routes, steer_from, map_path, waypoints)
    return _run_study(problem, setup, space, seeds, trials, out, objective, sampler, scheduler, workers, progress)


def tune_log(
    space: list[Param],
    recording: str | Path,
    map_path: str | Path,
    reference: str | Path,
    seeds: int,
    trials: int,
    out: str | Path,
    *,
    config: str | Path | None = None,
    objective: str = "mean",
    sampler: str = "tpe",
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
) -> dict:
    """:func:`tune` on a recorded log (module docstring): each trial replays ``recording`` on the map
    ``map_path`` (map_server YAML) with seeds 0..N-1 and is scored against the TUM trajectory
    ``reference``. ``config`` is the Localizer YAML the trials start from (default: LocalizerConfig()).

    Paths are made absolute: a cluster's workers must see them at the same place.
    """
    from tagloc.io.recordings import Recording
    from tagloc.io.tum import read_tum
    from tagloc.localizer import LocalizerConfig
    from tagloc.maps import load_map

    if objective not in ("mean", "p95"):
        raise ConfigError(f"--objective {objective!r}: on a recorded log, use mean or p95")
    recording, map_path, reference = (str(Path(p).resolve()) for p in (recording, map_path, reference))
    with Recording(recording) as rec:
        rec.require("scan", "odom")
    load_map(map_path)
    ref = read_tum(reference)
    if len(ref[0]) < 2:
        raise ConfigError(f"{reference}: a reference trajectory needs at least 2 poses, has {len(ref[0])}")
    base = LocalizerConfig.from_yaml(config) if config else LocalizerConfig()
    setup = {"space": [dataclasses.asdict(p) for p in space], "log": recording, "map": map_path,
             "reference": reference, "config": None if config is None else str(Path(config).resolve()),
             "seeds": seeds, "objective": objective}
    problem = _Log(recording, map_path, ref, base)
    return _run_study(problem, setup, space, seeds, trials, out, objective, sampler, scheduler, workers, progress)


def _run_study(problem, setup: dict, space: list[Param], seeds: int, trials: int, out, objective: str, sampler: str,
               scheduler: str | None, workers: int | None, progress: bool) -> dict:
    """The study loop of :func:`tune` and :func:`tune_log` (``problem``: :class:`_Sim` or :class:`_Log`)."""
    import optuna
    from distributed import as_completed
    from tqdm import tqdm

    from tagloc.experiments.engine import dask_client

    if sampler not in SAMPLERS:
        raise ConfigError(f"--sampler {sampler!r} is not one of {', '.join(SAMPLERS)}")
    if seeds < 1 or trials < 1:
        raise ConfigError(f"--seeds and --trials must be >= 1, got {seeds} and {trials}")
    out = Path(out)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = _open_study(out, setup, objective, sampler)
    base = problem.base().amcl
    n_train = len(problem.tasks(base, range(seeds)))
    done = _finished(study)
    bar = tqdm(total=trials, initial=min(done, trials), desc="trials", unit="trial", disable=not progress,
               file=sys.stderr)
    with dask_client(scheduler, workers, progress) as client:
        n_workers = max(1, len(client.scheduler_info()["workers"]))
        in_flight = math.ceil(n_workers / n_train) + 1
        tag = uuid.uuid4().hex[:8]
        pending: dict = {}  # trial number -> (trial, number of runs, finished runs)
        owner: dict = {}  # task key -> trial number
        stream = as_completed()
        while done + len(pending) < trials or pending:
            while done + len(pending) < trials and len(pending) < in_flight:
                trial = study.ask()
                try:
                    amcl = dataclasses.replace(base, **suggest(trial, space))
                except ConfigError as exc:
                    trial.set_user_attr("invalid", str(exc))
                    study.tell(trial, state=optuna.trial.TrialState.PRUNED)
                    done += 1
                    bar.update()
                    continue
                tasks = problem.tasks(amcl, range(seeds))
                pending[trial.number] = (trial, len(tasks), [])
                for fn, arg, key in tasks:
                    fut = client.submit(fn, arg, key=f"trial{trial.number}-{key}-{tag}")
                    owner[fut.key] = trial.number
                    stream.add(fut)
            if not pending:
                break
            fut = next(stream)
            trial, n_runs, runs = pending[owner.pop(fut.key)]
            runs.append(fut.result())
            if len(runs) == n_runs:
                study.tell(trial, problem.score(objective, runs))
                del pending[trial.number]
                done += 1
                bar.update()
                bar.set_postfix_str(f"best {study.best_value:.4g}")
        bar.close()
        best = study.best_trial
        tuned = dataclasses.replace(base, **best.params)
        unseen = range(seeds, 2 * seeds)
        evaluation = _evaluate(client, problem, objective, {"tuned_unseen": (tuned, unseen),
                                                            "preset_unseen": (base, unseen),
                                                            "preset_tuning_seeds": (base, range(seeds))})
    summary = {
        "setup": setup,
        "trials": _finished(study),
        "best": {"number": best.number, "params": best.params, "value_tuning_seeds": best.value},
        "evaluation": {"seeds_unseen": [seeds, 2 * seeds - 1], **evaluation},
    }
    _write_outputs(out, study, problem, tuned, summary)
    return summary


def _open_study(out: Path, setup: dict, objective: str, sampler: str):
    """The study stored in ``out/study.db``, created or resumed; stale RUNNING trials are marked FAIL."""
    import optuna

    storage = optuna.storages.RDBStorage(f"sqlite:///{(out / 'study.db').resolve()}")
    samp = optuna.samplers.TPESampler(seed=0, constant_liar=True) if sampler == "tpe" else \
        optuna.samplers.RandomSampler(seed=0)
    study = optuna.create_study(storage=storage, study_name=STUDY_NAME, direction=OBJECTIVES[objective],
                                sampler=samp, load_if_exists=True)
    stored = study.user_attrs.get("setup")
    if stored is None:
        study.set_user_attr("setup", setup)
    elif stored != json.loads(json.dumps(setup)):
        raise ConfigError(f"{out} holds a study of another setup ({stored}); use a new --out")
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        # Left running by an interrupted tagloc tune: its runs are lost, so it is not resumed.
        study.tell(t.number, state=optuna.trial.TrialState.FAIL)
    return study


def _finished(study) -> int:
    from optuna.trial import TrialState

    return len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED)))


def _evaluate(client, problem, objective: str, cases: dict) -> dict:
    """Score each case, ``name -> (AmclConfig, seeds)``, with its runs as Dask tasks."""
    from distributed import wait

    futs = {name: [client.submit(fn, arg, pure=False) for fn, arg, _ in problem.tasks(amcl, seeds)]
            for name, (amcl, seeds) in cases.items()}
    wait([f for fs in futs.values() for f in fs])
    out = {}
    for name, fs in futs.items():
        runs = [f.result() for f in fs]
        out[name] = {"value": problem.score(objective, runs), **problem.extra(runs), "runs": len(runs)}
    return out


def _write_outputs(out: Path, study, problem, tuned: AmclConfig, summary: dict) -> None:
    import yaml

    from tagloc.atomic import write_text_atomic as write_atomic

    cfg = dataclasses.replace(problem.base(), amcl=tuned)
    best = summary["best"]
    header = (f"# tagloc tune: trial {best['number']} of study {out / 'study.db'}, {summary['setup']['objective']} "
              f"= {best['value_tuning_seeds']:.6g} on {problem.describe()},\n"
              f"# with the tuned parameters: {', '.join(sorted(best['params']))}.\n")
    write_atomic(out / "best.yaml", header + yaml.safe_dump(cfg.to_mapping(), sort_keys=False))
    write_atomic(out / "trials.csv", _trials_csv(study))
    write_atomic(out / "tune.json", json.dumps(summary, indent=1, sort_keys=True))
    _figures(study, out / "figures")


def _trials_csv(study) -> str:
    trials = study.get_trials(deepcopy=False)
    names = sorted({k for t in trials for k in t.params})
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["number", "state", "value", "duration_s", *names])
    for t in trials:
        dur = t.duration.total_seconds() if t.duration is not None else ""
        w.writerow([t.number, t.state.name, "" if t.value is None else repr(t.value), dur,
                    *(t.params.get(n, "") for n in names)])
    return buf.getvalue()


def _figures(study, folder: Path) -> None:
    """Optimisation history and parameter importances (PED-ANOVA, which needs no scikit-learn)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import optuna
    from optuna.visualization.matplotlib import plot_optimization_history, plot_param_importances

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        ax = plot_optimization_history(study)
        save_figure_atomic(ax.figure, folder / "history.png", dpi=120, bbox_inches="tight")
        plt.close(ax.figure)
        ax = plot_param_importances(study, evaluator=optuna.importance.PedAnovaImportanceEvaluator())
        save_figure_atomic(ax.figure, folder / "importances.png", dpi=120, bbox_inches="tight")
        plt.close(ax.figure)
