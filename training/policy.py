"""A saved SB3 model as a platoon :class:`~platoon_env.analysis.episodes.Policy` (``reset()``/``act(obs_dict)``).

A run folder written by ``platoon train`` holds::

    model.zip          the final model (SB3 ``save``)
    vecnormalize.pkl   observation statistics (if trained with VecNormalize)
    config.json        EnvConfig, algorithm, hyper-parameters, residual scale, command line
    eval/best_model.zip, eval/vecnormalize.pkl    best model on the validation seeds
    checkpoints/model_<N>_steps.zip, checkpoints/model_vecnormalize_<N>_steps.pkl

:func:`load_policy` finds the statistics and the configuration beside the zip (or one folder up
for the configuration), so the residual mode and the observation layout come with the model.

The policies shipped with the package are run folders of the same shape in ``training/policies/``
(package data, installed with the wheel): :func:`shipped_policy` gives the folder of one by name,
and :func:`resolve_model_path` takes that name wherever it takes a path (``platoon evaluate
--policy ppo_residual``) unless a file or folder of that name exists.
"""

from __future__ import annotations

import pickle
import re
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from platoon_env.config import EnvConfig
from platoon_env.envs.actions import combine_residual
from platoon_env.envs.agents import follower_index
from training.config import env_config_from_dict, load_run_config

__all__ = ["LoadedModel", "LearnedPolicy", "load_model", "resolve_model_path", "shipped_policy",
           "shipped_policy_names", "SHIPPED_POLICIES_DIR", "BUILTIN_POLICIES", "LEARNED", "SHIPPED", "check_policy_spec",
           "import_policy", "is_import_path"]

#: the folder of the shipped policies (one run folder per policy; package data)
SHIPPED_POLICIES_DIR = Path(__file__).resolve().parent / "policies"
#: policies named without a file: the paper's controller, pure pursuit, and the trivial lower bounds
BUILTIN_POLICIES = ("paper", "pure_pursuit", "random", "zero")
#: the policies trained by an experiment's ``[train]`` (found in the folder of ``platoon train --config``)
LEARNED = "learned"
#: every shipped policy (:func:`shipped_policy_names`), in name order
SHIPPED = "shipped"
_IMPORT_RE = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_][\w.]*")


@dataclass
class LoadedModel:
    """A model with what is needed to run it: normaliser, residual scale, env configuration."""

    path: Path
    model: Any  # stable_baselines3 BaseAlgorithm
    normalizer: Any | None  # VecNormalize (unpickled, no venv) or None
    residual_scale: float | None
    env_config: EnvConfig | None  # as trained (None if no config.json)
    run_config: dict[str, Any] | None


def shipped_policy_names() -> tuple[str, ...]:
    """Names of the policies shipped with the package (folders of :data:`SHIPPED_POLICIES_DIR`)."""
    if not SHIPPED_POLICIES_DIR.is_dir():
        return ()
    return tuple(sorted(p.name for p in SHIPPED_POLICIES_DIR.iterdir() if (p / "model.zip").is_file()))


def shipped_policy(name: str = "ppo_residual") -> Path:
    """The run folder of the shipped policy ``name`` (pass it to :func:`load_model`)."""
    names = shipped_policy_names()
    if name not in names:
        raise ValueError(f"no shipped policy {name!r}; shipped: {', '.join(names) or 'none'}")
    return SHIPPED_POLICIES_DIR / name


def resolve_model_path(spec: str | Path) -> Path:
    """``PATH.zip``, a run folder (its ``model.zip``), or the name of a shipped policy
    (:func:`shipped_policy_names`) when no file or folder of that name exists."""
    p = Path(spec)
    if not p.exists() and str(spec) in shipped_policy_names():
        p = shipped_policy(str(spec))
    if p.is_dir():
        p = p / "model.zip"
    if p.suffix != ".zip":
        raise ValueError(f"a learned policy is a .zip file or a run folder, got {str(spec)!r}")
    if not p.is_file():
        raise FileNotFoundError(f"no model at {str(p)!r}")
    return p


def is_import_path(spec: str) -> bool:
    """Whether ``spec`` reads as ``"module:attr"`` (and no file of that name exists)."""
    return isinstance(spec, str) and _IMPORT_RE.fullmatch(spec) is not None and not Path(spec).exists()


def import_policy(spec: str) -> Any:
    """The object ``"module:attr"`` names: a policy class or factory (see :func:`check_policy_spec`);
    ImportError / ValueError naming ``spec`` otherwise."""
    import importlib

    module_name, _, attr = spec.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except Exception as exc:  # the user's module failed to import: name it
        raise ImportError(f"policy {spec!r}: cannot import {module_name}: {type(exc).__name__}: {exc}") from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"policy {spec!r}: {module_name} has no attribute {attr}")
        obj = getattr(obj, part)
    if not (hasattr(obj, "for_config") or callable(obj)):
        raise ValueError(f"policy {spec!r}: {attr} is neither a class with for_config(EnvConfig) nor a callable "
                         "make(EnvConfig) -> policy")
    return obj


def check_policy_spec(spec: Any) -> None:
    """ValueError (or FileNotFoundError / ImportError) naming ``spec`` unless it is a policy the
    benchmark can run: one of :data:`BUILTIN_POLICIES`, :data:`LEARNED`, :data:`SHIPPED`, a shipped policy's name,
    a model (``PATH.zip`` or a run folder) or ``"module:attr"`` naming a class with
    ``for_config(EnvConfig)`` or a callable ``make(EnvConfig)``, either giving an object with
    ``reset()`` and ``act(obs_dict)`` (one per world) or ``act_batch(obs (N, D)) -> (N, 2)``."""
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"a policy must be a non-empty string, got {spec!r}")
    if spec in BUILTIN_POLICIES or spec in (LEARNED, SHIPPED) or spec in shipped_policy_names():
        return
    if is_import_path(spec):
        import_policy(spec)
        return
    p = Path(spec)
    if not p.exists() and p.suffix != ".zip" and "/" not in spec:
        shipped = ", ".join(shipped_policy_names()) or "none"
        names = ", ".join(BUILTIN_POLICIES + (LEARNED, SHIPPED))
        raise ValueError(f"{spec!r} is not a policy: give one of {names}, a shipped policy ({shipped}), a model "
                         "(PATH.zip or a run folder) or 'module:attr'")
    resolve_model_path(spec)


def _normalizer_path(model_path: Path) -> Path | None:
    candidates = [model_path.parent / "vecnormalize.pkl"]
    m = re.fullmatch(r"(.*)_(\d+)_steps", model_path.stem)  # CheckpointCallback naming
    if m:
        candidates.insert(0, model_path.parent / f"{m.group(1)}_vecnormalize_{m.group(2)}_steps.pkl")
    return next((c for c in candidates if c.is_file()), None)


def load_model(spec: str | Path, residual_scale: float | None = None) -> LoadedModel:
    """Load a model saved by ``platoon train`` (``residual_scale`` overrides the saved one; with no
    ``config.json`` it is the only source)."""
    from stable_baselines3 import PPO, SAC

    path = resolve_model_path(spec)
    found = load_run_config(path)
    config_path, run = found if found is not None else (None, None)
    algo = (run or {}).get("train", {}).get("algo")
    if algo is None:  # no config: the zip says which algorithm it is
        algo = "sac" if "SAC" in _zip_class_name(path) else "ppo"
    cls = {"ppo": PPO, "sac": SAC}.get(algo)
    if cls is None:
        raise ValueError(f"{path}: unknown algorithm {algo!r} in config.json")
    model = cls.load(path, device="cpu")
    norm_path = _normalizer_path(path)
    normalizer = None
    if norm_path is not None:
        with norm_path.open("rb") as f:
            normalizer = pickle.load(f)
    elif run is not None and run.get("train", {}).get("normalize"):
        raise FileNotFoundError(f"{path}: trained with VecNormalize but no vecnormalize.pkl beside it")
    if residual_scale is None and run is not None:
        residual_scale = run.get("train", {}).get("residual_scale")
    env_config = None
    if run is not None and "env_config" in run:
        # fields a later version dropped are ignored; only those of the observation layout and the robot
        # (what the model reads and commands) are worth a warning when running a model
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            env_config = env_config_from_dict(run["env_config"], f"{config_path} env_config", strict=False)
        for w in caught:
            if ".observation" in str(w.message) or ".robot" in str(w.message):
                warnings.warn(str(w.message), stacklevel=2)
    return LoadedModel(path, model, normalizer, residual_scale, env_config, run)


def _zip_class_name(path: Path) -> str:
    import zipfile

    try:
        with zipfile.ZipFile(path) as z:
            return z.read("data").decode("utf-8", "replace")[:4000]
    except (KeyError, zipfile.BadZipFile):
        raise ValueError(f"{path}: not a stable-baselines3 model file") from None


class LearnedPolicy:
    """Runs a :class:`LoadedModel` on the observation dicts of the parallel env (deterministic
    actions; in residual mode added to the paper controller's; with ``safety_shield`` the speed
    governor caps the result, as in training: :class:`platoon_env.envs.wrappers.ActionShield`)."""

    def __init__(self, loaded: LoadedModel, env: Any, deterministic: bool = True, safety_shield: bool = True) -> None:
        self.loaded = loaded
        self.deterministic = deterministic
        self.shield = None
        if safety_shield:
            from platoon_env.envs.wrappers import ActionShield

            base = env.unwrapped if hasattr(env, "unwrapped") else env
            self.shield = ActionShield(base.config, base.layout)
        self.controller = None
        if loaded.residual_scale:
            from baselines.paper_controller import PaperController

            self.controller = PaperController.for_env(env)
        space = env.observation_space(env.possible_agents[0])
        expected = loaded.model.observation_space.shape
        if space.shape != expected:
            raise ValueError(f"{loaded.path}: the model expects observations of shape {expected}, "
                             f"the env gives {space.shape} (observation config differs)")

    def reset(self) -> None:
        if self.controller is not None:
            self.controller.reset()

    def act(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        agents = list(observations)
        if not agents:
            return {}
        batch = np.stack([observations[a] for a in agents]).astype(np.float32)
        if self.loaded.normalizer is not None:
            batch = self.loaded.normalizer.normalize_obs(batch)
        actions, _ = self.loaded.model.predict(batch, deterministic=self.deterministic)
        out = {a: np.asarray(actions[k], dtype=np.float32) for k, a in enumerate(agents)}
        base = None
        if self.controller is not None:
            base = self.controller.act(observations)
            scale = float(self.loaded.residual_scale)
            out = {a: combine_residual(base[a], out[a], scale) for a in agents}
        if self.shield is not None:
            out = {a: self.shield.apply(observations[a], np.clip(out[a], -1.0, 1.0), follower_index(a) or 0,
                                        None if base is None else base[a]) for a in agents}
        return out
