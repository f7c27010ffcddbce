"""Experiment files: one TOML file says what to train, on which env, and how to evaluate it.

::

    name = "faults"

    [env]                                  # any field of platoon_env.config.EnvConfig
    scenario = "random"
    localization = "slam"
    slam = "improved"                      # a nested spec: a preset name, or a table
    kidnappings = [{time_s = 60.0, robot = 2, dx_m = 0.5}]

    [env.comms]                            # nested specs are sub-tables
    loss_probability = 0.3
    outages = [[30.0, 5.0]]                # tuples are arrays

    [train]
    algorithm = "ppo"                      # ppo | sac
    timesteps = 200000
    seeds = "0-4"                          # a list [0, 1, 2], an integer, or an inclusive range "a-b"
    residual = true                        # residual on the paper controller (false: direct control)
    residual_scale = 0.3
    safety_shield = true                   # the speed governor on the learned policy's actions
    [train.hparams]                        # overrides of training.config.default_hparams
    learning_rate = 3e-4

    [evaluation]                           # defaults of every condition
    episodes = 20                          # per (condition, policy, run); seeds: the first held-out ones
    policies = ["paper", "pure_pursuit", "learned"]

    [[evaluation.conditions]]
    name = "nominal"

    [[evaluation.conditions]]
    name = "bursty_loss"
    [evaluation.conditions.env.comms]      # overrides on top of [env]
    p_good_to_bad = 0.05

**Nested specs.** A field whose type is a frozen config dataclass takes a table (its fields; the
other fields keep their defaults), a string naming one of the class's presets — a public
classmethod taking no argument (``slam = "improved"`` is ``SlamConfig.improved()``, ``motion =
"off"`` is ``MotionNoise.off()``) — or a table with ``preset = "..."`` plus fields changed on top of
it. This is read from the dataclasses themselves (fields, type hints, classmethods), so it follows
their structure as it changes. Integers given for float fields are stored as floats.

**Evaluation seeds.** A condition's ``seeds`` (list, integer or range) must be held-out test seeds
(``>= training.seeds.TEST_SEED_START``: disjoint from the training and validation seeds); without
them, ``episodes = n`` takes the first ``n`` test seeds; with both, ``n`` must be their number. A
condition that sets neither inherits both from ``[evaluation]`` (default: 10 episodes). Every policy
of a condition plays the same episodes. No ``[[evaluation.conditions]]``: one condition, "nominal".

**Errors.** Every problem — an unknown key, a wrong type, a value out of range, a malformed
override — raises one :class:`ExperimentError` (a ``ValueError``) naming the file, the full key path
and the value, e.g. ``exp.toml: env.comms.loss_probability must be in [0.0, 1.0], got 1.5``.

**Overrides** ``key.path=value`` (:func:`load`, :func:`loads`) are applied to the file's content
before it is resolved, so they are checked like the file; the value is read as a TOML value
(``train.timesteps=20000``, ``env.comms.loss_probability=0.5``, ``env.scenario='"random"'``; a bare
word such as ``random`` or ``0-4`` is taken as a string). An element of an array of tables is
addressed by index or by name: ``evaluation.conditions.bursty_loss.env.comms.p_good_to_bad=0.1``.

:func:`dump` writes a resolved experiment as TOML (every env field, every condition as its changes
from ``[env]``) that loads back to an equal :class:`Experiment` (needs ``tomli_w``: the ``bench``
extra).
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import re
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

try:
    import tomllib
except ImportError:  # pragma: no cover - Python 3.10: the same parser as the tomli package (bench extra)
    import tomli as tomllib

from platoon_env.config import EnvConfig
from platoon_env.config import _validate as v
from platoon_env.config._validate import ConfigError
from training.config import DEFAULT_RESIDUAL_SCALE, MixEntry, TrainConfig, _from_dict, _scenario_name
from training.policy import BUILTIN_POLICIES, check_policy_spec
from training.seeds import TEST_SEED_START, heldout_seeds

__all__ = ["Experiment", "TrainSpec", "Condition", "ExperimentError", "POLICIES", "load", "loads", "resolve",
           "apply_overrides", "set_values", "read_document", "parse_document", "dump", "parse_seeds",
           "experiment_of"]

#: the policies a condition names without a file: the two classical controllers, the trivial lower
#: bounds and "learned" (the policies trained by [train], one per training seed); besides them a
#: shipped policy's name, a model path or "module:attr" (:func:`training.policy.check_policy_spec`)
POLICIES = BUILTIN_POLICIES
DEFAULT_EPISODES = 10
MAX_SEEDS = 100_000  # seeds in one list or range
MAX_SEED = 2**63 - 1
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
TOP_KEYS = ("name", "env", "train", "evaluation")
EVALUATION_KEYS = ("episodes", "seeds", "policies", "safety_shield", "matrix", "conditions")
_TRAIN_DEFAULTS = {f.name: f.default for f in dataclasses.fields(TrainConfig)}


class ExperimentError(ValueError):
    """An experiment file (or an override) is invalid; the message names the file, the key path and
    the value."""


class _KeyError(ValueError):
    """A problem at a key path (the file name is added by the caller)."""


# ---------------------------------------------------------------------- seeds
def parse_seeds(value: Any, name: str, minimum: int = 0) -> tuple[int, ...]:
    """Seeds from an integer, a list of integers or an inclusive range ``"a-b"``; ConfigError
    naming ``name`` for anything else, duplicates, more than ``MAX_SEEDS`` or a seed below
    ``minimum`` (``TEST_SEED_START``: held-out test seeds only)."""
    seeds: list[Any]
    if isinstance(value, str):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", value)
        if m is None:
            raise ConfigError(f"{name} must be an integer, a list of integers or a range \"a-b\", got {value!r}")
        lo, hi = int(m.group(1)), int(m.group(2) if m.group(2) is not None else m.group(1))
        if hi < lo or hi - lo + 1 > MAX_SEEDS:
            raise ConfigError(f"{name} must be a range \"a-b\" with a <= b and at most {MAX_SEEDS} seeds, "
                              f"got {value!r}")
        seeds = list(range(lo, hi + 1))
    elif isinstance(value, (list, tuple)):
        seeds = list(value)
    else:
        seeds = [value]
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s <= MAX_SEED:
            raise ConfigError(f"{name} must hold integers in [0, 2^63 - 1], got {s!r} in {value!r}")
    if not seeds or len(seeds) > MAX_SEEDS or len(set(seeds)) != len(seeds):
        raise ConfigError(f"{name} must hold 1 to {MAX_SEEDS} distinct seeds, got {value!r}")
    low = [s for s in seeds if s < minimum]
    if low and minimum == TEST_SEED_START:
        raise ConfigError(f"{name} must be held-out test seeds (>= {TEST_SEED_START}, disjoint from the training "
                          f"and validation seeds, see training.seeds), got {low[0]}")
    if low:
        raise ConfigError(f"{name} must be seeds >= {minimum}, got {low[0]}")
    return tuple(seeds)


def _seeds_text(seeds: tuple[int, ...]) -> str | list[int]:
    """A contiguous run of seeds as ``"a-b"``, anything else as a list."""
    if len(seeds) > 1 and seeds == tuple(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}"
    return list(seeds)


# ---------------------------------------------------------------------- resolved objects
@dataclass(frozen=True)
class TrainSpec:
    """The ``[train]`` table: what ``platoon train`` runs, once per seed (checked by
    :class:`training.config.TrainConfig`'s rules)."""

    algorithm: str = "ppo"  # ppo | sac
    timesteps: int = _TRAIN_DEFAULTS["timesteps"]  # follower steps per run
    seeds: tuple[int, ...] = (0,)  # one training run per seed
    hparams: dict[str, Any] = field(default_factory=dict)  # overrides of default_hparams
    residual: bool = True  # a = clip(a_paper + residual_scale * a_policy); False: direct control
    residual_scale: float = DEFAULT_RESIDUAL_SCALE  # [-]
    safety_shield: bool = True  # the speed governor caps the learned policy's speed (training and evaluation)
    n_envs: int = _TRAIN_DEFAULTS["n_envs"]
    normalize: bool = _TRAIN_DEFAULTS["normalize"]
    eval_freq: int = _TRAIN_DEFAULTS["eval_freq"]  # [timesteps] validation episodes during training; 0: none
    eval_episodes: int = _TRAIN_DEFAULTS["eval_episodes"]
    checkpoint_freq: int = _TRAIN_DEFAULTS["checkpoint_freq"]
    #: training worlds of several envs (``[[train.mix]]``: name, worlds, env overrides on ``[env]``);
    #: empty: ``n_envs`` worlds of ``[env]``
    mix: tuple[MixEntry, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "seeds", parse_seeds(self.seeds, "TrainSpec.seeds"))
        object.__setattr__(self, "mix", tuple(self.mix))
        for name in ("residual", "safety_shield", "normalize"):
            v.boolean("TrainSpec", name, getattr(self, name))
        if not isinstance(self.hparams, dict):
            raise ConfigError(f"TrainSpec.hparams must be a table, got {self.hparams!r}")
        try:
            self.train_config(self.seeds[0], "experiment", self.mix[0].env if self.mix else EnvConfig())
        except ValueError as exc:
            raise ConfigError(_train_message(str(exc))) from None

    @property
    def worlds(self) -> int:
        """Training worlds: the mix's in total, or ``n_envs``."""
        return sum(m.worlds for m in self.mix) if self.mix else self.n_envs

    def train_config(self, seed: int, out: str, env: EnvConfig) -> TrainConfig:
        """The :class:`TrainConfig` of the run with ``seed`` on ``env`` (and this mix, if any)."""
        return TrainConfig(out=out, env=env, algo=self.algorithm, timesteps=self.timesteps, seed=seed,
                           n_envs=self.worlds, residual_scale=self.residual_scale if self.residual else None,
                           normalize=self.normalize, eval_freq=self.eval_freq, eval_episodes=self.eval_episodes,
                           checkpoint_freq=self.checkpoint_freq, progress=False, hparams=dict(self.hparams),
                           safety_shield=self.safety_shield, mix=self.mix)

    @classmethod
    def of(cls, cfg: TrainConfig) -> TrainSpec:
        """The ``[train]`` table of one :class:`TrainConfig` (its seed as the only seed)."""
        return cls(algorithm=cfg.algo, timesteps=cfg.timesteps, seeds=(cfg.seed,), hparams=dict(cfg.hparams),
                   residual=cfg.residual, residual_scale=cfg.residual_scale or DEFAULT_RESIDUAL_SCALE,
                   safety_shield=cfg.safety_shield, n_envs=cfg.n_envs if not cfg.mix else _TRAIN_DEFAULTS["n_envs"],
                   normalize=cfg.normalize, eval_freq=cfg.eval_freq, eval_episodes=cfg.eval_episodes,
                   checkpoint_freq=cfg.checkpoint_freq, mix=cfg.mix)


_TRAIN_MESSAGES = ((re.compile(r"^--hparam (\S+?)=(.*?): (.*)$"), r"TrainSpec.hparams.\1 \3, got \2"),
                   (re.compile(r"^--hparam:"), "TrainSpec.hparams:"),
                   (re.compile(r"^--algo "), "TrainSpec.algorithm "),
                   (re.compile(r"^--residual scale "), "TrainSpec.residual_scale "),
                   (re.compile(r"^TrainConfig\.(\w+)"), r"TrainSpec.\1"))


def _train_message(message: str) -> str:
    """A TrainConfig message (``--timesteps must ...``) in the terms of [train]."""
    for pattern, replacement in _TRAIN_MESSAGES:
        if pattern.search(message):
            return pattern.sub(replacement, message, count=1)
    m = re.match(r"^--([a-z][a-z-]*) ", message)
    if m:
        return f"TrainSpec.{m.group(1).replace('-', '_')} {message[m.end():]}"
    return f"TrainSpec: {message}"


@dataclass(frozen=True)
class Condition:
    """One evaluation condition (a task of the benchmark): its env (``[env]`` with the condition's
    overrides), its held-out episode seeds, the policies evaluated on them (see
    :func:`training.policy.check_policy_spec`), whether learned policies run behind the safety
    shield, and optionally its place on a fault sweep (``sweep`` names it, ``level`` is the x of
    the error-vs-fault-level plot)."""

    name: str
    env: EnvConfig
    seeds: tuple[int, ...]
    policies: tuple[str, ...] = ("paper", "pure_pursuit", "learned")
    safety_shield: bool = True  # learned policies run with the speed governor's shield
    sweep: str | None = None
    level: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or NAME_RE.fullmatch(self.name) is None:
            raise ConfigError(f"Condition.name must be a name of letters, digits, '_', '.' or '-', got {self.name!r}")
        v.instance("Condition", "env", self.env, EnvConfig)
        object.__setattr__(self, "seeds", parse_seeds(self.seeds, "Condition.seeds", TEST_SEED_START))
        policies = tuple(self.policies) if isinstance(self.policies, (list, tuple)) else (self.policies,)
        for p in policies:
            try:
                check_policy_spec(p)
            except (ValueError, OSError, ImportError) as exc:
                raise ConfigError(f"Condition.policies: {exc}") from None
        if not policies or len(set(policies)) != len(policies):
            raise ConfigError(f"Condition.policies must name 1 or more distinct policies, got {self.policies!r}")
        object.__setattr__(self, "policies", policies)
        v.boolean("Condition", "safety_shield", self.safety_shield)
        if (self.sweep is None) != (self.level is None):
            raise ConfigError(f"Condition.sweep and level go together (a sweep and the place on it), "
                              f"got sweep={self.sweep!r}, level={self.level!r}")
        if self.sweep is not None:
            if not isinstance(self.sweep, str) or NAME_RE.fullmatch(self.sweep) is None:
                raise ConfigError(f"Condition.sweep must be a name of letters, digits, '_', '.' or '-', "
                                  f"got {self.sweep!r}")
            if isinstance(self.level, bool) or not isinstance(self.level, (int, float)) \
                    or not math.isfinite(self.level):
                raise ConfigError(f"Condition.level must be a finite number, got {self.level!r}")
            object.__setattr__(self, "level", float(self.level))

    @property
    def episodes(self) -> int:
        return len(self.seeds)


@dataclass(frozen=True)
class Experiment:
    """A resolved experiment file."""

    env: EnvConfig
    train: TrainSpec
    conditions: tuple[Condition, ...]
    name: str = "experiment"

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or NAME_RE.fullmatch(self.name) is None:
            raise ConfigError(f"Experiment.name must be a name of letters, digits, '_', '.' or '-', got {self.name!r}")
        names = [c.name for c in self.conditions]
        if not names or len(set(names)) != len(names):
            raise ConfigError(f"Experiment.conditions must have distinct names, got {names}")

    def train_config(self, seed: int, out: str) -> TrainConfig:
        """The :class:`TrainConfig` of the training run with ``seed``: the whole ``[env]`` (and the
        ``[train]`` mix, if any)."""
        return self.train.train_config(seed, out, self.env)

    def condition(self, name: str) -> Condition:
        for c in self.conditions:
            if c.name == name:
                return c
        raise KeyError(f"no condition {name!r}; the conditions are {[c.name for c in self.conditions]}")


def experiment_of(cfg: TrainConfig, name: str = "train") -> Experiment:
    """The experiment of one training run: ``[env]`` = ``cfg.env``, ``[train]`` its options and
    seed, one evaluation condition ("nominal": ``cfg.env`` on the first held-out seeds)."""
    return Experiment(env=cfg.env, train=TrainSpec.of(cfg), name=name,
                      conditions=(Condition("nominal", cfg.env, tuple(heldout_seeds(DEFAULT_EPISODES))),))


# ---------------------------------------------------------------------- tables -> dataclasses
def _plain(value: Any) -> Any:
    """Tuples -> lists, recursively (``dataclasses.asdict`` output -> TOML-like data)."""
    if isinstance(value, dict):
        return {k: _plain(x) for k, x in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(x) for x in value]
    return value


def _presets(cls: type) -> dict[str, Any]:
    """The public classmethods of ``cls`` callable without arguments (its named presets)."""
    out = {}
    for name, attr in vars(cls).items():
        if name.startswith("_") or not isinstance(attr, classmethod):
            continue
        params = inspect.signature(getattr(cls, name)).parameters.values()
        if all(p.default is not p.empty or p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL) for p in params):
            out[name] = getattr(cls, name)
    return out


def _preset(cls: type, name: Any, path: str) -> Any:
    presets = _presets(cls)
    if not isinstance(name, str) or name not in presets:
        choices = f"one of {sorted(presets)}" if presets else "none (the class has no preset)"
        raise _KeyError(f"{path} must be a table or a preset name ({choices}), got {name!r}")
    value = presets[name]()
    if not isinstance(value, cls):
        raise _KeyError(f"{path}: preset {name!r} does not make a {cls.__name__}")
    return value


def _coerce(hint: Any, value: Any) -> Any:
    """An integer for a float field becomes a float (TOML writes ``1`` for ``1.0``)."""
    args = typing.get_args(hint) if typing.get_origin(hint) in (typing.Union, types.UnionType) else (hint,)
    if float in args and int not in args and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def _tuple_item(hint: Any) -> type | None:
    """The dataclass of ``tuple[X, ...]`` fields (``EnvConfig.kidnappings``), else None."""
    args = typing.get_args(hint) if typing.get_origin(hint) is tuple else ()
    return args[0] if args and dataclasses.is_dataclass(args[0]) else None


def _message(exc: Exception, prefixes: Mapping[str, str], path: str) -> str:
    """``exc``'s message with a leading ``Class.field`` / ``Class:`` turned into the key path."""
    text = str(exc)
    for owner, where in prefixes.items():
        if text.startswith(owner + ".") or text.startswith(owner + ":") or text.startswith(owner + " "):
            return where + text[len(owner):]
    return text if text.startswith(path) else f"{path}: {text}"


def _build(cls: type, table: Any, path: str, base: Any = None) -> Any:
    """An instance of the config dataclass ``cls`` from a TOML value at ``path``: a table of fields
    (merged onto ``base``, an instance, if given), a preset name, or a table with ``preset``."""
    if isinstance(table, str):
        return _preset(cls, table, path)
    if not isinstance(table, dict):
        raise _KeyError(f"{path} must be a table, got {table!r}")
    names = {f.name for f in dataclasses.fields(cls)}
    table = dict(table)
    if "preset" in table and "preset" not in names:
        base = _preset(cls, table.pop("preset"), f"{path}.preset")
    hints = typing.get_type_hints(cls)
    data = _plain(dataclasses.asdict(base)) if base is not None else {}
    for key, value in table.items():
        hint = hints.get(key) if key in names else None
        if hint is Any:
            data[key] = value  # a field that takes several kinds (a scenario name or object, a task path)
        elif hint is not None and isinstance(hint, type) and isinstance(value, hint):
            data[key] = value  # already built
        elif hint is not None and dataclasses.is_dataclass(hint):
            data[key] = _build(hint, value, f"{path}.{key}", getattr(base, key) if base is not None else None)
        elif hint is not None and _tuple_item(hint) is not None:
            if not isinstance(value, list):
                raise _KeyError(f"{path}.{key} must be an array of tables, got {value!r}")
            data[key] = [_build(_tuple_item(hint), item, f"{path}.{key}[{i}]") for i, item in enumerate(value)]
        else:
            data[key] = _coerce(hint, value)
    missing = [f.name for f in dataclasses.fields(cls) if f.name not in data
               and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    if missing:
        raise _KeyError(f"{path}.{missing[0]} is required")
    prefixes = {getattr(cls, "PATH", cls.__name__): path}  # a SLAM stage names itself by its path
    for name, hint in hints.items():
        if name in names and dataclasses.is_dataclass(hint):
            prefixes.setdefault(hint.__name__, f"{path}.{name}")
    try:
        return _from_dict(cls, data, path, strict=True)
    except ValueError as exc:
        raise _KeyError(_message(exc, prefixes, path)) from None


# ---------------------------------------------------------------------- the document
def _check_keys(table: Mapping[str, Any], allowed: Sequence[str], path: str) -> None:
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        where = f"{path}: " if path else ""
        raise _KeyError(f"{where}unknown key(s) {unknown}; the keys are {list(allowed)}")


def _condition_seeds(table: Mapping[str, Any], path: str) -> tuple[int, ...]:
    """The seeds of a condition from its ``episodes`` and/or ``seeds``."""
    episodes = table.get("episodes")
    if episodes is not None and (isinstance(episodes, bool) or not isinstance(episodes, int)
                                 or not 1 <= episodes <= MAX_SEEDS):
        raise _KeyError(f"{path}.episodes must be an integer in [1, {MAX_SEEDS}], got {episodes!r}")
    if "seeds" not in table:
        return tuple(heldout_seeds(DEFAULT_EPISODES if episodes is None else episodes))
    try:
        seeds = parse_seeds(table["seeds"], f"{path}.seeds", TEST_SEED_START)
    except ConfigError as exc:
        raise _KeyError(str(exc)) from None
    if episodes is not None and episodes != len(seeds):
        raise _KeyError(f"{path}.episodes must equal the number of seeds ({len(seeds)}), got {episodes!r}")
    return seeds


#: short names of matrix values in condition names (``nominal-slam-n8``)
_MATRIX_NAMES = {("localization", "ground_truth"): "gt", ("localization", "odometry"): "odom",
                 ("localization", "slam"): "slam"}
_MATRIX_PREFIX = {"n_followers": "n"}


def _matrix(evaluation: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The combinations of ``[evaluation.matrix]`` (EnvConfig field -> array of values), in order
    (the last key varies fastest); ``[{}]`` without one."""
    table = evaluation.get("matrix", {})
    if not isinstance(table, dict):
        raise _KeyError(f"evaluation.matrix must be a table of EnvConfig fields -> arrays of values, got {table!r}")
    fields = {f.name for f in dataclasses.fields(EnvConfig)}
    combos: list[dict[str, Any]] = [{}]
    for key, values in table.items():
        if key not in fields:
            raise _KeyError(f"evaluation.matrix: {key!r} is not a field of EnvConfig")
        if not isinstance(values, list) or not values or len({repr(x) for x in values}) != len(values) \
                or any(isinstance(x, (dict, list)) for x in values):
            raise _KeyError(f"evaluation.matrix.{key} must be a non-empty array of distinct plain values, got "
                            f"{values!r}")
        combos = [{**c, key: x} for c in combos for x in values]
    return combos


def _matrix_name(name: str, combo: Mapping[str, Any]) -> str:
    parts = [name]
    for key, value in combo.items():
        text = _MATRIX_NAMES.get((key, value), f"{_MATRIX_PREFIX.get(key, key)}{value}")
        parts.append(re.sub(r"[^A-Za-z0-9_.]", "_", text))
    return "-".join(parts)


def _conditions(evaluation: Any, env: EnvConfig) -> tuple[Condition, ...]:
    if not isinstance(evaluation, dict):
        raise _KeyError(f"evaluation must be a table, got {evaluation!r}")
    _check_keys(evaluation, EVALUATION_KEYS, "evaluation")
    defaults = _condition_seeds(evaluation, "evaluation")
    combos = _matrix(evaluation)
    raw = evaluation.get("conditions", [{"name": "nominal"}])
    if not isinstance(raw, list) or not raw:
        raise _KeyError(f"evaluation.conditions must be a non-empty array of tables, got {raw!r}")
    out = []
    for i, cond in enumerate(raw):
        path = f"evaluation.conditions[{i}]"
        if not isinstance(cond, dict):
            raise _KeyError(f"{path} must be a table, got {cond!r}")
        cond = dict(cond)
        own = {k: cond.pop(k) for k in ("episodes", "seeds") if k in cond}
        seeds = _condition_seeds(own, path) if own else defaults
        cond.setdefault("policies", evaluation.get("policies", list(Condition.policies)))
        cond.setdefault("safety_shield", evaluation.get("safety_shield", Condition.safety_shield))
        in_matrix = cond.pop("matrix", True)
        if not isinstance(in_matrix, bool):
            raise _KeyError(f"{path}.matrix must be true or false, got {in_matrix!r}")
        env_table = cond.pop("env", {})
        for combo in combos if in_matrix else [{}]:
            clash = sorted(set(combo) & set(env_table if isinstance(env_table, dict) else {}))
            if clash:
                raise _KeyError(f"{path}.env.{clash[0]} is also a key of evaluation.matrix; set it in one place")
            table = {**env_table, **combo} if isinstance(env_table, dict) else env_table
            cond_env = _build(EnvConfig, table, f"{path}.env", base=env)
            name = _matrix_name(cond["name"], combo) if isinstance(cond.get("name"), str) else cond.get("name")
            out.append(_build(Condition, {**cond, "name": name, "seeds": list(seeds), "env": cond_env}, path))
    return tuple(out)


def _train(table: Any, env: EnvConfig) -> TrainSpec:
    """The ``[train]`` table; its ``[[train.mix]]`` parts are overrides on ``[env]``."""
    if not isinstance(table, dict):
        raise _KeyError(f"train must be a table, got {table!r}")
    table = dict(table)
    raw = table.pop("mix", [])
    if not isinstance(raw, list):
        raise _KeyError(f"train.mix must be an array of tables, got {raw!r}")
    if raw and "n_envs" in table:
        raise _KeyError("train.n_envs cannot be given with train.mix: the mix's worlds are the training worlds")
    mix = []
    for i, part in enumerate(raw):
        path = f"train.mix[{i}]"
        if not isinstance(part, dict):
            raise _KeyError(f"{path} must be a table, got {part!r}")
        _check_keys(part, ("name", "worlds", "env"), path)
        part_env = _build(EnvConfig, part.get("env", {}), f"{path}.env", base=env)
        mix.append(_build(MixEntry, {**part, "env": part_env}, path))
    spec = _build(TrainSpec, table, "train")
    if not mix:
        return spec
    try:
        return dataclasses.replace(spec, mix=tuple(mix))
    except ConfigError as exc:
        raise _KeyError(_message(exc, {"TrainSpec": "train"}, "train")) from None


def resolve(doc: Mapping[str, Any], source: str = "<experiment>") -> Experiment:
    """The :class:`Experiment` of a parsed TOML document (ExperimentError naming ``source``)."""
    try:
        if not isinstance(doc, Mapping):
            raise _KeyError(f"the document must be a table, got {doc!r}")
        _check_keys(doc, TOP_KEYS, "")
        env = _build(EnvConfig, doc.get("env", {}), "env")
        train = _train(doc.get("train", {}), env)
        conditions = _conditions(doc.get("evaluation", {}), env)
        try:
            return Experiment(env=env, train=train, conditions=conditions, name=doc.get("name", Experiment.name))
        except ConfigError as exc:
            raise _KeyError(_message(exc, {"Experiment.conditions": "evaluation.conditions",
                                           "Experiment": ""}, "")) from None
    except _KeyError as exc:
        raise ExperimentError(f"{source}: {str(exc).lstrip('.')}") from None


def loads(text: str, source: str = "<experiment>", overrides: Sequence[str] = ()) -> Experiment:
    """Parse, override and resolve the TOML ``text``."""
    return resolve(apply_overrides(parse_document(text, source), overrides, source), source)


def load(path: str | Path, overrides: Sequence[str] = ()) -> Experiment:
    """Read, override and resolve the experiment file ``path``."""
    return resolve(apply_overrides(read_document(path), overrides, str(path)), str(path))


# ---------------------------------------------------------------------- overrides
def _override_value(text: str, item: str, source: str) -> Any:
    try:
        return tomllib.loads(f"value = {text}")["value"]
    except tomllib.TOMLDecodeError:
        if re.fullmatch(r"[\w][\w.\-]*", text):
            return text  # a bare word: a string
        raise ExperimentError(f"{source}: override {item!r}: {text!r} is not a TOML value "
                              "(quote strings: key='\"text\"')") from None


def _child(node: Any, key: str, item: str, source: str, walked: str) -> Any:
    """Step from ``node`` into ``key`` (creating tables; a preset name becomes ``{preset = ...}``)."""
    if isinstance(node, list):
        for i, element in enumerate(node):
            if (key.isdigit() and int(key) == i) or (isinstance(element, dict) and element.get("name") == key):
                return element
        raise ExperimentError(f"{source}: override {item!r}: {walked} has no element {key!r} (an index or a name)")
    value = node.get(key)
    if value is None:
        value = node[key] = {}
    elif isinstance(value, str):
        value = node[key] = {"preset": value}
    elif not isinstance(value, (dict, list)):
        raise ExperimentError(f"{source}: override {item!r}: {walked}.{key} is {value!r}, not a table")
    return value


def apply_overrides(doc: Mapping[str, Any], overrides: Sequence[str], source: str = "<experiment>") -> dict[str, Any]:
    """A copy of the document with every ``key.path=value`` of ``overrides`` set."""
    values = []
    for item in overrides:
        key, sep, text = str(item).partition("=")
        if not sep or not all(p.strip() for p in key.split(".")):
            raise ExperimentError(f"{source}: override {item!r}: expected KEY.PATH=VALUE, e.g. train.timesteps=20000")
        values.append((key.strip(), _override_value(text.strip(), item, source), item))
    return _set_all(doc, values, source)


def set_values(doc: Mapping[str, Any], values: Mapping[str, Any], source: str = "<experiment>") -> dict[str, Any]:
    """A copy of the document with each ``values[key.path]`` (a TOML value) set, as
    :func:`apply_overrides` does for ``key.path=value`` strings."""
    return _set_all(doc, [(key, value, f"{key}={value!r}") for key, value in values.items()], source)


def _set_all(doc: Mapping[str, Any], values: Sequence[tuple[str, Any, str]], source: str) -> dict[str, Any]:
    import copy

    out = copy.deepcopy(dict(doc))
    for key, value, item in values:
        parts = [p.strip() for p in key.split(".")]
        node: Any = out
        for depth, part in enumerate(parts[:-1]):
            node = _child(node, part, item, source, ".".join(parts[:depth]) or "the document")
        if isinstance(node, list):
            raise ExperimentError(f"{source}: override {item!r}: {'.'.join(parts[:-1])} is an array; "
                                  "name an element (index or name) and its key")
        node[parts[-1]] = value
    return out


def read_document(path: str | Path) -> dict[str, Any]:
    """The parsed TOML of the experiment file ``path`` (before it is resolved)."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ExperimentError(f"{path}: cannot read the experiment file ({exc.strerror or exc})") from None
    return parse_document(text, str(path))


def parse_document(text: str, source: str = "<experiment>") -> dict[str, Any]:
    """The parsed TOML ``text`` (before it is resolved)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ExperimentError(f"{source}: not valid TOML ({exc})") from None


# ---------------------------------------------------------------------- dump
def _toml_data(config: Any, path: str) -> dict[str, Any]:
    """A config dataclass as TOML data: nested specs as tables, tuples as arrays; a None field is left
    out (TOML has no null; loading gives the default back, which must then be None)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if value is None:
            if f.default is not None:
                raise ExperimentError(f"dump: {path}.{f.name} is None but its default is not; TOML cannot write it")
            continue
        if dataclasses.is_dataclass(value):
            out[f.name] = _toml_data(value, f"{path}.{f.name}")
        elif isinstance(value, tuple) and value and all(dataclasses.is_dataclass(x) for x in value):
            out[f.name] = [_toml_data(x, f"{path}.{f.name}[{i}]") for i, x in enumerate(value)]
        else:
            out[f.name] = _plain(value)
    return out


def _diff(new: Mapping[str, Any], old: Mapping[str, Any]) -> dict[str, Any]:
    out = {}
    for key, value in new.items():
        before = old.get(key)
        if isinstance(value, dict) and isinstance(before, dict):
            sub = _diff(value, before)
            if sub:
                out[key] = sub
        elif value != before:
            out[key] = value
    return out


def _named_env(env: EnvConfig) -> EnvConfig:
    """``env`` with its scenario by name (a registered Scenario object cannot be written as TOML)."""
    return env if isinstance(env.scenario, str) else dataclasses.replace(env, scenario=_scenario_name(env.scenario))


def dump(experiment: Experiment) -> str:
    """The resolved experiment as TOML: every field of ``[env]`` and ``[train]`` (each mix part as
    its changes from ``[env]``), every condition with its seeds, policies, shield, sweep and its
    env's changes from ``[env]``. :func:`loads` of it gives an equal :class:`Experiment`."""
    try:
        import tomli_w
    except ImportError:  # pragma: no cover - the bench extra is missing
        raise ImportError("dump() needs tomli_w: pip install 'platoon_env[bench]'") from None
    base = _toml_data(_named_env(experiment.env), "env")
    spec = experiment.train
    train = _toml_data(dataclasses.replace(spec, mix=()), "train")
    train.pop("mix", None)
    train["seeds"] = _seeds_text(spec.seeds)
    if spec.mix:
        train.pop("n_envs", None)
        train["mix"] = [{"name": m.name, "worlds": m.worlds,
                         **({"env": d} if (d := _diff(_toml_data(_named_env(m.env), f"train.mix[{m.name}].env"),
                                                      base)) else {})} for m in spec.mix]
    conditions = []
    for c in experiment.conditions:
        entry: dict[str, Any] = {"name": c.name, "seeds": _seeds_text(c.seeds), "policies": list(c.policies),
                                 "safety_shield": c.safety_shield, "matrix": False}
        if c.sweep is not None:
            entry.update(sweep=c.sweep, level=c.level)
        changes = _diff(_toml_data(_named_env(c.env), f"conditions[{c.name}].env"), base)
        if changes:
            entry["env"] = changes
        conditions.append(entry)
    doc = {"name": experiment.name, "env": base, "train": train,
           "evaluation": {"conditions": conditions}}
    return "# resolved experiment: every field explicit\n" + tomli_w.dumps(doc)
