"""``tagloc eval relations``: score a TUM trajectory with the Kümmerle et al. (2009) relation metric."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from tagloc.atomic import write_text_atomic


def register(subparsers) -> None:
    parser = subparsers.add_parser("eval", help="evaluate trajectories and maps")
    sub = parser.add_subparsers(dest="eval_command", metavar="METRIC", required=True)
    rel = sub.add_parser("relations", help="relation-based error of a trajectory (Kümmerle et al. 2009)")
    rel.add_argument("traj", type=Path, help="TUM trajectory (timestamps = FLASER ipc timestamps)")
    rel.add_argument("--relations", type=Path, required=True, help="ground-truth .relations file")
    rel.add_argument("--json", type=Path, default=None, help="write the figures to this JSON file")
    rel.add_argument("--tolerance", type=float, default=None, help="timestamp match tolerance [s] (default 1e-4)")
    rel.set_defaults(func=_relations)


def _relations(args: argparse.Namespace) -> int:
    from tagloc.eval.relations import DEFAULT_TOLERANCE, relation_errors
    from tagloc.io import read_relations, read_tum

    times, poses = read_tum(args.traj)
    tol = DEFAULT_TOLERANCE if args.tolerance is None else args.tolerance
    res = relation_errors(times, poses, read_relations(args.relations), tolerance=tol)
    print(f"relations used {res.relations_used}, unmatched {res.relations_unmatched}")
    print(f"translational abs {res.trans_abs_mean_m:.4f} ± {res.trans_abs_std_m:.4f} m, "
          f"sq {res.trans_sq_mean_m2:.5f} ± {res.trans_sq_std_m2:.5f} m²")
    print(f"rotational    abs {res.rot_abs_mean_deg:.3f} ± {res.rot_abs_std_deg:.3f} deg, "
          f"sq {res.rot_sq_mean_deg2:.3f} ± {res.rot_sq_std_deg2:.3f} deg²")
    if res.relations_unmatched:
        lines = ", ".join(map(str, res.unmatched_lines[:10]))
        more = " …" if res.relations_unmatched > 10 else ""
        print(f"unmatched relation lines: {lines}{more}")
    if args.json is not None:
        write_text_atomic(args.json, json.dumps(res.as_dict(), indent=2) + "\n")
    return 0
