"""``tagloc world``: draw a simulated world, or export its ground-truth map."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers) -> None:
    parser = subparsers.add_parser("world", help="show a simulated world or export its ground-truth map")
    sub = parser.add_subparsers(dest="world_command", metavar="ACTION", required=True)

    show = sub.add_parser("show", help="draw the floor plan: walls, obstacles, markers, waypoints, routes")
    show.add_argument("world", help="built-in world name (cedri) or world YAML path")
    show.add_argument("--out", required=True, type=Path, help="image file to write (PNG, SVG or PDF)")
    show.add_argument("--routes", default="1,2,3", help="comma-separated routes to draw, '' for none [1,2,3]")
    show.add_argument("--dpi", type=int, default=150)
    show.set_defaults(func=_show)

    export = sub.add_parser("export-map", help="rasterise the geometry into a map_server YAML + PGM")
    export.add_argument("world", help="built-in world name (cedri) or world YAML path")
    export.add_argument("--resolution", type=float, default=0.05, help="cell size [m] (0.05)")
    export.add_argument("--out", required=True, type=Path, help="directory for <world>.yaml and <world>.pgm")
    export.add_argument("--force", action="store_true", help="overwrite existing map files")
    export.set_defaults(func=_export)


def _export(args: argparse.Namespace) -> int:
    from tagloc.sim.world import export_map

    path = export_map(args.world, args.out, args.resolution, force=args.force)
    print(path)
    return 0


def _show(args: argparse.Namespace) -> int:
    from tagloc.experiments.plots import draw_world
    from tagloc.sim.world import load_world

    world = load_world(args.world)
    routes = [r for r in args.routes.split(",") if r.strip()]
    draw_world(world, args.out, routes=routes, dpi=args.dpi)
    print(args.out)
    return 0
