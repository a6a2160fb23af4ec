"""Property-based tests of the CARMEN log reader (docs/reliability.md)."""

from __future__ import annotations

import gzip

import pytest

from tagloc.errors import FormatError
from tagloc.io.carmen import read_carmen

LINE = "FLASER 2 1.0 2.0 0 0 0 0 0 0 100.5 host 100.5\n"

# Regressions: the smallest failing cases the fuzzing found.


def test_corrupt_gzip_stream(tmp_path):
    raw = bytearray(gzip.compress(LINE.encode() * 3))
    raw[10] ^= 0x01  # the first byte of the deflate data: zlib.error "invalid stored block lengths"
    (tmp_path / "log.clf.gz").write_bytes(bytes(raw))
    with pytest.raises(FormatError, match="corrupt compressed stream"):
        read_carmen(tmp_path / "log.clf.gz")


@pytest.mark.parametrize("name", ["log.clf", "log.clf.gz"])
def test_bytes_that_are_not_text(tmp_path, name):
    raw = (LINE + LINE[:8] + "\x8b" + LINE[8:]).encode("latin-1")  # was UnicodeDecodeError
    (tmp_path / name).write_bytes(gzip.compress(raw) if name.endswith(".gz") else raw)
    with pytest.raises(FormatError, match=r"log.clf(.gz)?: not a text log"):
        read_carmen(tmp_path / name)
