"""Shared test helpers: where the read-only ``shared/`` data lives."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def shared_dir() -> Path | None:
    """The ``shared/`` folder beside the checkout, or ``$TAGLOC_SHARED``; None when neither exists."""
    for candidate in (REPO.parent / "shared", os.environ.get("TAGLOC_SHARED")):
        if candidate and Path(candidate).is_dir():
            return Path(candidate)
    return None


def shared_path(*parts: str) -> Path:
    """Path inside ``shared/``; skips the calling test with a clear reason when it is absent."""
    base = shared_dir()
    if base is None:
        pytest.skip("shared/ data folder not found beside the checkout (set TAGLOC_SHARED to point at it)")
    path = base.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"{path} is absent from shared/")
    return path
