"""Property-based tests of the config loader (tagloc.config) with AmclConfig and SlamConfig (docs/reliability.md)."""

from __future__ import annotations

import pytest

from tagloc.config import config_from_mapping
from tagloc.errors import ConfigError
from tagloc.filters.amcl import AmclConfig

# Regressions: the smallest failing cases the fuzzing found.


def test_unknown_keys_of_mixed_types():
    with pytest.raises(ConfigError, match=r"unknown parameter\(s\) 1, None, foo for AmclConfig$"):
        config_from_mapping(AmclConfig, {None: 1, "foo": 2, 1: 3})
