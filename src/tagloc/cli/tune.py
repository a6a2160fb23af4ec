"""``tagloc tune``: Optuna search over the Localizer's AMCL parameters on the simulated CeDRI routes."""

from __future__ import annotations

import argparse
from pathlib import Path

from tagloc.cli.experiment import add_engine_arguments
from tagloc.errors import ConfigError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "tune",
        help="search the Localizer's AMCL parameters (Optuna, TPE) on simulated routes",
        description="Search the AMCL parameters named in --space (ROS names with ranges, e.g. "
        "'odom_alpha1: [0.01, 0.5]') for one scenario on the simulated CeDRI routes. Each trial runs the "
        "routes x seeds as Dask tasks. The study is stored in OUT/study.db and resumes when the command is run "
        "again. Writes OUT/best.yaml (a Localizer config for --config), OUT/trials.csv, OUT/tune.json (with the "
        "best config re-run on unseen seeds beside the preset) and OUT/figures/. Tuning against a recorded log "
        "and a reference trajectory is not available yet.",
    )
    p.add_argument("--space", required=True, help="YAML of parameter names and ranges")
    p.add_argument("--scenario", required=True, help="one scenario, e.g. S1 or S3")
    p.add_argument("--routes", default="1,2,3", help="comma-separated routes (1, 2, 3)")
    p.add_argument("--seeds", type=int, default=1, help="seeds 0..N-1 per route in every trial (N..2N-1 evaluate)")
    p.add_argument("--trials", type=int, required=True, help="finished trials the study should have")
    p.add_argument("--objective", default="mean", choices=("mean", "p95", "goal"),
                   help="mean or p95 position error against ground truth (minimised), or the goal-reached rate "
                   "(maximised, for global localization)")
    p.add_argument("--sampler", default="tpe", choices=("tpe", "random"), help="Optuna sampler")
    p.add_argument("--steer-from", choices=("estimate", "truth"), default="estimate",
                   help="the pose the robot steers from: its own estimate (closed loop) or ground truth")
    p.add_argument("--map", default="gt", help="'gt' (the world's ground-truth map) or a map_server YAML")
    p.add_argument("--waypoints", type=int, default=None, help="drive only the first K waypoints of each route")
    add_engine_arguments(p)
    p.add_argument("--out", required=True, help="output directory (the study resumes from it)")
    p.set_defaults(func=_tune)


def _tune(args: argparse.Namespace) -> int:
    from tagloc.experiments.scenarios import parse_routes, parse_scenarios
    from tagloc.experiments.tune import load_space, tune

    scns = parse_scenarios(args.scenario)
    if len(scns) != 1:
        raise ConfigError(f"--scenario takes one scenario, got {args.scenario!r}")
    summary = tune(load_space(args.space), scns[0], parse_routes(args.routes), args.seeds, args.trials, args.out,
                   objective=args.objective, sampler=args.sampler, scheduler=args.scheduler, workers=args.workers,
                   steer_from=args.steer_from, map_path=None if args.map == "gt" else args.map,
                   waypoints=args.waypoints)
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
