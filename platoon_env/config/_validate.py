"""Small validators shared by the frozen config dataclasses.

Every check raises :class:`ConfigError` (a ``ValueError``) whose message names the field and the
offending value, so a typo or a bad number fails at construction time instead of deep inside a
simulation step.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any


class ConfigError(ValueError):
    """A configuration value is invalid. The message names the field and the value."""


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def finite(owner: str, name: str, value: Any) -> float:
    if not _is_real(value) or not math.isfinite(value):
        raise ConfigError(f"{owner}.{name} must be a finite number, got {value!r}")
    return float(value)


def positive(owner: str, name: str, value: Any) -> float:
    v = finite(owner, name, value)
    if v <= 0.0:
        raise ConfigError(f"{owner}.{name} must be > 0, got {value!r}")
    return v


def non_negative(owner: str, name: str, value: Any) -> float:
    v = finite(owner, name, value)
    if v < 0.0:
        raise ConfigError(f"{owner}.{name} must be >= 0, got {value!r}")
    return v


def in_range(owner: str, name: str, value: Any, lo: float, hi: float, *, lo_open: bool = False,
             hi_open: bool = False) -> float:
    v = finite(owner, name, value)
    bad_lo = v <= lo if lo_open else v < lo
    bad_hi = v >= hi if hi_open else v > hi
    if bad_lo or bad_hi:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ConfigError(f"{owner}.{name} must be in {lb}{lo}, {hi}{rb}, got {value!r}")
    return v


def positive_int(owner: str, name: str, value: Any, *, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"{owner}.{name} must be an integer >= {minimum}, got {value!r}")
    return value


def one_of(owner: str, name: str, value: Any, choices: Iterable[Any]) -> Any:
    choices = tuple(choices)
    if value not in choices:
        raise ConfigError(f"{owner}.{name} must be one of {choices}, got {value!r}")
    return value


def boolean(owner: str, name: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{owner}.{name} must be a bool, got {value!r}")
    return value


def instance(owner: str, name: str, value: Any, cls: type) -> Any:
    if not isinstance(value, cls):
        raise ConfigError(f"{owner}.{name} must be a {cls.__name__}, got {value!r}")
    return value
