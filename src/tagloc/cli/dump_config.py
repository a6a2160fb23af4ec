"""``tagloc dump-config``: write the Localizer's parameters as YAML (the defaults, or a shipped preset)."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "dump-config", help="write the localizer's parameters (ROS amcl names) as YAML",
        description="Write every Localizer parameter as YAML: ROS amcl's at the top level, then the markers, "
                    "detector and corrector sections. Edit it and pass it back with --config.")
    parser.add_argument("--preset", help="a shipped preset instead of the defaults (cedri_tracking, cedri_global)")
    parser.add_argument("--out", type=Path, help="file to write (default: standard output)")
    parser.set_defaults(func=_dump)


def _dump(args: argparse.Namespace) -> int:
    import yaml

    from tagloc.localizer import LocalizerConfig, preset_path, write_atomic

    cfg = LocalizerConfig() if args.preset is None else LocalizerConfig.from_yaml(preset_path(args.preset))
    text = yaml.safe_dump(cfg.to_mapping(), sort_keys=False)
    if args.out is None:
        print(text, end="")
    else:
        write_atomic(args.out, text)
        print(args.out)
    return 0
