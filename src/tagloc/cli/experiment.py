"""``tagloc experiment`` and ``tagloc demo``: the dissertation's experiments (chapter 6) and ours."""

from __future__ import annotations

import argparse
import os
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "experiment",
        help="run scenarios x routes x seeds in the simulated CeDRI hallways",
        description="Run localization scenarios (S1-S4, S2+, S4+, E1-E5 and their -amcl twins) on the "
        "simulated CeDRI routes and write results.json, report.md, figures and TUM trajectories.",
    )
    p.add_argument("--scenarios", default="S1,S2,S3,S4,S2+,S4+", help="comma-separated scenario names")
    p.add_argument("--routes", default="1,2,3", help="comma-separated routes (1, 2, 3)")
    p.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 per scenario and route")
    p.add_argument("--drive", choices=("graph", "nav"), default="graph",
                   help="what drives: 'graph' (pure pursuit along the route's waypoints, the dissertation's) or "
                   "'nav' (the move_base-like stack: costmaps from the scans, A*, DWA, recoveries)")
    p.add_argument("--steer-from", choices=("estimate", "truth"), default="estimate",
                   help="the pose the robot steers from: its own estimate (closed loop) or ground truth")
    p.add_argument("--pedestrians", choices=("blind", "reactive"), default="blind",
                   help="how the simulated people treat the robot: 'blind' (they walk their way, also into it) or "
                   "'reactive' (they slow, stop and step aside for a robot ahead of them)")
    p.add_argument("--map", default="slam",
                   help="'slam' (build it from a simulated mapping run first, as the dissertation did), "
                   "'gt' (the world's ground-truth map) or a map_server YAML")
    add_engine_arguments(p)
    p.add_argument("--config", default=None,
                   help="Localizer YAML (e.g. the best.yaml of tagloc tune) whose AMCL parameters every run uses "
                   "instead of the scenario's preset; the marker settings stay the scenario's")
    p.add_argument("--waypoints", type=int, default=None, help="drive only the first K waypoints of each route")
    p.add_argument("--record", action="store_true",
                   help="write each run as it goes to runs/<run>.mcap (map, scan, particles, estimate, ground truth, "
                   "markers, fixes, camera; tagloc view serves it to Foxglove)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--force", action="store_true", help="overwrite a non-empty output directory")
    p.set_defaults(func=_experiment)

    d = subparsers.add_parser(
        "demo",
        help="the main job: S1-S4, S2+ and S4+ on the three routes with 3 seeds, then the tables",
        description="The dissertation's experiment in the simulated CeDRI hallways (S1-S4) beside our policy "
        "(S2+, S4+), 3 seeds, on all cores. Writes to a new directory under runs/ unless --out is given.",
    )
    d.add_argument("--seeds", type=int, default=3)
    add_engine_arguments(d)
    d.add_argument("--out", default=None, help="output directory (default: a new runs/demo-N)")
    d.add_argument("--force", action="store_true")
    d.set_defaults(func=_demo)


def add_engine_arguments(p) -> None:
    """``--scheduler`` and ``--workers``: where the Dask tasks run."""
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a running Dask scheduler (tcp://host:8786); without it a local cluster is started")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="worker processes of the local cluster (default: one per core)")


def _run(args, scenarios: str, routes: str, drive: str, steer_from: str, map_arg: str, waypoints) -> int:
    from tagloc.experiments.experiment import run_experiment
    from tagloc.experiments.report import write_report
    from tagloc.experiments.scenarios import parse_routes, parse_scenarios

    scns = parse_scenarios(scenarios)
    rts = parse_routes(routes)
    map_path = None if map_arg == "gt" else map_arg
    amcl = None
    if getattr(args, "config", None):
        from tagloc.localizer import LocalizerConfig

        amcl = LocalizerConfig.from_yaml(args.config).amcl
    results = run_experiment(scns, rts, args.seeds, args.out, drive=drive, steer_from=steer_from,
                             pedestrians=getattr(args, "pedestrians", "blind"), map_path=map_path,
                             scheduler=args.scheduler, workers=args.workers, force=args.force, waypoints=waypoints,
                             amcl=amcl, record=getattr(args, "record", False))
    report = write_report(results, args.out)
    print(report.read_text())
    print(f"results: {Path(args.out) / 'results.json'}\nreport:  {report}\nfigures: {Path(args.out) / 'figures'}/")
    return 130 if results["interrupted"] else 0


def _experiment(args: argparse.Namespace) -> int:
    return _run(args, args.scenarios, args.routes, args.drive, args.steer_from, args.map, args.waypoints)


def _fresh_dir(base: Path) -> Path:
    if not base.exists():
        return base
    k = 2
    while (base.parent / f"{base.name}-{k}").exists():
        k += 1
    return base.parent / f"{base.name}-{k}"


def _demo(args: argparse.Namespace) -> int:
    from tagloc.experiments.scenarios import DEMO_SCENARIOS

    if args.out is None:
        args.out = str(_fresh_dir(Path("runs") / "demo"))
    print(f"tagloc demo: {', '.join(DEMO_SCENARIOS)} on routes 1-3, {args.seeds} seed(s), "
          f"{args.scheduler or f'{args.workers} local worker(s)'} "
          f"-> {args.out}", flush=True)
    return _run(args, ",".join(DEMO_SCENARIOS), "1,2,3", "graph", "estimate", "slam", None)
