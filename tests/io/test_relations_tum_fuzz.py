"""Property-based tests of the relations and TUM readers, the TUM writer and the relation metric.

See docs/reliability.md.
"""

from __future__ import annotations

import pytest

from tagloc.errors import FormatError
from tagloc.io.relations import read_relations
from tagloc.io.tum import read_tum, write_tum

# Regressions: the smallest failing cases the fuzzing found.


@pytest.mark.parametrize("reader, what", [(read_relations, "relations"), (read_tum, "trajectory")])
def test_bytes_that_are_not_text(tmp_path, reader, what):
    path = tmp_path / "f.txt"
    path.write_bytes(b"\xb0.0 0.0 0.0 0.0 0.0 0.0 0.0 1.0\n")  # was UnicodeDecodeError
    with pytest.raises(FormatError, match=f"{what} is not UTF-8 text"):
        reader(path)


def test_tum_header_with_line_breaks(tmp_path):
    # The second header line was written as a data row, and the file could not be read back.
    path = write_tum(tmp_path / "t.tum", [1.0], [[2.0, 3.0, 0.5]], header="run 7\nseed 3\r")
    assert path.read_text().splitlines()[:2] == ["# run 7", "# seed 3"]
    times, poses = read_tum(path)
    assert times.tolist() == [1.0] and poses[0, :2].tolist() == [2.0, 3.0] and poses[0, 2] == pytest.approx(0.5)
