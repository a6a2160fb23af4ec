"""``tagloc tune``: Optuna search over the Localizer's AMCL parameters, on the simulated CeDRI routes or a log."""

from __future__ import annotations

import argparse
from pathlib import Path

from tagloc.cli.experiment import add_engine_arguments
from tagloc.errors import ConfigError

#: Options of the simulator target with their defaults (a recorded log takes none of them).
SIM_DEFAULTS = {"routes": "1,2,3", "steer_from": "estimate", "map": "gt", "waypoints": None}


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "tune",
        help="search the Localizer's AMCL parameters (Optuna, TPE) on simulated routes or a recorded log",
        description="Search the AMCL parameters named in --space (ROS names with ranges, e.g. "
        "'odom_alpha1: [0.01, 0.5]') for one scenario on the simulated CeDRI routes (--scenario), or on a "
        "recorded log against a reference trajectory (--log, --map, --reference: e.g. the trajectory.tum of "
        "tagloc map on the same log). Each trial's runs are Dask tasks. The study is stored in OUT/study.db and "
        "resumes when the command is run again. Writes OUT/best.yaml (a Localizer config for --config), "
        "OUT/trials.csv, OUT/tune.json (with the best config re-run on unseen seeds beside the preset) and "
        "OUT/figures/.",
    )
    p.add_argument("--space", required=True, help="YAML of parameter names and ranges")
    p.add_argument("--scenario", help="simulator: one scenario, e.g. S1 or S3")
    p.add_argument("--routes", default=None, help="simulator: comma-separated routes (default 1,2,3)")
    p.add_argument("--log", type=Path, help="a recording (ROS 1 .bag, ROS 2 bag, .mcap) to tune on instead")
    p.add_argument("--reference", type=Path,
                   help="with --log: the TUM trajectory to score against (e.g. tagloc map's trajectory.tum); "
                   "the replays start tracking at its first pose")
    p.add_argument("--config", type=Path, help="with --log: the Localizer YAML the trials start from")
    p.add_argument("--seeds", type=int, default=1, help="seeds 0..N-1 per route (or of the log's replay) in every "
                   "trial; N..2N-1 evaluate")
    p.add_argument("--trials", type=int, required=True, help="finished trials the study should have")
    p.add_argument("--objective", default="mean", choices=("mean", "p95", "goal"),
                   help="mean or p95 position error against ground truth or the reference (minimised), or the "
                   "goal-reached rate (maximised, simulated global localization)")
    p.add_argument("--sampler", default="tpe", choices=("tpe", "random"), help="Optuna sampler")
    p.add_argument("--steer-from", choices=("estimate", "truth"), default=None,
                   help="simulator: the pose the robot steers from, its own estimate (default) or ground truth")
    p.add_argument("--map", default=None,
                   help="simulator: 'gt' (the world's ground-truth map, default) or a map_server YAML; with --log: "
                   "the map_server YAML to localize on (required)")
    p.add_argument("--waypoints", type=int, default=None, help="simulator: drive only the first K waypoints")
    add_engine_arguments(p)
    p.add_argument("--out", required=True, help="output directory (the study resumes from it)")
    p.set_defaults(func=_tune)


def _tune(args: argparse.Namespace) -> int:
    from tagloc.experiments.scenarios import parse_routes, parse_scenarios
    from tagloc.experiments.tune import load_space, tune, tune_log

    space = load_space(args.space)
    engine = dict(objective=args.objective, sampler=args.sampler, scheduler=args.scheduler, workers=args.workers)
    if args.log is not None:
        sim_only = [f"--{k.replace('_', '-')}" for k in SIM_DEFAULTS if k != "map" and getattr(args, k) is not None]
        if args.scenario:
            sim_only.insert(0, "--scenario")
        if sim_only:
            raise ConfigError(f"--log tunes on a recording: {', '.join(sim_only)} are for the simulator")
        if args.map is None or args.reference is None:
            raise ConfigError("--log needs --map (the map_server YAML to localize on) and --reference (a TUM file)")
        summary = tune_log(space, args.log, args.map, args.reference, args.seeds, args.trials, args.out,
                           config=args.config, **engine)
    else:
        if not args.scenario:
            raise ConfigError("give --scenario (simulated routes) or --log (a recording)")
        if args.reference is not None or args.config is not None:
            raise ConfigError("--reference and --config go with --log")
        scns = parse_scenarios(args.scenario)
        if len(scns) != 1:
            raise ConfigError(f"--scenario takes one scenario, got {args.scenario!r}")
        sim = {k: SIM_DEFAULTS[k] if getattr(args, k) is None else getattr(args, k) for k in SIM_DEFAULTS}
        summary = tune(space, scns[0], parse_routes(sim["routes"]), args.seeds, args.trials, args.out, **engine,
                       steer_from=sim["steer_from"], map_path=None if sim["map"] == "gt" else sim["map"],
                       waypoints=sim["waypoints"])
    best, ev = summary["best"], summary["evaluation"]
    out = Path(args.out)
    print(f"{summary['trials']} trial(s); best: trial {best['number']}, {args.objective} "
          f"{best['value_tuning_seeds']:.4f} on the tuning seeds")
    for name, value in sorted(best["params"].items()):
        print(f"  {name}: {value}")
    lo, hi = ev["seeds_unseen"]
    print(f"unseen seeds {lo}..{hi}: tuned {ev['tuned_unseen']['value']:.4f}, preset {ev['preset_unseen']['value']:.4f}"
          f" (preset on the tuning seeds {ev['preset_tuning_seeds']['value']:.4f})")
    print(f"best config: {out / 'best.yaml'}\ntrials:      {out / 'trials.csv'}\nsummary:     {out / 'tune.json'}\n"
          f"figures:     {out / 'figures'}/")
    return 0
