"""``tagloc nav``: the navigation stack. ``tagloc nav bench`` runs its benchmark (docs/navigation.md)."""

from __future__ import annotations

import sys

from tagloc.errors import InputError


def register(subparsers) -> None:
    p = subparsers.add_parser("nav", help="the navigation stack (tagloc nav bench)")
    sub = p.add_subparsers(dest="nav_command", metavar="NAV")
    b = sub.add_parser(
        "bench", help="random start/goal pairs over cedri with 0, 5 and 10 people, driven by the stack",
        description="Drive random start/goal pairs over the free space of cedri with --drive nav on the "
        "Localizer's estimate with markers (S2+), among 0, 5 and 10 people; print the summary per people count "
        "against the issue's bars, and write the JSON and a figure of all paths.")
    b.add_argument("--pairs", type=int, default=100, help="start/goal pairs (each run with every people count)")
    b.add_argument("--seed", type=int, default=0, help="seed of the pairs and of the runs")
    b.add_argument("--people", default="0,5,10", help="people counts, comma-separated")
    b.add_argument("--standing-share", type=float, default=0.2,
                   help="share of each people count standing still in the corridors (the rest walk)")
    b.add_argument("--pedestrians", choices=("reactive", "blind"), default="reactive",
                   help="how the walking people treat the robot: 'reactive' (they slow, stop and step aside for a "
                   "robot ahead of them) or 'blind' (they walk their way, also into it)")
    b.add_argument("--only", help="run only these pairs of the --pairs drawn (comma-separated indices, as in the "
                   "JSON's 'pair'), with the same starts, goals and seeds")
    b.add_argument("--workers", type=int, default=1, help="local Dask workers (1: run in this process)")
    b.add_argument("--json", required=True, help="write the results JSON here")
    b.add_argument("--figure", help="the figure of all paths (default: the JSON's name with .png)")
    b.add_argument("--force", action="store_true", help="overwrite an existing --json file")
    b.set_defaults(func=_bench)

    def usage(args) -> int:
        p.print_help()
        return 2

    p.set_defaults(func=usage)


def _counts(text: str, flag: str) -> tuple[int, ...]:
    """Comma-separated integers >= 0 of the option ``flag``, at least one."""
    try:
        values = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise InputError(f"{flag} expects comma-separated integers, got {text!r}") from None
    if not values or min(values) < 0:
        raise InputError(f"{flag} expects integers >= 0, got {text!r}")
    return values


def format_summary(summary: list[dict]) -> str:
    cols = ["people", "runs", "success_rate", "static_collision_rate", "person_contact_rate",
            "person_contact_moving_rate", "person_contact_by_robot_rate", "path_ratio_median",
            "time_to_goal_median_s", "recoveries",
            "local_step_ms_median", "costmap_update_ms_median", "cpu_share"]
    rows = [" | ".join(cols)]
    for s in summary:
        rows.append(" | ".join("-" if s[c] is None else (f"{s[c]:.3f}" if isinstance(s[c], float) else str(s[c]))
                               for c in cols))
    return "\n".join(rows)


def _bench(args) -> int:
    import json
    import signal
    from pathlib import Path

    from tqdm import tqdm

    from tagloc.atomic import write_text_atomic
    from tagloc.bench.nav import draw_paths, run_nav_bench
    from tagloc.experiments.runner import cedri_world

    out = Path(args.json)
    if out.exists() and not args.force:
        raise InputError(f"{out} exists; pass --force to overwrite it")
    if not 0.0 <= args.standing_share <= 1.0:
        raise InputError(f"--standing-share must be in [0, 1], got {args.standing_share}")
    people = _counts(args.people, "--people")
    only = None if args.only is None else _counts(args.only, "--only")

    runs = (args.pairs if only is None else len(set(only))) * len(people)
    bar = tqdm(total=runs, desc="nav bench", unit="run", file=sys.stderr)

    def progress(r):
        bar.write(f"pair {r['pair']:3d} people {r['people']:2d}: {'arrived' if r['success'] else r['nav_state']:8s} "
                  f"{r['time_to_goal_s']:6.1f} s, path/shortest {r['path_ratio']:.2f}, contacts "
                  f"{r['person_contacts']} ({r['person_contacts_moving']} moving, {r['person_contacts_by_robot']} "
                  f"by the robot), bump {r['static_collision']}", file=sys.stderr)
        bar.update()

    def stop(signum, frame):
        raise KeyboardInterrupt

    # A TERM stops it as Ctrl-C does (a background job does not get Ctrl-C).
    previous = signal.signal(signal.SIGTERM, stop)
    try:
        doc, paths = run_nav_bench(args.pairs, args.seed, people, args.standing_share, args.workers, progress,
                                   args.pedestrians, only)
    finally:
        signal.signal(signal.SIGTERM, previous)
        bar.close()
    if doc["interrupted"]:
        if not doc["pairs_done"]:
            raise InputError("interrupted before any pair had run with every people count; nothing written")
        print(f"interrupted: the summary is over the {doc['pairs_done']} of {args.pairs} pairs finished with every "
              "people count", file=sys.stderr)
    print(format_summary(doc["summary"]))
    print("bars met: " + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in doc["bars_met"].items()))
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out, json.dumps(doc, indent=1))
    figure = Path(args.figure) if args.figure else out.with_suffix(".png")
    figure.parent.mkdir(parents=True, exist_ok=True)
    draw_paths(cedri_world(), doc["runs"], paths, figure)
    print(f"wrote {out} and {figure}")
    return 130 if doc["interrupted"] else 0
