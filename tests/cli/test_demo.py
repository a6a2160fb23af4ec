"""``tagloc demo`` finds the shared hallway log or says in one line where it looked."""

import pytest

from tagloc.cli.demo import hallway_log_path
from tagloc.errors import InputError
from tests.conftest import shared_path


def test_missing_log_is_a_one_line_error_naming_the_places(tmp_path):
    with pytest.raises(InputError) as info:
        hallway_log_path([tmp_path / "a", tmp_path / "b"])
    msg = str(info.value)
    assert str(tmp_path / "a" / "bench" / "data" / "hallway_log.npz") in msg and "TAGLOC_SHARED" in msg
    assert "\n" not in msg


def test_finds_the_shared_log(tmp_path):
    log = shared_path("bench", "data", "hallway_log.npz")
    assert hallway_log_path([tmp_path, log.parents[2]]) == log
