"""The task: what each follower observes, how it is rewarded and when its episode ends.

A :class:`Task` is a frozen list of named parts — observation terms, reward terms, termination
rules — that a researcher composes in their own file; the same object works on every API
(``parallel_env``, the AEC ``env``, ``gymnasium.make`` / ``make_vec``, ``vector_env`` and RLlib) and
in ``platoon train --task module:attr``::

    from platoon_env.task import Task, observation_term, reward_term, termination

    @reward_term("energy", weight=0.1)
    def energy(rec):
        return -(rec.action_v ** 2 + rec.action_omega ** 2)

    task = Task.default().add(energy)
    env = platoon_env.parallel_env(task=task)     # info[agent]["reward_terms"]["energy"]

The default task is compiled into the simulator's step (its observation entries are record columns
gathered by a kernel, its reward terms and rules are computed there); user parts are numpy over
``(E, F)`` arrays of the per-step record, evaluated once per step for all worlds. Functions must be
importable (module level) for the task to pickle (RLlib, subprocesses).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from platoon_env.config import ConfigError, EnvConfig
from platoon_env.config._validate import imported_instance
from platoon_env.task.observation import BoundContext, ObservationLayout, ObservationTerm, default_observation
from platoon_env.task.record import INDEX
from platoon_env.task.reward import BUILTIN_REWARDS, DEFAULT_REWARD_TERMS, RewardTerm
from platoon_env.task.termination import BUILTIN_RULES, DEFAULT_RULES, TerminationRule

__all__ = ["Task", "DefaultObservation", "TaskPlan", "resolve_task", "GATHER_FIELD", "GATHER_LOOKAHEAD",
           "GATHER_SCAN", "GATHER_USER"]

#: how the compiled gather fills an observation position (TaskPlan.gather_kind)
GATHER_USER, GATHER_FIELD, GATHER_LOOKAHEAD, GATHER_SCAN = -1, 0, 1, 2


@dataclass(frozen=True)
class DefaultObservation:
    """The default observation entries of the env's ``ObservationConfig``, less ``without``."""

    without: frozenset[str] = frozenset()

    def terms(self, config) -> tuple[ObservationTerm, ...]:
        return tuple(t for t in default_observation(config) if t.name not in self.without)


@dataclass(frozen=True)
class Task:
    """Observation terms, reward terms and termination rules (see the module docstring).

    ``observations`` holds :class:`ObservationTerm` objects and at most one
    :class:`DefaultObservation` (the default entries, expanded for the env's configuration).
    """

    name: str = "platoon"
    observations: tuple[ObservationTerm | DefaultObservation, ...] = (DefaultObservation(),)
    rewards: tuple[RewardTerm, ...] = DEFAULT_REWARD_TERMS
    terminations: tuple[TerminationRule, ...] = DEFAULT_RULES

    def __post_init__(self) -> None:
        for attr, cls in (("observations", (ObservationTerm, DefaultObservation)), ("rewards", RewardTerm),
                          ("terminations", TerminationRule)):
            try:
                items = tuple(getattr(self, attr))
            except TypeError:
                raise ConfigError(f"Task.{attr} must be a sequence, got {getattr(self, attr)!r}") from None
            for item in items:
                if not isinstance(item, cls):
                    raise ConfigError(f"Task.{attr} holds {item!r}, not a {getattr(cls, '__name__', cls)}")
            object.__setattr__(self, attr, items)
        if sum(isinstance(o, DefaultObservation) for o in self.observations) > 1:
            raise ConfigError("Task.observations holds the default entries more than once")
        for attr in ("rewards", "terminations"):
            names = [t.name for t in getattr(self, attr)]
            dup = sorted({n for n in names if names.count(n) > 1})
            if dup:
                raise ConfigError(f"Task.{attr}: names must be unique, got {dup} more than once")
        missing = [n for n in BUILTIN_RULES if n not in {r.name for r in self.terminations}]
        if missing:
            raise ConfigError(f"Task.terminations must keep the compiled rules {missing} (a collided robot stops "
                              "for good; episodes must end)")

    # ------------------------------------------------------------------ composing
    @classmethod
    def default(cls) -> Task:
        """The default task (the paper's platooning: see the env docstring for its tables)."""
        return cls()

    def add(self, *parts: ObservationTerm | RewardTerm | TerminationRule, weight: float | None = None) -> Task:
        """A copy with ``parts`` appended (observation entries go after the existing ones);
        ``weight`` overrides the weight of the reward terms added."""
        obs, rew, rules = list(self.observations), list(self.rewards), list(self.terminations)
        for p in parts:
            if isinstance(p, ObservationTerm):
                obs.append(p)
            elif isinstance(p, RewardTerm):
                rew.append(p if weight is None else replace(p, weight=weight))
            elif isinstance(p, TerminationRule):
                rules.append(p)
            else:
                raise ConfigError(f"Task.add takes ObservationTerm, RewardTerm or TerminationRule, got {p!r}")
        return replace(self, observations=tuple(obs), rewards=tuple(rew), terminations=tuple(rules))

    def without(self, *names: str) -> Task:
        """A copy without the named parts (default observation entries and reward terms included;
        the compiled rules stay)."""
        names_set = set(names)
        obs = []
        for o in self.observations:
            if isinstance(o, DefaultObservation):
                obs.append(DefaultObservation(o.without | names_set))
            elif o.name not in names_set:
                obs.append(o)
        return replace(self, observations=tuple(obs),
                       rewards=tuple(r for r in self.rewards if r.name not in names_set),
                       terminations=tuple(r for r in self.terminations if r.name not in names_set))

    def with_weights(self, **weights: float) -> Task:
        """A copy with the named reward terms' weights set."""
        known = {r.name for r in self.rewards}
        unknown = sorted(set(weights) - known)
        if unknown:
            raise ConfigError(f"Task.with_weights: unknown reward terms {unknown}; terms are {sorted(known)}")
        return replace(self, rewards=tuple(replace(r, weight=weights[r.name]) if r.name in weights else r
                                           for r in self.rewards))

    def observation_terms(self, config) -> tuple[ObservationTerm, ...]:
        """The observation terms for an ``ObservationConfig`` (the default entries expanded)."""
        out: list[ObservationTerm] = []
        for o in self.observations:
            out.extend(o.terms(config) if isinstance(o, DefaultObservation) else (o,))
        return tuple(out)

    @property
    def is_default(self) -> bool:
        return self == Task()

    def plan(self, config: EnvConfig, context: BoundContext) -> TaskPlan:
        """What the simulator needs to run this task for ``config`` (see :class:`TaskPlan`)."""
        return TaskPlan(self, config, context)


class TaskPlan:
    """A task resolved for one env configuration: the observation layout and the arrays the
    compiled default task reads (gather spec, bounds, default reward weights), and the user parts
    the batch evaluates in numpy after it."""

    def __init__(self, task: Task, config: EnvConfig, context: BoundContext) -> None:
        self.task = task
        terms = task.observation_terms(config.observation)
        self.layout = ObservationLayout(terms, context)
        d = self.layout.size
        self.gather_kind = np.full(d, GATHER_USER, dtype=np.int64)
        self.gather_index = np.zeros(d, dtype=np.int64)
        self.user_observations: list[tuple[slice, ObservationTerm]] = []
        self.needs_scan = False
        for t in terms:
            sl = self.layout.slices[t.name]
            if t.field is not None:
                self.gather_kind[sl] = GATHER_FIELD
                self.gather_index[sl] = INDEX[t.field]
            elif t.vector == "lookahead":
                if t.size != 2 * config.observation.lookahead_points:
                    raise ConfigError(f"observation term {t.name!r}: the lookahead has "
                                      f"{2 * config.observation.lookahead_points} values, got size {t.size}")
                self.gather_kind[sl] = GATHER_LOOKAHEAD
                self.gather_index[sl] = np.arange(t.size)
            elif t.vector == "scan":
                if t.size != config.observation.scan_sectors:
                    raise ConfigError(f"observation term {t.name!r}: the scan has {config.observation.scan_sectors} "
                                      f"sectors, got size {t.size}")
                self.gather_kind[sl] = GATHER_SCAN
                self.gather_index[sl] = np.arange(t.size)
                self.needs_scan = True
            else:
                self.user_observations.append((sl, t))
        self.obs_low, self.obs_high = self.layout.bounds()
        # reward: the compiled terms' weights (0 for terms the task leaves out), then the user terms
        self.reward_weights = np.zeros(len(BUILTIN_REWARDS) + 1)
        self.reward_weights[-1] = config.reward.error_clip_m
        self.reward_names = tuple(r.name for r in task.rewards)
        self.builtin_rewards: list[tuple[int, str]] = []  # (kernel slot, name) in task order
        self.user_rewards: list[tuple[str, float, Any]] = []
        for r in task.rewards:
            w = r.resolved_weight(config.reward)
            if r.builtin:
                slot = BUILTIN_REWARDS[r.name][0]
                self.reward_weights[slot] = w
                self.builtin_rewards.append((slot, r.name))
            else:
                self.user_rewards.append((r.name, w, r.fn))
        self.user_rules = [r for r in task.terminations if not r.builtin]
        self.rule_names = tuple(r.name for r in task.terminations)

    @property
    def has_user_parts(self) -> bool:
        return bool(self.user_observations or self.user_rewards or self.user_rules)


def resolve_task(spec: Task | str | None) -> Task:
    """A :class:`Task` from ``spec``: a Task, None (the default task), or an import path
    ``"module:attr"`` naming a Task, a function returning one, or a Task subclass."""
    if spec is None:
        return Task()
    if isinstance(spec, Task):
        return spec
    if isinstance(spec, str):
        return imported_instance("EnvConfig.task", spec, Task)
    raise ConfigError(f"EnvConfig.task must be None, a Task or an import path 'module:attr', got {spec!r}")
