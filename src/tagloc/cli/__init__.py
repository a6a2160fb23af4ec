"""The ``tagloc`` command.

Each module in this package that defines ``register(subparsers)`` adds its subcommands; a
subcommand sets ``func`` to a callable taking the parsed arguments and returning an exit
code. Heavy imports stay inside those callables so that ``tagloc --help`` is quick.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from tagloc import __version__
from tagloc.errors import TaglocError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tagloc", description="AMCL on a LiDAR map, corrected by ceiling fiducial markers."
    )
    parser.add_argument("--version", action="version", version=f"tagloc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{__name__}.{info.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except TaglocError as exc:
        print(f"tagloc: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("tagloc: interrupted", file=sys.stderr)
        return 130
