"""Small validators shared by the frozen config dataclasses.

Every check raises :class:`ConfigError` (a ``ValueError``) whose message names the field and the
offending value, so a typo or a bad number fails at construction time instead of deep inside a
simulation step.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import MISSING, dataclass, field, fields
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

def import_object(field_name: str, path: str) -> Any:
    """The object an import path ``"module:attr"`` (``attr`` may be dotted) names; a malformed path
    or a failed import is one :class:`ConfigError` naming ``field_name`` and the path."""
    import importlib

    module, sep, attr = path.partition(":")
    if not sep or not module or not attr:
        raise ConfigError(f"{field_name} must be an import path 'module:attr', got {path!r}")
    try:
        obj: Any = importlib.import_module(module)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"{field_name}: cannot import {path!r} ({exc})") from None
    return obj


def imported_instance(field_name: str, path: str, cls: type) -> Any:
    """:func:`import_object`, made a ``cls``: a subclass is instantiated, any other callable that is
    not one already is called; anything else than a ``cls`` then is a :class:`ConfigError`."""
    obj = import_object(field_name, path)
    if (isinstance(obj, type) and issubclass(obj, cls)) or (callable(obj) and not isinstance(obj, cls)):
        obj = obj()
    if not isinstance(obj, cls):
        raise ConfigError(f"{field_name}: {path!r} is not a {cls.__name__} (got {type(obj).__name__})")
    return obj



# ---------------------------------------------------------------------- declared field domains
# A spec declares each field's domain next to its default (``radius_m: float = spec_field(0.25,
# Real(0.01, 2.0))``); :func:`check_fields` validates every declared field, and :func:`domains`
# gives the domains to tools that need them (the configuration fuzz test samples from them).

DOMAIN_KEY = "domain"  # key of a field's domain in its dataclasses metadata


@dataclass(frozen=True)
class Real:
    """A finite real number in ``[lo, hi]`` (an end left out with ``lo_open`` / ``hi_open``)."""

    lo: float
    hi: float
    lo_open: bool = False
    hi_open: bool = False

    def check(self, owner: str, name: str, value: Any) -> float:
        return in_range(owner, name, value, self.lo, self.hi, lo_open=self.lo_open, hi_open=self.hi_open)


@dataclass(frozen=True)
class Integer:
    """An integer (a Python ``int``, not a bool) in ``[lo, hi]``."""

    lo: int
    hi: int

    def check(self, owner: str, name: str, value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or not self.lo <= value <= self.hi:
            raise ConfigError(f"{owner}.{name} must be an integer in [{self.lo}, {self.hi}], got {value!r}")
        return value


@dataclass(frozen=True)
class Flag:
    """A bool."""

    def check(self, owner: str, name: str, value: Any) -> bool:
        return boolean(owner, name, value)


@dataclass(frozen=True)
class Windows:
    """A tuple of at most ``max_count`` ``(start_s, duration_s)`` time windows [s], each end checked
    by its domain."""

    start: Real
    duration: Real
    max_count: int

    def check(self, owner: str, name: str, value: Any) -> tuple[tuple[float, float], ...]:
        if isinstance(value, (str, bytes)):
            raise ConfigError(f"{owner}.{name} must be (start, duration) pairs, got {value!r}")
        try:
            pairs = tuple(tuple(p) for p in value)
        except TypeError:
            raise ConfigError(f"{owner}.{name} must be (start, duration) pairs, got {value!r}") from None
        if len(pairs) > self.max_count:
            raise ConfigError(f"{owner}.{name} must hold at most {self.max_count} pairs, got {len(pairs)}")
        out = []
        for k, pair in enumerate(pairs):
            if len(pair) != 2:
                raise ConfigError(f"{owner}.{name}[{k}] must be a (start, duration) pair, got {pair!r}")
            out.append((self.start.check(owner, f"{name}[{k}].start_s", pair[0]),
                        self.duration.check(owner, f"{name}[{k}].duration_s", pair[1])))
        return tuple(out)


Domain = Real | Integer | Flag | Windows


def spec_field(default: Any = MISSING, domain: Domain | None = None) -> Any:
    """A dataclass field with ``default`` (none: a required field) whose values must lie in ``domain``."""
    if domain is None:
        raise TypeError("spec_field needs a domain")
    return field(default=default, metadata={DOMAIN_KEY: domain})


def domains(cls_or_obj: Any) -> dict[str, Domain]:
    """``{field name: domain}`` of every field of a spec dataclass that declares one."""
    return {f.name: f.metadata[DOMAIN_KEY] for f in fields(cls_or_obj) if DOMAIN_KEY in f.metadata}


def check_fields(obj: Any) -> None:
    """Check every declared field of the frozen dataclass ``obj`` against its domain, in field order
    (the first bad one raises), and store the normalised value (a float for :class:`Real`, the
    tuple of float pairs for :class:`Windows`)."""
    owner = type(obj).__name__
    for name, domain in domains(obj).items():
        object.__setattr__(obj, name, domain.check(owner, name, getattr(obj, name)))
