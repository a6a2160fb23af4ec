"""Reading YAML files with one-line errors that name the file."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from tagloc.errors import FormatError, TaglocError


def parse_yaml(text: str, source: str, error: type[TaglocError] = FormatError) -> Any:
    """Parse YAML ``text``; ``error`` naming ``source`` when it is not valid YAML."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise error(f"{source}: not valid YAML: {str(exc).splitlines()[0]}") from None


def read_yaml(path: str | Path, what: str, error: type[TaglocError] = FormatError) -> Any:
    """Read and parse a YAML file; ``error`` naming the file and ``what`` it should hold."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise error(f"{path}: cannot read {what}: {exc.strerror}") from None
    return parse_yaml(text, str(path), error)
