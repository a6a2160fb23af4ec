"""Reading YAML files with one-line errors that name the file."""

from __future__ import annotations

import math
import numbers
from pathlib import Path
from typing import Any

import yaml

from tagloc.errors import FormatError, TaglocError


def parse_yaml(text: str, source: str, error: type[TaglocError] = FormatError, loader=yaml.SafeLoader) -> Any:
    """Parse YAML ``text`` with ``loader`` (a safe loader); ``error`` naming ``source`` when it is not valid YAML.

    PyYAML raises ValueError for a scalar its tag cannot convert (``2001-02-30``, ``!!float x``) and
    RecursionError for very deep nesting; both count as invalid YAML here.
    """
    try:
        return yaml.load(text, Loader=loader)
    except (yaml.YAMLError, ValueError) as exc:
        first = next((line for line in str(exc).splitlines() if line.strip()), type(exc).__name__)
        raise error(f"{source}: not valid YAML: {first}") from None
    except RecursionError:
        raise error(f"{source}: not valid YAML: nested too deeply") from None


def read_yaml(path: str | Path, what: str, error: type[TaglocError] = FormatError) -> Any:
    """Read and parse a YAML file; ``error`` naming the file and ``what`` it should hold."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"{path}: cannot read {what}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise error(f"{path}: {what} is not UTF-8 text (byte {exc.start})") from None
    except ValueError:
        raise error(f"{str(path)!r}: not a valid file name for {what}") from None
    return parse_yaml(text, str(path), error)


def finite_number(value) -> bool:
    """True for a real number (not a bool) that is finite as a float.

    NaN, ±inf and integers beyond the float range (YAML allows ``1000…0`` with 400 digits) are not.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def key_names(keys) -> str:
    """Mapping keys of any YAML type (str, int, None, ...) sorted and comma-separated, on one line."""
    return ", ".join(sorted(k if isinstance(k, str) and k.isprintable() and k else repr(k) for k in keys))
