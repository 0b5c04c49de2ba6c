"""Rules for settings, checked where they enter: type, range and finiteness.

A `Rule` says what a setting accepts, in words for the error message, and tests a value:
`rule.check("reward.speed_limit", nan)` raises ValueError("reward.speed_limit must be None
(no fold) or a finite number > 0 (m/s), got nan"). The env's settings (`drlurban.task.env`), the
traffic (`drlurban.sim.scene.TrafficConfig`), the reward and the agents' configs
(`drlurban.agents.algorithms`) each keep one table of rules, a rule per setting; the command
lines use the argparse types at the end (`positive_int`, ...), so that argparse names the
flag. This module sits in the first stage so that every stage can use it.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np


@dataclass(frozen=True)
class Rule:
    """What a setting accepts: `accepted` in words (the end of "X must be ..."), `test` the
    check of a value, `refusal` the error's wording."""

    accepted: str
    test: Callable[[Any], bool]
    refusal: str = "{name} must be {accepted}, got {value!r}"

    def check(self, name: str, value):
        """`value`, or ValueError naming the setting, the value and what is accepted."""
        if not self.test(value):
            raise ValueError(self.refusal.format(name=name, accepted=self.accepted, value=value))
        return value


def is_real(value) -> bool:
    """An int or float (numpy's too), not a bool."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def is_integer(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _bounds(low, high, low_open: bool, high_open: bool) -> str:
    if low is not None and high is not None:
        return f" in {'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"
    if low is not None:
        return f" {'>' if low_open else '>='} {low}"
    if high is not None:
        return f" {'<' if high_open else '<='} {high}"
    return ""


def _within(value, low, high, low_open: bool, high_open: bool) -> bool:
    if low is not None and (value < low or (low_open and value == low)):
        return False
    return not (high is not None and (value > high or (high_open and value == high)))


def number(low=None, high=None, *, low_open: bool = False, high_open: bool = False, unit: str | None = None) -> Rule:
    """A finite real number (int or float, not a bool) within the bounds (None: unbounded)."""
    words = "a finite number" + _bounds(low, high, low_open, high_open) + (f" ({unit})" if unit else "")
    return Rule(words, lambda v: is_real(v) and _finite(v) and _within(v, low, high, low_open, high_open))


def _finite(value) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # an int beyond the floats
        return False


def integer(low=None, high=None) -> Rule:
    """An int (numpy's too, not a bool; 2.0 is refused) within [low, high]."""
    if (low, high) == (1, None):
        words = "a positive integer"
    elif (low, high) == (0, None):
        words = "a non-negative integer"
    else:
        words = "an integer" + _bounds(low, high, False, False)
    return Rule(words, lambda v: is_integer(v) and _within(v, low, high, False, False))


def flag() -> Rule:
    return Rule("True or False", lambda v: isinstance(v, (bool, np.bool_)))


def choice(values) -> Rule:
    """One of the strings `values` ("unknown scenario 'busy'; accepted: ['dense', 'empty']")."""
    values = tuple(values)
    return Rule(f"one of {sorted(values)}", lambda v: isinstance(v, str) and v in values,
                "unknown {name} {value!r}; accepted: " + str(sorted(values)))


def optional(rule: Rule, meaning: str = "") -> Rule:
    """None (meaning, in words: "None (no fold)") or what `rule` accepts."""
    return Rule(f"None{f' ({meaning})' if meaning else ''} or {rule.accepted}", lambda v: v is None or rule.test(v))


def sequence(item: Rule, items: str, *, length: int | None = None, distinct: bool = False) -> Rule:
    """A non-empty list or tuple (of `length` values if given) of values that `item` accepts;
    `items`: those values in words, plural ("positive integers")."""
    words = f"a {'non-empty ' if length is None else ''}list of {'' if length is None else f'{length} '}" \
            f"{'distinct ' if distinct else ''}{items}"

    def test(v) -> bool:
        if not isinstance(v, (tuple, list)) or not v or (length is not None and len(v) != length):
            return False
        if not all(item.test(x) for x in v):
            return False
        return not distinct or len({float(x) for x in v}) == len(v)

    return Rule(words, test)


def mapping(what: str = "settings") -> Rule:
    return Rule(f"a dict of {what}", lambda v: isinstance(v, dict))


def check_table(rules: dict[str, Rule], values: dict, where: str = "") -> None:
    """Every value by its rule; the error names `where.key`. A key without a rule is refused."""
    for key, value in values.items():
        name = f"{where}.{key}" if where else key
        if key not in rules:
            raise ValueError(f"{name} has no rule to check it; settings with rules: {sorted(rules)}")
        rules[key].check(name, value)


# -- argparse types: the error names the flag -------------------------------------------
def _argument(rule: Rule, parse: Callable[[str], Any]) -> Callable[[str], Any]:
    def convert(text: str):
        try:
            value = parse(text)
        except ValueError:
            value = None
        if value is None or not rule.test(value):
            raise argparse.ArgumentTypeError(f"must be {rule.accepted}, got {text!r}")
        return value

    convert.__name__ = rule.accepted  # argparse names the type in some messages
    return convert


positive_int = _argument(integer(1), int)
non_negative_int = _argument(integer(0), int)
finite_positive_float = _argument(number(0, low_open=True), float)
finite_non_negative_float = _argument(number(0), float)
