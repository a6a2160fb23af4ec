"""Reading the YAML files of this package with one-line errors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from tagloc.errors import FormatError


def parse_yaml(text: str, source: str) -> Any:
    """Parse YAML ``text``; FormatError naming ``source`` when it is not valid YAML."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise FormatError(f"{source}: not valid YAML: {str(exc).splitlines()[0]}") from None


def read_yaml(path: str | Path, what: str) -> Any:
    """Read and parse a YAML file; FormatError naming the file and ``what`` it should hold."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise FormatError(f"{path}: cannot read {what}: {exc.strerror}") from None
    return parse_yaml(text, str(path))
