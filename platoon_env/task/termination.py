"""Termination and truncation rules.

A follower's episode ends when one of its task's rules fires. The two default rules are compiled
into the step and cannot be removed: ``collision`` *terminates* a follower that hit a wall, a robot
or a person (it stops for good), and ``episode_end`` *truncates* every follower at ``max_cycles``,
at the end of the scenario, or when the leader is stopped by a follower running into it. A user's
rule is a function of the per-step record returning a bool ``(E, F)`` array::

    @termination("too_far")
    def too_far(rec):
        return rec.gap_error_m > 3.0

``info[agent]["ended_by"]`` names the rule that ended the follower's episode ("" while it runs).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from platoon_env.config import ConfigError

__all__ = ["TerminationRule", "termination", "truncation", "DEFAULT_RULES", "BUILTIN_RULES", "rules_table"]

#: the compiled rules: name -> (kind, meaning)
BUILTIN_RULES: dict[str, tuple[str, str]] = {
    "collision": ("terminate", "the follower hit a wall, a robot or a person"),
    "episode_end": ("truncate", "max_cycles, the end of the scenario, or the leader stopped by a collision"),
}
KINDS = ("terminate", "truncate")


@dataclass(frozen=True)
class TerminationRule:
    """A named rule; ``kind`` ``"terminate"`` (the MDP ended: no bootstrap) or ``"truncate"`` (cut
    short: bootstrap); ``fn(record) -> bool (E, F)`` for a user rule, none for a compiled one."""

    name: str
    fn: Callable[[Any], np.ndarray] | None = field(default=None, compare=False)
    kind: str = "terminate"
    meaning: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"TerminationRule.name must be a non-empty string, got {self.name!r}")
        if self.kind not in KINDS:
            raise ConfigError(f"TerminationRule {self.name!r}: kind must be one of {KINDS}, got {self.kind!r}")
        if self.fn is None and self.name not in BUILTIN_RULES:
            raise ConfigError(f"TerminationRule {self.name!r}: a rule needs fn (a function of the record)")
        if self.fn is not None and not callable(self.fn):
            raise ConfigError(f"TerminationRule {self.name!r}: fn must be callable, got {self.fn!r}")

    @property
    def builtin(self) -> bool:
        return self.fn is None


def termination(name: str, *, meaning: str = "") -> Callable[[Callable], TerminationRule]:
    """Decorator: a function of the record as a rule that *terminates* the follower."""

    def wrap(fn: Callable) -> TerminationRule:
        return TerminationRule(name, fn, "terminate", meaning or (fn.__doc__ or "").strip().split("\n")[0])

    return wrap


def truncation(name: str, *, meaning: str = "") -> Callable[[Callable], TerminationRule]:
    """Decorator: a function of the record as a rule that *truncates* the follower's episode."""

    def wrap(fn: Callable) -> TerminationRule:
        return TerminationRule(name, fn, "truncate", meaning or (fn.__doc__ or "").strip().split("\n")[0])

    return wrap


DEFAULT_RULES: tuple[TerminationRule, ...] = tuple(TerminationRule(name, kind=kind, meaning=text)
                                                   for name, (kind, text) in BUILTIN_RULES.items())


def rules_table() -> str:
    """The compiled rules as a Markdown table."""
    rows = ["| rule | kind | when |", "|---|---|---|"]
    rows += [f"| `{name}` | {kind} | {text} |" for name, (kind, text) in BUILTIN_RULES.items()]
    return "\n".join(rows)
