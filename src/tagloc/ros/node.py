"""What every tagloc node shares: start-up with ROS remaps, ``~param`` reading, counted drops."""

from __future__ import annotations

import dataclasses
import time
from collections import Counter
from typing import TypeVar

import rospy

from tagloc.config import config_from_mapping
from tagloc.errors import ConfigError

T = TypeVar("T")


def init_node(name: str, argv: list[str]) -> list[str]:
    """Join the master as ``name`` with ROS command-line ``argv`` (remaps, ``_param:=value``, ``__name:=``).

    Returns the arguments that are not ROS's (``rospy.myargv``).
    """
    full = [f"tagloc-ros-{name}", *argv]
    rospy.init_node(name, argv=full)
    return rospy.myargv(full)[1:]


def read_params(cls: type[T], skip: tuple[str, ...] = ()) -> T:
    """The config ``cls`` from the node's private parameters ``~<field>``, each defaulting to the field's default.

    Unknown types or values the dataclass refuses raise ConfigError naming the parameter.
    """
    values = {}
    for field in dataclasses.fields(cls):
        if field.name in skip:
            continue
        key = f"~{field.name}"
        if rospy.has_param(key):
            value = rospy.get_param(key)
            # rosparam reads `_route:=1` as an int; a str field takes its text.
            if field.type == "str" and isinstance(value, (int, float)) and not isinstance(value, bool):
                value = str(value)
            values[field.name] = value
    return config_from_mapping(cls, values, f"{rospy.get_name()} parameters")


def param(name: str, default):
    """One private parameter ``~name`` of the same type as ``default``; ConfigError otherwise."""
    value = rospy.get_param(f"~{name}", default)
    if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if default is not None and type(value) is not type(default):
        raise ConfigError(f"{rospy.get_name()}: parameter ~{name}={value!r} is not a {type(default).__name__}")
    return value


class Drops:
    """Counted drops of bad input, each kind warned about at most once per ``period`` [s] of wall time."""

    def __init__(self, period: float = 5.0):
        self.period = period
        self.counts: Counter[str] = Counter()
        self._last: dict[str, float] = {}

    def drop(self, kind: str, text: str) -> None:
        self.counts[kind] += 1
        now = time.monotonic()
        if now - self._last.get(kind, -1e9) >= self.period:
            self._last[kind] = now
            rospy.logwarn("%s (dropped; %d %s so far)", text, self.counts[kind], kind)
