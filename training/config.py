"""The training configuration and its JSON form (saved as ``config.json`` beside the model)."""

from __future__ import annotations

import dataclasses
import json
import typing
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from platoon_env.config import LOCALIZATION_MODES, EnvConfig, MotionNoise, RewardConfig

__all__ = ["TrainConfig", "ALGOS", "TRAIN_REWARD_OVERRIDES", "DEFAULT_RESIDUAL_SCALE", "default_hparams",
           "env_config_to_dict", "env_config_from_dict", "save_json", "load_run_config", "CONFIG_FILE"]

ALGOS = ("ppo", "sac")
DEFAULT_RESIDUAL_SCALE = 0.3  # [-] a = clip(a_baseline + 0.3 * a_policy): +-0.15 m/s, +-0.45 rad/s at most
CONFIG_FILE = "config.json"
#: Training reward: a collision penalty of 100 was cheaper than the discounted cost of riding out a
#: formation change with large errors, so a direct-control policy learned to crash on purpose; 1000
#: removes that incentive (now also the env's default; kept here so old runs stay reproducible).
TRAIN_REWARD_OVERRIDES: dict[str, Any] = {"collision_penalty": 1000.0}


def default_hparams(algo: str, residual: bool) -> dict[str, Any]:
    """Hyper-parameters of the SB3 algorithm (keyword arguments of ``PPO``/``SAC``)."""
    if algo == "ppo":
        return {
            "n_steps": 128,  # per entry: 32 entries (16 worlds x 2 followers) -> 4096 per rollout
            "batch_size": 256,
            "n_epochs": 10,
            "learning_rate": 3e-4,
            "gamma": 0.99,
            "gae_lambda": 0.95,
            "clip_range": 0.2,
            "ent_coef": 0.0,
            "vf_coef": 0.5,
            "max_grad_norm": 0.5,
            # residual: start close to the baseline (small exploration around a near-zero correction)
            "policy_kwargs": {"net_arch": [64, 64], "log_std_init": -1.0 if residual else -0.5},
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
            "policy_kwargs": {"net_arch": [256, 256], "log_std_init": -2.0 if residual else -1.0},
        }
    raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")


@dataclass
class TrainConfig:
    """Everything ``platoon train`` needs; saved (with the command line) as ``config.json``."""

    out: str
    algo: str = "ppo"
    timesteps: int = 200_000  # follower steps (SB3 timesteps: env steps x followers, summed over env copies)
    localization: str = "ground_truth"
    scenario: str = "random"
    seed: int = 0
    n_envs: int = 16  # worlds of the batched simulator; the VecEnv has n_envs x n_followers entries
    max_cycles: int | None = None  # episode cap [steps]; None: the scenario's end (random: 1200)
    residual_scale: float | None = None  # None: direct control; > 0: residual on the paper controller
    normalize: bool = True  # VecNormalize on observations and rewards (statistics saved with the model)
    eval_freq: int = 100_000  # [timesteps] between evaluations on the validation seeds; 0: none
    eval_episodes: int = 4  # validation episodes per evaluation
    checkpoint_freq: int = 200_000  # [timesteps] between checkpoints; 0: none
    torch_threads: int = 1
    progress: bool = True
    hparams: dict[str, Any] = field(default_factory=dict)  # overrides of default_hparams
    # overrides of the env's RewardConfig for training (evaluation always uses the env's default reward)
    reward: dict[str, Any] = field(default_factory=lambda: dict(TRAIN_REWARD_OVERRIDES))

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"--algo must be one of {ALGOS}, got {self.algo!r}")
        if self.localization not in LOCALIZATION_MODES:
            raise ValueError(f"--localization must be one of {LOCALIZATION_MODES}, got {self.localization!r}")
        for name in ("timesteps", "n_envs", "eval_episodes", "torch_threads"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be an integer >= 1, got {value!r}")
        for name in ("eval_freq", "checkpoint_freq"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"--{name.replace('_', '-')} must be an integer >= 0, got {value!r}")
        if self.residual_scale is not None and not 0 < self.residual_scale <= 2:
            raise ValueError(f"--residual scale must be in (0, 2], got {self.residual_scale!r}")
        self.env_config()  # validates scenario and max_cycles (ConfigError is a ValueError)
        _check_hparam_names(self.algo, self.hparams)

    @property
    def residual(self) -> bool:
        return self.residual_scale is not None

    def env_config(self) -> EnvConfig:
        try:
            reward = dataclasses.replace(RewardConfig(), **self.reward)
        except TypeError:
            names = [f.name for f in dataclasses.fields(RewardConfig)]
            raise ValueError(f"--reward: unknown field in {sorted(self.reward)}; fields are {names}") from None
        return EnvConfig(scenario=self.scenario, localization=self.localization, max_cycles=self.max_cycles,
                         reward=reward)

    def algo_hparams(self) -> dict[str, Any]:
        hp = default_hparams(self.algo, self.residual)
        extra = dict(self.hparams)
        if "policy_kwargs" in extra:
            hp["policy_kwargs"] = {**hp["policy_kwargs"], **extra.pop("policy_kwargs")}
        hp.update(extra)
        return hp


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
    return dataclasses.asdict(config)


def _from_dict(cls: type, data: dict[str, Any], where: str, strict: bool) -> Any:
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown and strict:
        raise ValueError(f"{where}: unknown field(s) {unknown} for {cls.__name__}")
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
    config = _from_dict(EnvConfig, data, where, strict)
    if "motion" not in data:
        observation = data.get("observation", {})
        config = dataclasses.replace(config, motion=MotionNoise.off(), observation=dataclasses.replace(
            config.observation, safety=bool(observation.get("safety", False))))
    return config


def save_json(path: Path, data: Any) -> None:
    path.write_text(json.dumps(data, indent=2, sort_keys=False, default=str) + "\n")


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
