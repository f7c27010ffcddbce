"""Reward terms: each named, weighted, and reported per step in ``info["reward_terms"]``.

The reward of a follower at a step is the sum of its task's terms, each ``weight x value`` (as
highway-env's ``_rewards()`` and VMAS scenarios' reward parts). The default terms are compiled into
the simulator's step and their weights come from :class:`platoon_env.config.RewardConfig` unless
the task sets them; a user's term is a function of the per-step record returning ``(E, F)``::

    @reward_term("energy", weight=0.1)
    def energy(rec):
        return -(rec.action_v ** 2 + rec.action_omega ** 2)

=============  ==============================  =========================================
term           value (per step)                weight (``RewardConfig`` field)
=============  ==============================  =========================================
``alive``      1                               ``alive_bonus`` (0)
``tracking``   ``-min(e_track, clip)^2``        ``tracking_weight_per_m2`` (10 / m^2)
``gap``        ``-min(|e_gap|, clip)^2``        ``gap_weight_per_m2`` (10 / m^2)
``effort``     ``-a_omega^2``                   ``effort_weight`` (0.01)
``rate``       ``-|a - a_prev|^2``              ``rate_weight`` (0.05)
``collision``  ``-1`` when the follower hits     ``collision_penalty`` (1000)
=============  ==============================  =========================================

``e_track``, ``e_gap`` are the *true* errors (record ``tracking_error_m``, ``gap_error_m``),
clipped at ``RewardConfig.error_clip_m``; ``a`` the normalised action.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from platoon_env.config import ConfigError, RewardConfig

__all__ = ["RewardTerm", "reward_term", "DEFAULT_REWARD_TERMS", "BUILTIN_REWARDS", "rewards_table"]

#: the compiled default terms: name -> (slot in the kernel, RewardConfig weight field, value as text)
BUILTIN_REWARDS: dict[str, tuple[int, str, str]] = {
    "alive": (0, "alive_bonus", "1"),
    "tracking": (1, "tracking_weight_per_m2", "-min(e_track, clip)^2"),
    "gap": (2, "gap_weight_per_m2", "-min(abs(e_gap), clip)^2"),
    "effort": (3, "effort_weight", "-a_omega^2"),
    "rate": (4, "rate_weight", "-sum((a - a_prev)^2)"),
    "collision": (5, "collision_penalty", "-1 when the follower collides"),
}


@dataclass(frozen=True)
class RewardTerm:
    """A named reward term: ``weight x value``. ``fn(record) -> (E, F)`` for a user term; a default
    term has no ``fn`` (it is compiled) and takes its weight from ``RewardConfig`` when ``weight``
    is None."""

    name: str
    fn: Callable[[Any], np.ndarray] | None = field(default=None, compare=False)
    weight: float | None = None
    meaning: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"RewardTerm.name must be a non-empty string, got {self.name!r}")
        if self.fn is None and self.name not in BUILTIN_REWARDS:
            raise ConfigError(f"RewardTerm {self.name!r}: a term needs fn (a function of the record); the "
                              f"compiled terms are {tuple(BUILTIN_REWARDS)}")
        if self.fn is not None and not callable(self.fn):
            raise ConfigError(f"RewardTerm {self.name!r}: fn must be callable, got {self.fn!r}")
        if self.fn is not None and self.weight is None:
            object.__setattr__(self, "weight", 1.0)
        if self.weight is not None:
            w = self.weight
            if isinstance(w, bool) or not isinstance(w, (int, float)) or not math.isfinite(w):
                raise ConfigError(f"RewardTerm {self.name!r}: weight must be a finite number, got {w!r}")
            object.__setattr__(self, "weight", float(w))

    @property
    def builtin(self) -> bool:
        return self.fn is None

    def resolved_weight(self, reward: RewardConfig) -> float:
        """The weight in effect: the term's own, or the ``RewardConfig`` field of a default term."""
        if self.weight is not None:
            return self.weight
        return float(getattr(reward, BUILTIN_REWARDS[self.name][1]))


def reward_term(name: str, *, weight: float = 1.0, meaning: str = "") -> Callable[[Callable], RewardTerm]:
    """Decorator: a function of the record as a :class:`RewardTerm` named ``name``."""

    def wrap(fn: Callable) -> RewardTerm:
        return RewardTerm(name, fn, weight, meaning or (fn.__doc__ or "").strip().split("\n")[0])

    return wrap


#: the default task's terms (weights from RewardConfig)
DEFAULT_REWARD_TERMS: tuple[RewardTerm, ...] = tuple(RewardTerm(name, meaning=text)
                                                     for name, (_, _, text) in BUILTIN_REWARDS.items())


def rewards_table(reward: RewardConfig | None = None) -> str:
    """The default reward terms as a Markdown table (term, value, weight field and its value)."""
    rc = reward or RewardConfig()
    rows = ["| term | value per step | weight (`RewardConfig` field) |", "|---|---|---|"]
    for name, (_, key, text) in BUILTIN_REWARDS.items():
        rows.append(f"| `{name}` | `{text}` | `{key}` = {getattr(rc, key):g} |")
    return "\n".join(rows)
