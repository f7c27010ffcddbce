"""Samplers: a scenario field that is drawn anew every episode from the world's generator.

Any field of a :class:`~platoon_env.task.scenarios.RouteScenario` may be a sampler instead of a
value (as navground's properties may be); each episode draws it from the episode's scenario stream,
so a seeded reset gives the same draw::

    RouteScenario("my_lab", map="lab.yaml", waypoints=..., leader_speed_mps=uniform(0.1, 0.25))
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from platoon_env.config import ConfigError

__all__ = ["Sampler", "uniform", "choice", "normal", "integers", "sample"]


class Sampler:
    """A value drawn per episode: :meth:`draw` with the episode's generator; :meth:`bounds` the
    smallest and largest value it can give (for spaces and checks)."""

    def draw(self, rng: np.random.Generator) -> Any:  # pragma: no cover - interface
        raise NotImplementedError

    def bounds(self) -> tuple[Any, Any]:  # pragma: no cover - interface
        raise NotImplementedError


def _finite(owner: str, name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not math.isfinite(value):
        raise ConfigError(f"{owner}.{name} must be a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class uniform(Sampler):  # noqa: N801 - reads as a distribution in scenario definitions
    """Uniform on ``[low, high)``."""

    low: float
    high: float

    def __post_init__(self) -> None:
        lo, hi = _finite("uniform", "low", self.low), _finite("uniform", "high", self.high)
        if hi < lo:
            raise ConfigError(f"uniform.high must be >= low ({lo}), got {self.high!r}")

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))

    def bounds(self) -> tuple[float, float]:
        return float(self.low), float(self.high)


@dataclass(frozen=True)
class normal(Sampler):  # noqa: N801
    """Normal with ``mean`` and ``std``, clipped to ``[low, high]``."""

    mean: float
    std: float
    low: float = -math.inf
    high: float = math.inf

    def __post_init__(self) -> None:
        _finite("normal", "mean", self.mean)
        if _finite("normal", "std", self.std) < 0:
            raise ConfigError(f"normal.std must be >= 0, got {self.std!r}")
        if not self.low <= self.mean <= self.high:
            raise ConfigError(f"normal: mean must lie in [low, high] = [{self.low}, {self.high}], got {self.mean!r}")

    def draw(self, rng: np.random.Generator) -> float:
        return float(min(max(rng.normal(self.mean, self.std), self.low), self.high))

    def bounds(self) -> tuple[float, float]:
        return float(self.low), float(self.high)


@dataclass(frozen=True)
class integers(Sampler):  # noqa: N801
    """A uniform integer in ``[low, high]`` (both included)."""

    low: int
    high: int

    def __post_init__(self) -> None:
        for name in ("low", "high"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise ConfigError(f"integers.{name} must be an integer, got {v!r}")
        if self.high < self.low:
            raise ConfigError(f"integers.high must be >= low ({self.low}), got {self.high!r}")

    def draw(self, rng: np.random.Generator) -> int:
        return int(rng.integers(self.low, self.high + 1))

    def bounds(self) -> tuple[int, int]:
        return int(self.low), int(self.high)


@dataclass(frozen=True)
class choice(Sampler):  # noqa: N801
    """One of ``options``, uniformly (or with probabilities ``p``)."""

    options: Sequence[Any]
    p: Sequence[float] | None = None

    def __post_init__(self) -> None:
        opts = tuple(self.options)
        if not opts:
            raise ConfigError("choice.options must not be empty")
        object.__setattr__(self, "options", opts)
        if self.p is not None:
            p = tuple(float(x) for x in self.p)
            if len(p) != len(opts) or any(not math.isfinite(x) or x < 0 for x in p) or abs(sum(p) - 1.0) > 1e-9:
                raise ConfigError(f"choice.p must be {len(opts)} probabilities summing to 1, got {self.p!r}")
            object.__setattr__(self, "p", p)

    def draw(self, rng: np.random.Generator) -> Any:
        return self.options[int(rng.choice(len(self.options), p=self.p))]

    def bounds(self) -> tuple[Any, Any]:
        try:
            return min(self.options), max(self.options)
        except TypeError:
            return self.options[0], self.options[-1]


def sample(value: Any, rng: np.random.Generator) -> Any:
    """``value`` itself, or a draw when it is a :class:`Sampler`."""
    return value.draw(rng) if isinstance(value, Sampler) else value
