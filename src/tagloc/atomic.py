"""Atomic file output: write a temporary file beside the target, then rename it over the target.

A reader never sees a half-written file, and a writer that fails or is killed part-way leaves the
old file whole. ``os.replace`` is atomic within one filesystem, which holds because the temporary
file sits in the target's folder. There is no ``fsync``: this protects against a process that dies
(an exception, Ctrl-C, SIGKILL), not against power loss, where the filesystem's own ordering
applies (ext4's ``auto_da_alloc`` flushes a file renamed over another).
"""

from __future__ import annotations

import os
import secrets
import shutil
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` to write; renamed over ``path`` when the block ends without error.

    On an exception the temporary file is removed and ``path`` is untouched. The temporary name is
    ``.<name>.<random>.tmp<suffix>``: it keeps the suffix, for writers that choose the format by it
    (OpenCV ``FileStorage``, matplotlib). A killed process can leave that hidden file behind, never a
    partial ``path``. The temporary path may also become a folder (a ROS 2 bag); it then replaces
    ``path`` only if ``path`` is absent or an empty folder.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp.unlink(missing_ok=True)
        raise


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def save_figure_atomic(fig, path: str | Path, **savefig) -> Path:
    """``fig.savefig(path, **savefig)`` atomically (a matplotlib figure; the format follows the suffix)."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, **savefig)
    return Path(path)
