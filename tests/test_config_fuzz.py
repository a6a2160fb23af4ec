"""Property-based tests of the config loader (tagloc.config) with AmclConfig and SlamConfig (docs/reliability.md)."""

from __future__ import annotations

import pytest

from tagloc.config import config_from_mapping
from tagloc.errors import ConfigError
from tagloc.filters.amcl import AmclConfig
from tagloc.slam.config import SlamConfig
from tagloc.slam.pipeline import slam_config

# Regressions: the smallest failing cases the fuzzing found.


def test_unknown_keys_of_mixed_types():
    with pytest.raises(ConfigError, match=r"unknown parameter\(s\) 1, None, foo for AmclConfig$"):
        config_from_mapping(AmclConfig, {None: 1, "foo": 2, 1: 3})


def test_numbers_beyond_the_float_range():
    with pytest.raises(ConfigError, match=r"parameter kld_err=1000\d+ is not a float"):  # was OverflowError
        config_from_mapping(AmclConfig, {"kld_err": 10**400})
    with pytest.raises(ValueError, match="must be finite"):
        SlamConfig(resolution=10**400)  # check_range: OverflowError


def test_slam_config_file_that_is_not_text(tmp_path):
    (tmp_path / "slam.yaml").write_bytes(b"\xf2resolution: 0.05\n")  # was UnicodeDecodeError
    with pytest.raises(ConfigError, match="slam.yaml: not UTF-8 text"):
        slam_config("default", config_path=tmp_path / "slam.yaml")
