"""Property-based tests of the relations and TUM readers, the TUM writer and the relation metric.

See docs/reliability.md.
"""

from __future__ import annotations

import pytest

from tagloc.errors import FormatError
from tagloc.io.relations import read_relations
from tagloc.io.tum import read_tum

# Regressions: the smallest failing cases the fuzzing found.


@pytest.mark.parametrize("reader, what", [(read_relations, "relations"), (read_tum, "trajectory")])
def test_bytes_that_are_not_text(tmp_path, reader, what):
    path = tmp_path / "f.txt"
    path.write_bytes(b"\xb0.0 0.0 0.0 0.0 0.0 0.0 0.0 1.0\n")  # was UnicodeDecodeError
    with pytest.raises(FormatError, match=f"{what} is not UTF-8 text"):
        reader(path)
