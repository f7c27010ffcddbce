"""Fields with a declared domain, for the frozen dataclasses of the SLAM configuration.

A field is declared with :func:`real`, :func:`interval`, :func:`count`, :func:`flag` or
:func:`choice`, which keep its :class:`Domain` in the field's metadata; :func:`check_fields`
validates every field of an instance against its domain and raises
:class:`~platoon_env.config._validate.ConfigError` naming the field's full path and the value, e.g.
``SlamConfig.search.spread_xy_base_m must be > 0, got 0.0``. A real number is always finite (no
NaN, no infinity) and never a bool; an integer is a Python ``int`` (not a bool, not a float).
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field, fields
from typing import Any

from platoon_env.config._validate import ConfigError

__all__ = ["Domain", "real", "interval", "count", "flag", "choice", "domain_of", "check_fields"]


@dataclass(frozen=True)
class Domain:
    """The values a field accepts.

    ``kind``: ``"real"`` (a finite number), ``"count"`` (an integer), ``"flag"`` (a bool) or
    ``"choice"`` (one of ``choices``). Bounds ``lo`` / ``hi`` (None: none), open or closed;
    ``interval``: report the bounds together (``must be in [lo, hi] unit``) rather than one at a time
    (``must be > lo``, ``must be <= hi``)."""

    kind: str
    lo: float | None = None
    lo_open: bool = False
    hi: float | None = None
    hi_open: bool = False
    choices: tuple = ()
    unit: str = ""
    interval: bool = False

    def check(self, path: str, value: Any) -> None:
        """Raise ConfigError naming ``path`` and ``value`` unless ``value`` lies in the domain."""
        if self.kind == "flag":
            if not isinstance(value, bool):
                raise ConfigError(f"{path} must be a bool, got {value!r}")
        elif self.kind == "choice":
            if not isinstance(value, str) or value not in self.choices:
                raise ConfigError(f"{path} must be one of {self.choices}, got {value!r}")
        elif self.kind == "count":
            if isinstance(value, bool) or not isinstance(value, int) or value < self.lo:
                raise ConfigError(f"{path} must be an integer >= {self.lo}, got {value!r}")
            if self.hi is not None and value > self.hi:
                raise ConfigError(f"{path} must be <= {self.hi:g}, got {value!r}")
        else:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(f"{path} must be a finite number, got {value!r}")
            self._check_bounds(path, value)

    def _check_bounds(self, path: str, value: float) -> None:
        below = self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo)
        above = self.hi is not None and (value >= self.hi if self.hi_open else value > self.hi)
        if not (below or above):
            return
        unit = f" {self.unit}" if self.unit else ""
        if self.interval:
            lb, rb = "(" if self.lo_open else "[", ")" if self.hi_open else "]"
            raise ConfigError(f"{path} must be in {lb}{self.lo:g}, {self.hi:g}{rb}{unit}, got {value!r}")
        if below:
            raise ConfigError(f"{path} must be {'>' if self.lo_open else '>='} {self.lo:g}{unit}, got {value!r}")
        raise ConfigError(f"{path} must be {'<' if self.hi_open else '<='} {self.hi:g}{unit}, got {value!r}")


#: key of a field's :class:`Domain` in its metadata; not the key of the specs' own domains
#: (:func:`platoon_env.config._validate.domains`), whose tools expect their domain classes
DOMAIN_KEY = "slam_domain"


def _field(default: Any, domain: Domain) -> Any:
    return field(default=default, metadata={DOMAIN_KEY: domain})


def real(default: float, *, gt: float | None = None, ge: float | None = None, lt: float | None = None,
         le: float | None = None, unit: str = "") -> Any:
    """A finite real field, bounded below by ``gt`` (open) or ``ge`` and above by ``lt`` or ``le``."""
    return _field(default, Domain("real", gt if gt is not None else ge, gt is not None,
                                  lt if lt is not None else le, lt is not None, unit=unit))


def interval(default: float, lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False,
             unit: str = "") -> Any:
    """A finite real field in the interval from ``lo`` to ``hi`` (reported as one interval)."""
    return _field(default, Domain("real", lo, lo_open, hi, hi_open, unit=unit, interval=True))


def count(default: int, *, ge: int = 1, le: int | None = None) -> Any:
    """An integer field ``>= ge`` (and ``<= le``)."""
    return _field(default, Domain("count", ge, False, le, False))


def flag(default: bool) -> Any:
    """A bool field."""
    return _field(default, Domain("flag"))


def choice(default: str, choices: tuple[str, ...]) -> Any:
    """A string field, one of ``choices``."""
    return _field(default, Domain("choice", choices=tuple(choices)))


def domain_of(f) -> Domain | None:
    """The :class:`Domain` of a dataclass field (None for a field declared otherwise)."""
    return f.metadata.get(DOMAIN_KEY)


def check_fields(obj: Any, path: str) -> None:
    """Check every field of the dataclass instance ``obj`` that has a domain; ``path`` names it
    (``SlamConfig.search``)."""
    for f in fields(obj):
        dom = domain_of(f)
        if dom is not None:
            dom.check(f"{path}.{f.name}", getattr(obj, f.name))


def default_of(f) -> Any:
    """The default value of a dataclass field."""
    return f.default_factory() if f.default is MISSING else f.default
