"""Property-based tests of the Localizer config YAML loader (LocalizerConfig.from_yaml, docs/reliability.md)."""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import given, reject
from hypothesis import strategies as st

from tagloc.errors import ConfigError
from tagloc.localizer import LocalizerConfig
from tests.fuzzing import dump_yaml, mutated_bytes, mutated_tree, read_or_error

DEFAULT = LocalizerConfig()


def _leaves(tree, path=()):
    for key, value in tree.items():
        if isinstance(value, dict):
            yield from _leaves(value, (*path, key))
        elif isinstance(value, (bool, int, float)):
            yield (*path, key), value


LEAVES = dict(_leaves(DEFAULT.to_mapping()))
KNOWN_KEYS = {key for path in LEAVES for key in path} | {"markers", "detector", "corrector", "policy", "consistency"}


def _replace(config, path, value):
    """``config`` with the field at the YAML ``path`` set to ``value``, built with dataclasses.replace."""
    if len(path) == 1:
        if path[0] in ("odom_tolerance", "odom_history"):
            return dataclasses.replace(config, **{path[0]: value})
        return dataclasses.replace(config, amcl=dataclasses.replace(config.amcl, **{path[0]: value}))
    inner = getattr(config, path[0])
    if len(path) == 3:
        section = dataclasses.replace(getattr(inner, path[1]), **{path[2]: value})
        inner = dataclasses.replace(inner, **{path[1]: section})
    else:
        inner = dataclasses.replace(inner, **{path[1]: value})
    return dataclasses.replace(config, **{path[0]: inner})


@st.composite
def variants(draw):
    """YAML values moving up to five parameters (any section) off their defaults, and the config they give."""
    paths = draw(st.lists(st.sampled_from(sorted(LEAVES)), max_size=5, unique=True))
    values, expected = {}, DEFAULT
    for path in paths:
        default = LEAVES[path]
        if isinstance(default, bool):
            value = draw(st.booleans())
        elif isinstance(default, int):
            value = default + draw(st.integers(-2, 2))
        else:
            value = default * draw(st.floats(0.5, 2.0)) if default else draw(st.floats(0.0, 1.0))
        node = values
        for key in path[:-1]:
            node = node.setdefault(key, {})
        node[path[-1]] = value
        try:
            expected = _replace(expected, path, value)
        except ValueError:  # ConfigError is one: a value the component refuses
            reject()
    return values, expected


@given(variant=variants(), data=st.data())
def test_localizer_config_round_trip_and_mutations(fuzz_dir, variant, data):
    # Round trip: the parameters written read back where they belong, the rest keep their defaults.
    values, expected = variant
    path = fuzz_dir / "localizer.yaml"
    path.write_bytes(dump_yaml(values))
    assert LocalizerConfig.from_yaml(path) == expected

    # Mutation: damage the bytes or the parsed YAML.
    raw = data.draw(mutated_bytes(path.read_bytes())) if data.draw(st.booleans()) else dump_yaml(
        data.draw(mutated_tree(values, KNOWN_KEYS)))
    path.write_bytes(raw)
    got = read_or_error(LocalizerConfig.from_yaml, path)
    assert got is None or isinstance(got, LocalizerConfig)


# Regressions: the smallest failing cases the fuzzing found.


def test_unknown_keys_of_mixed_types():
    with pytest.raises(ConfigError, match=r"unknown parameter\(s\) 1, None, foo$"):  # was TypeError from sorting
        LocalizerConfig.from_mapping({None: 1, "foo": 2, 1: 3}, "cfg")


@pytest.mark.parametrize("value", [10**400, float("nan"), "0.1"])
def test_odom_tolerance_that_is_not_a_finite_float(value):
    # Found by review (the fuzzing rarely sets this key): 10**400 raised OverflowError.
    with pytest.raises(ConfigError, match="odom_tolerance=.* is not a finite float"):
        LocalizerConfig.from_mapping({"odom_tolerance": value}, "cfg")
