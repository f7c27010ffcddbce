"""The training configuration and its JSON form (saved as ``config.json`` beside the model).

:class:`TrainConfig` is frozen and validated: every option of ``platoon train`` is checked (type,
range, and upper bounds no sensible run reaches — ``MAX_TIMESTEPS``, ``MAX_N_ENVS``...) and every
``--hparam`` by name and, for the hyper-parameters listed in ``HPARAM_RULES``, by type and range,
before any file or env is created; the message names the option and the value.
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from platoon_env.config import EnvConfig, MotionNoise, RewardConfig
from platoon_env.slam.config import nest_flat_fields

__all__ = ["TrainConfig", "MixEntry", "default_train_env", "ALGOS", "DEFAULT_RESIDUAL_SCALE", "default_hparams",
           "with_reward", "env_config_to_dict", "env_config_from_dict", "save_json", "load_run_config", "CONFIG_FILE",
           "HPARAM_RULES", "MAX_TIMESTEPS", "MAX_N_ENVS", "MAX_ROLLOUT_STEPS"]

ALGOS = ("ppo", "sac")
DEFAULT_RESIDUAL_SCALE = 0.3  # [-] a = clip(a_baseline + 0.3 * a_policy): +-0.15 m/s, +-0.45 rad/s at most
CONFIG_FILE = "config.json"

MAX_TIMESTEPS = 10_000_000_000  # 6,700 x the shipped policy's 1.5 M; months at the measured ~1000 steps/s
MAX_N_ENVS = 1024  # worlds stepped together (the default is 8)
MAX_EVAL_EPISODES = 1000
MAX_TORCH_THREADS = 256
MAX_ROLLOUT_STEPS = 10_000_000  # PPO n_steps x VecEnv entries (the rollout buffer is held in memory)

#: type and range of the hyper-parameters checked before anything runs: (kind, low, high); kinds:
#: "int", "posfloat" (finite, in (low, high]), "float" (finite, in [low, high]), "bool",
#: "gradient_steps" (int in [1, high] or -1), "train_freq" (int or [int, "step"|"episode"]),
#: "ent_coef" (float or "auto" / "auto_<initial value>"), "dict"
HPARAM_RULES: dict[str, tuple[str, float, float]] = {
    "n_steps": ("int", 1, 1_000_000), "batch_size": ("int", 2, 10_000_000), "n_epochs": ("int", 1, 10_000),
    "buffer_size": ("int", 1, 10_000_000), "learning_starts": ("int", 0, MAX_TIMESTEPS),
    "target_update_interval": ("int", 1, MAX_TIMESTEPS), "stats_window_size": ("int", 1, 1_000_000),
    "sde_sample_freq": ("int", -1, 1_000_000), "gradient_steps": ("gradient_steps", 1, 100_000),
    "train_freq": ("train_freq", 1, 1_000_000),
    "learning_rate": ("posfloat", 0.0, 1.0), "gamma": ("posfloat", 0.0, 1.0), "gae_lambda": ("float", 0.0, 1.0),
    "clip_range": ("posfloat", 0.0, 10.0), "vf_coef": ("float", 0.0, 1000.0),
    "max_grad_norm": ("posfloat", 0.0, 1e6), "tau": ("posfloat", 0.0, 1.0), "target_kl": ("posfloat", 0.0, 1e6),
    "ent_coef": ("ent_coef", 0.0, 1000.0),
    "normalize_advantage": ("bool", 0, 1), "use_sde": ("bool", 0, 1), "optimize_memory_usage": ("bool", 0, 1),
    "policy_kwargs": ("dict", 0, 0),
}


def default_hparams(algo: str, residual: bool) -> dict[str, Any]:
    """Hyper-parameters of the SB3 algorithm (keyword arguments of ``PPO``/``SAC``)."""
    if algo == "ppo":
        return {
            "n_steps": 512,  # per entry: 8 worlds x 2 followers -> 8192 per rollout (RESULTS.md: 64 was weaker)
            "batch_size": 256,
            "n_epochs": 10,
            "learning_rate": 3e-4,
            "gamma": 0.99,
            "gae_lambda": 0.95,
            "clip_range": 0.2,
            "ent_coef": 0.0,
            "vf_coef": 0.5,
            "max_grad_norm": 0.5,
            # residual: start close to the baseline (small exploration around a near-zero correction);
            # SB3's Adam (eps 1e-5) in torch's fused form: one kernel per step instead of ~10 per tensor
            "policy_kwargs": {"net_arch": [64, 64], "log_std_init": -1.0 if residual else -0.5,
                              "optimizer_kwargs": {"eps": 1e-5, "fused": True}},
        }
    if algo == "sac":
        return {
            "learning_rate": 3e-4,
            "buffer_size": 300_000,
            "batch_size": 256,
            "learning_starts": 5_000,
            "gamma": 0.99,
            "tau": 0.005,
            "train_freq": 1,
            "gradient_steps": 1,
            "policy_kwargs": {"net_arch": [256, 256], "log_std_init": -2.0 if residual else -1.0,
                              "optimizer_kwargs": {"fused": True}},
        }
    raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")


@dataclass(frozen=True)
class MixEntry:
    """One part of a training mix: ``worlds`` worlds of ``env`` (``name`` labels it in logs)."""

    name: str
    worlds: int
    env: EnvConfig

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"MixEntry.name must be a non-empty string, got {self.name!r}")
        if isinstance(self.worlds, bool) or not isinstance(self.worlds, int) or not 1 <= self.worlds <= MAX_N_ENVS:
            raise ValueError(f"MixEntry.worlds must be an integer in [1, {MAX_N_ENVS}], got {self.worlds!r}")
        if not isinstance(self.env, EnvConfig):
            raise ValueError(f"MixEntry.env must be an EnvConfig, got {self.env!r}")


def default_train_env() -> EnvConfig:
    """The env ``platoon train`` trains on without ``--config``: procedural maps (``"random"``)."""
    return EnvConfig(scenario="random")


@dataclass(frozen=True)
class TrainConfig:
    """Everything ``platoon train`` needs; saved (with the command line) as ``config.json``.

    ``env`` is the whole :class:`EnvConfig` the policy is trained on (faults, task, reward and
    all) and validated on; with a ``mix`` the training worlds are the mix's (``n_envs`` is their
    total) and ``env`` is the validation env."""

    out: str
    env: EnvConfig = field(default_factory=default_train_env)
    algo: str = "ppo"
    timesteps: int = 200_000  # follower steps (SB3 timesteps: env steps x followers, summed over env copies)
    seed: int = 0
    n_envs: int = 8  # worlds of the batched simulator; the VecEnv has n_envs x n_followers entries
    residual_scale: float | None = None  # None: direct control; > 0: residual on the paper controller
    normalize: bool = True  # VecNormalize on observations and rewards (statistics saved with the model)
    eval_freq: int = 100_000  # [timesteps] between evaluations on the validation seeds; 0: none
    eval_episodes: int = 4  # validation episodes per evaluation
    checkpoint_freq: int = 200_000  # [timesteps] between checkpoints; 0: none
    torch_threads: int = 1
    progress: bool = True
    hparams: dict[str, Any] = field(default_factory=dict)  # overrides of default_hparams
    safety_shield: bool = True  # the speed governor caps the learned policy's speed (training and validation)
    mix: tuple[MixEntry, ...] = ()  # training worlds of several envs (see the class docstring)

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"--algo must be one of {ALGOS}, got {self.algo!r}")
        if not isinstance(self.out, str) or not self.out.strip():
            raise ValueError(f"--out must be a folder name, got {self.out!r}")
        for name, high in (("timesteps", MAX_TIMESTEPS), ("n_envs", MAX_N_ENVS), ("eval_episodes", MAX_EVAL_EPISODES),
                           ("torch_threads", MAX_TORCH_THREADS)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= high:
                raise ValueError(f"--{name.replace('_', '-')} must be an integer >= 1 and <= {high}, got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < 2**63:
            raise ValueError(f"--seed must be an integer >= 0, got {self.seed!r}")
        for name in ("eval_freq", "checkpoint_freq"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_TIMESTEPS:
                raise ValueError(f"--{name.replace('_', '-')} must be an integer >= 0 and <= {MAX_TIMESTEPS}, "
                                 f"got {value!r}")
        if self.residual_scale is not None and (isinstance(self.residual_scale, bool)
                                                or not isinstance(self.residual_scale, (int, float))
                                                or not 0 < self.residual_scale <= 2):
            raise ValueError(f"--residual scale must be in (0, 2], got {self.residual_scale!r}")
        for name in ("normalize", "progress", "safety_shield"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"TrainConfig.{name} must be a bool, got {getattr(self, name)!r}")
        if not isinstance(self.hparams, dict):
            raise ValueError(f"TrainConfig.hparams must be a dict, got {self.hparams!r}")
        if not isinstance(self.env, EnvConfig):
            raise ValueError(f"TrainConfig.env must be an EnvConfig, got {self.env!r}")
        self._check_mix()
        for env in self.envs():
            env_config_to_dict(env)  # a run must be resumable: its scenario and task must be nameable
        _check_hparam_names(self.algo, self.hparams)
        for key, value in self.hparams.items():
            _check_hparam_value(key, value)

    def _check_mix(self) -> None:
        try:
            mix = tuple(self.mix)
        except TypeError:
            raise ValueError(f"TrainConfig.mix must be a tuple of MixEntry, got {self.mix!r}") from None
        for entry in mix:
            if not isinstance(entry, MixEntry):
                raise ValueError(f"TrainConfig.mix must hold MixEntry items, got {entry!r}")
        names = [entry.name for entry in mix]
        if len(set(names)) != len(names):
            raise ValueError(f"TrainConfig.mix must have distinct names, got {names}")
        object.__setattr__(self, "mix", mix)
        if mix and sum(entry.worlds for entry in mix) != self.n_envs:
            raise ValueError(f"--n-envs must be the mix's worlds in total ({sum(e.worlds for e in mix)}) when "
                             f"training on a mix, got {self.n_envs!r}")

    @property
    def residual(self) -> bool:
        return self.residual_scale is not None

    def envs(self) -> tuple[EnvConfig, ...]:
        """The training envs: the mix's, or ``(env,)``."""
        return tuple(entry.env for entry in self.mix) or (self.env,)

    def record(self) -> dict[str, Any]:
        """The JSON form (``config.json``'s ``"train"``): every field but the envs, which are
        saved beside it (``"env_config"``, ``"mix"``)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in ("env", "mix")}

    @classmethod
    def from_record(cls, record: Mapping[str, Any], where: str, **changes: Any) -> TrainConfig:
        """The configuration saved in a ``config.json`` (:meth:`record` plus the envs) with
        ``changes``; a field of an older version is left out."""
        names = {f.name for f in dataclasses.fields(cls)}
        saved = {k: v for k, v in dict(record["train"]).items() if k in names and k not in ("env", "mix")}
        env = env_config_from_dict(record["env_config"], f"{where} env_config")
        mix = tuple(MixEntry(m["name"], int(m["worlds"]), env_config_from_dict(m["env_config"],
                                                                                 f"{where} mix[{m['name']}]"))
                    for m in record.get("mix", ()))
        return cls(**{**saved, "env": env, "mix": mix, **changes})

    def algo_hparams(self) -> dict[str, Any]:
        hp = default_hparams(self.algo, self.residual)
        extra = dict(self.hparams)
        if "policy_kwargs" in extra:
            hp["policy_kwargs"] = {**hp["policy_kwargs"], **extra.pop("policy_kwargs")}
        hp.update(extra)
        return hp


def with_reward(env: EnvConfig, overrides: Mapping[str, Any]) -> EnvConfig:
    """``env`` with the :class:`RewardConfig` fields ``overrides`` changed (``--reward KEY=VALUE``);
    ValueError naming an unknown field, ConfigError naming a bad value."""
    names = [f.name for f in dataclasses.fields(RewardConfig)]
    unknown = sorted(set(overrides) - set(names))
    if unknown:
        raise ValueError(f"--reward: unknown field(s) {unknown}; the fields of RewardConfig are {names}")
    return dataclasses.replace(env, reward=dataclasses.replace(env.reward, **overrides))


def _check_hparam_value(key: str, value: Any) -> None:
    """Type and range of one ``--hparam`` (those of :data:`HPARAM_RULES`; others are left to SB3)."""
    rule = HPARAM_RULES.get(key)
    if rule is None:
        return
    kind, low, high = rule
    shown = value if isinstance(value, str) else json.dumps(value)
    bad = f"--hparam {key}={shown}"
    low_s, high_s = (f"{int(x):_}" if float(x).is_integer() else f"{x:g}" for x in (low, high))

    def is_int(v: Any) -> bool:
        return isinstance(v, int) and not isinstance(v, bool)

    def in_range(v: Any, open_low: bool = False) -> bool:
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            return False
        return (v > low if open_low else v >= low) and v <= high

    if kind == "int":
        if not (is_int(value) and in_range(value)):
            raise ValueError(f"{bad}: must be an integer in [{low_s}, {high_s}]")
    elif kind == "gradient_steps":
        if not (is_int(value) and (value == -1 or in_range(value))):
            raise ValueError(f"{bad}: must be an integer in [{low_s}, {high_s}] or -1 (as many as steps collected)")
    elif kind == "train_freq":
        n = value[0] if isinstance(value, list) and len(value) == 2 and value[1] in ("step", "episode") else value
        if not (is_int(n) and in_range(n)):
            raise ValueError(f'{bad}: must be an integer in [{low_s}, {high_s}] or [N, "step"|"episode"]')
    elif kind == "posfloat":
        if not in_range(value, open_low=True):
            raise ValueError(f"{bad}: must be a number in ({low_s}, {high_s}]")
    elif kind == "float":
        if not in_range(value):
            raise ValueError(f"{bad}: must be a number in [{low_s}, {high_s}]")
    elif kind == "ent_coef":
        if isinstance(value, str):
            try:
                ok = value == "auto" or (value.startswith("auto_") and float(value[5:]) > 0)
            except ValueError:
                ok = False
        else:
            ok = in_range(value)
        if not ok:
            raise ValueError(f'{bad}: must be a number in [{low_s}, {high_s}], "auto" or "auto_<initial value>"')
    elif kind == "bool":
        if not isinstance(value, bool):
            raise ValueError(f"{bad}: must be true or false")
    elif kind == "dict" and not isinstance(value, dict):
        raise ValueError(f"{bad}: must be a JSON object, e.g. '{{\"net_arch\": [64, 64]}}'")


def _check_hparam_names(algo: str, hparams: dict[str, Any]) -> None:
    """A misspelt ``--hparam`` fails here, naming it, before any file or env is created."""
    try:
        import inspect

        from stable_baselines3 import PPO, SAC
    except ImportError:  # pragma: no cover - the train extra is missing; SB3 will say so itself
        return
    cls = {"ppo": PPO, "sac": SAC}[algo]
    allowed = set(inspect.signature(cls.__init__).parameters) - {"self", "policy", "env"}
    unknown = sorted(set(hparams) - allowed)
    if unknown:
        raise ValueError(f"--hparam: {cls.__name__} has no argument {', '.join(unknown)}; "
                         f"it takes {', '.join(sorted(allowed))}")


# ---------------------------------------------------------------------- EnvConfig <-> JSON
def env_config_to_dict(config: EnvConfig) -> dict[str, Any]:
    """``config`` as plain data for a JSON file: the scenario by name and the task by import path
    (ValueError when they cannot be named: a run must be resumable and reproducible from its file)."""
    data = dataclasses.asdict(dataclasses.replace(config, scenario="paper", task=None))
    data["scenario"] = _scenario_name(config.scenario)
    data["task"] = _task_path(config.task)
    return data


def _scenario_name(scenario: Any) -> str:
    from platoon_env.task.scenarios import get_scenario

    if isinstance(scenario, str):
        return scenario
    name = getattr(scenario, "name", None)
    try:
        registered = get_scenario(name) if isinstance(name, str) else None
    except ValueError:
        registered = None
    if registered != scenario:
        raise ValueError(f"EnvConfig.scenario {scenario!r} cannot be saved by name: register it "
                         "(platoon_env.task.scenarios.register_scenario) or give it as 'module:attr'")
    return name


def _task_path(task: Any) -> str | None:
    if task is None or isinstance(task, str):
        return task
    if getattr(task, "is_default", False):
        return None
    raise ValueError("EnvConfig.task: a Task object cannot be saved in a run folder; give it as an import path "
                     "'module:attr' (e.g. --task mypkg.tasks:task) so the run can be resumed and evaluated")


def _from_dict(cls: type, data: dict[str, Any], where: str, strict: bool) -> Any:
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown and strict:
        raise ValueError(f"{where}: unknown field(s) {unknown} for {cls.__name__}; its fields are {sorted(names)}")
    if unknown:
        warnings.warn(f"{where}: ignoring field(s) {unknown} that {cls.__name__} no longer has", stacklevel=3)
    kwargs = {}
    for name, value in data.items():
        if name not in names:
            continue
        hint = hints[name]
        if dataclasses.is_dataclass(hint) and isinstance(value, dict):
            value = _from_dict(hint, value, f"{where}.{name}", strict)
        elif isinstance(value, list) and typing.get_origin(hint) is tuple:
            item = typing.get_args(hint)[0] if typing.get_args(hint) else None
            if dataclasses.is_dataclass(item):
                value = tuple(_from_dict(item, v, f"{where}.{name}[{i}]", strict) if isinstance(v, dict) else v
                              for i, v in enumerate(value))
            else:
                value = tuple(tuple(v) if isinstance(v, list) else v for v in value)
        kwargs[name] = value
    return cls(**kwargs)


def env_config_from_dict(data: dict[str, Any], where: str = "env_config", strict: bool = True) -> EnvConfig:
    """Rebuild an :class:`EnvConfig` from :func:`env_config_to_dict` output. Missing fields take the
    value of the version that wrote the file: a configuration saved before the realism of
    platoon_v1 (no ``motion`` field) runs as it was trained — no actuation noise and the v0
    observation (:meth:`EnvConfig.v0`) — otherwise today's defaults. ``strict=False`` drops, with
    a warning, fields the current version no longer has (a model saved by an older version still
    loads)."""
    if isinstance(data.get("slam"), dict):
        data = {**data, "slam": nest_flat_fields(data["slam"])}
    config = _from_dict(EnvConfig, data, where, strict)
    if "motion" not in data:
        observation = data.get("observation", {})
        config = dataclasses.replace(config, motion=MotionNoise.off(), observation=dataclasses.replace(
            config.observation, safety=bool(observation.get("safety", False))))
    return config


def save_json(path: Path, data: Any) -> None:
    """Write ``data`` as strict JSON (a non-finite number is ``null``) under a temporary name renamed
    to ``path`` when complete (:func:`platoon_env.util.files.atomic_save_json`)."""
    from platoon_env.util.files import atomic_save_json

    atomic_save_json(path, data)


def load_run_config(model_path: Path) -> tuple[Path, dict[str, Any]] | None:
    """``(path, content)`` of the ``config.json`` of a saved model: beside the zip, or one folder up
    (``eval/best_model.zip``, ``checkpoints/model_N_steps.zip``). ``None`` if there is none."""
    for folder in (model_path.parent, model_path.parent.parent):
        path = folder / CONFIG_FILE
        if path.is_file():
            try:
                return path, json.loads(path.read_text())
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}: not valid JSON ({exc})") from None
    return None
