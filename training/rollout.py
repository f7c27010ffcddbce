"""Held-out episodes of one policy, stepped together: the benchmark's episode runner.

:func:`run_episodes` plays one episode per seed, all in one :class:`platoon_env.core.BatchSim`
(world ``e`` plays seed ``seeds[e]``; a world behaves exactly as it would alone, so a cell's
results do not depend on how its episodes are batched), and records per step what the metrics
need (:class:`EpisodeArrays`). A policy acts on the batch's observations through the
:class:`BatchPolicy` interface; :func:`build_policy` makes one from a :class:`PolicySpec`:

==================  =============================================================================
kind                policy
==================  =============================================================================
``paper``           the paper's spline + PI control law (:class:`PaperControlLaw`, one slot per
                    follower of each world)
``pure_pursuit``    pure pursuit + constant time headway (:class:`baselines.PurePursuitController`)
``random``          uniform actions, one generator per world seeded from its episode seed
``zero``            stands still
``model``           a model of ``platoon train`` (:func:`training.policy.load_model`): deterministic
                    actions, in residual mode added to the paper law's, behind the safety shield
                    if ``safety_shield``
``import``          ``"module:attr"``: ``attr.for_config(config)`` or ``attr(config)``; an object
                    with ``act_batch(obs) -> actions`` is called once per step for every live
                    follower, one with ``reset()`` / ``act(obs_dict)`` is made once per world
==================  =============================================================================

The classical controllers govern their speed themselves (the speed governor is part of their
law); the shield applies to the ``model`` and ``import`` kinds only.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from platoon_env.config import EnvConfig

__all__ = ["PolicySpec", "BatchPolicy", "EpisodeArrays", "resolve_policy", "build_policy", "policy_env",
           "run_episodes", "RECORDED"]

#: the record fields kept per step (see platoon_env.task.record)
RECORDED = ("time_s", "tracking_error_m", "gap_error_m", "pose_error_m", "time_to_collision_s", "collided",
            "speed_mps")
SHIELDED_KINDS = ("model", "import")


@dataclass(frozen=True)
class PolicySpec:
    """A policy of the benchmark, resolved: ``name`` (its label in the tables), ``kind`` (see the
    module docstring), ``source`` (what the user wrote), ``path`` (a model's zip), whether the
    shield applies, and ``fingerprint`` (the model files' SHA-256: a cell knows which model it scored)."""

    name: str
    kind: str
    source: str
    path: str | None = None
    safety_shield: bool = False
    fingerprint: str = ""

    @property
    def shield_text(self) -> str:
        """"on" / "off" for the kinds the shield applies to, "built-in" for the classical controllers."""
        if self.kind in SHIELDED_KINDS:
            return "on" if self.safety_shield else "off"
        return "built-in governor" if self.kind in ("paper", "pure_pursuit") else "none"


def _sha256(paths: Sequence[Path]) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(Path(p).read_bytes())
    return h.hexdigest()


def _model_label(path: Path) -> str:
    label = path.parent.name if path.stem == "model" else path.stem
    if path.stem == "best_model" or path.parent.name == "checkpoints":
        label = f"{path.parent.parent.name}.{path.stem.removeprefix('model_')}"
    return re.sub(r"[^A-Za-z0-9_.-]", "_", label) or "model"


def resolve_policy(spec: str, safety_shield: bool = True, name: str | None = None) -> PolicySpec:
    """The :class:`PolicySpec` of ``spec`` (see :func:`training.policy.check_policy_spec`; the
    shield only matters for models and imported policies). ``name`` overrides the label."""
    from training.policy import BUILTIN_POLICIES, LEARNED, check_policy_spec, is_import_path, resolve_model_path

    check_policy_spec(spec)
    if spec == LEARNED:
        raise ValueError("policy 'learned' names the runs of [train]: give their folder (--runs DIR)")
    if spec in BUILTIN_POLICIES:
        return PolicySpec(name or spec, spec, spec)
    if is_import_path(spec):
        return PolicySpec(name or spec, "import", spec, safety_shield=bool(safety_shield))
    path = resolve_model_path(spec)
    files = [path] + [p for p in (path.parent / "vecnormalize.pkl",) if p.is_file()]
    label = spec if "/" not in spec and not Path(spec).exists() else _model_label(path)
    return PolicySpec(name or label, "model", spec, str(path), bool(safety_shield), _sha256(files))


class BatchPolicy(Protocol):
    """Actions for the live followers of every world of a batch."""

    def act(self, obs: np.ndarray, live: np.ndarray) -> np.ndarray:
        """Actions ``(E * F, 2)`` for observations ``(E * F, D)`` (rows of followers not ``live``
        are ignored)."""


class _Law:
    def __init__(self, config: EnvConfig, layout, n_slots: int) -> None:
        from platoon_env.control.controller import PaperControlLaw

        self.law = PaperControlLaw.for_config(config, layout.index, n_slots=n_slots)
        self.slots = np.arange(n_slots)

    def act(self, obs: np.ndarray, live: np.ndarray) -> np.ndarray:
        return self.law.act_slots(obs, np.where(live, self.slots, -1)).astype(np.float64)


def _shield(config: EnvConfig, layout, on: bool):
    from platoon_env.envs.wrappers import ActionShield

    return ActionShield(config, layout) if on else None


class _Stateless:
    """``act_batch(obs (N, D)) -> (N, 2)`` on the live rows, clipped, optionally shielded."""

    def __init__(self, act_batch, shield=None, n_followers: int = 1) -> None:
        self.act_batch, self.shield, self.f_n = act_batch, shield, n_followers

    def act(self, obs: np.ndarray, live: np.ndarray) -> np.ndarray:
        out = np.zeros((obs.shape[0], 2))
        rows = np.flatnonzero(live)
        if rows.size:
            a = np.clip(np.asarray(self.act_batch(obs[rows]), dtype=np.float64).reshape(rows.size, 2), -1.0, 1.0)
            out[rows] = self.shield.apply_batch(obs[rows], a, rows % self.f_n) if self.shield is not None else a
        return out


class _Random:
    def __init__(self, seeds: Sequence[int], n_followers: int) -> None:
        self.rngs = [np.random.default_rng([int(s), 0x52414E44]) for s in seeds]  # per world, from its seed
        self.f_n = n_followers

    def act(self, obs: np.ndarray, live: np.ndarray) -> np.ndarray:
        draws = np.concatenate([rng.uniform(-1.0, 1.0, (self.f_n, 2)) for rng in self.rngs])
        return np.where(live[:, None], draws, 0.0)


class _Model:
    def __init__(self, loaded, config: EnvConfig, core, shield: bool) -> None:
        layout = core.layout
        self.loaded = loaded
        self.law = _Law(config, layout, core.num_worlds * core.n_followers) if loaded.residual_scale else None
        self.shield = _shield(config, layout, shield)
        self.f_n = core.n_followers
        expected = loaded.model.observation_space.shape
        if expected != (layout.size,):
            raise ValueError(f"{loaded.path}: the model expects observations of shape {expected}, the env gives "
                             f"({layout.size},) (observation config or task differ)")

    def act(self, obs: np.ndarray, live: np.ndarray) -> np.ndarray:
        from platoon_env.envs.actions import combine_residual

        out = np.zeros((obs.shape[0], 2))
        rows = np.flatnonzero(live)
        base = self.law.act(obs, live) if self.law is not None else None
        if rows.size == 0:
            return out
        x = obs[rows]
        if self.loaded.normalizer is not None:
            x = self.loaded.normalizer.normalize_obs(x)
        a, _ = self.loaded.model.predict(x.astype(np.float32), deterministic=True)
        a = np.asarray(a, dtype=np.float64)
        if base is not None:
            a = combine_residual(base[rows], a, float(self.loaded.residual_scale))
        a = np.clip(a, -1.0, 1.0)
        if self.shield is not None:  # residual mode: the paper's action is the shield's fallback
            a = self.shield.apply_batch(obs[rows], a, rows % self.f_n, None if base is None else base[rows])
        out[rows] = a
        return out


class _PerWorld:
    """A dict-interface policy (``reset()``, ``act(obs_dict)``), one instance per world."""

    def __init__(self, make, n_worlds: int, agents: Sequence[str], shield) -> None:
        self.policies = [make() for _ in range(n_worlds)]
        for p in self.policies:
            p.reset()
        self.agents = list(agents)
        self.shield = shield

    def act(self, obs: np.ndarray, live: np.ndarray) -> np.ndarray:
        f_n = len(self.agents)
        out = np.zeros((obs.shape[0], 2))
        for e, policy in enumerate(self.policies):
            rows = [e * f_n + f for f in range(f_n) if live[e * f_n + f]]
            if not rows:
                continue
            acts = policy.act({self.agents[j % f_n]: obs[j] for j in rows})
            for j in rows:
                a = np.clip(np.asarray(acts[self.agents[j % f_n]], dtype=np.float64).reshape(2), -1.0, 1.0)
                out[j] = self.shield.apply(obs[j], a, j % f_n) if self.shield is not None else a
        return out


def policy_env(spec: PolicySpec, config: EnvConfig) -> EnvConfig:
    """The env a policy is scored on: ``config``, with a model's own observation layout (the layout
    is part of the policy, not of the condition)."""
    if spec.kind != "model":
        return config
    from training.config import env_config_from_dict, load_run_config

    found = load_run_config(Path(spec.path))
    if found is None or "env_config" not in found[1]:
        return config
    trained = env_config_from_dict(found[1]["env_config"], f"{found[0]} env_config", strict=False)
    return replace(config, observation=trained.observation)


def build_policy(spec: PolicySpec, config: EnvConfig, core, seeds: Sequence[int]) -> BatchPolicy:
    """The :class:`BatchPolicy` of ``spec`` for the worlds of ``core`` (a BatchSim of ``config``)."""
    if spec.kind == "paper":
        return _Law(config, core.layout, core.num_worlds * core.n_followers)
    if spec.kind == "pure_pursuit":
        from baselines import PurePursuitController

        return _Stateless(PurePursuitController.for_config(config, layout=core.layout).act_batch)
    if spec.kind == "random":
        return _Random(seeds, core.n_followers)
    if spec.kind == "zero":
        return _Stateless(lambda obs: np.zeros((obs.shape[0], 2)))
    if spec.kind == "model":
        from training.policy import load_model

        return _Model(load_model(spec.path), config, core, spec.safety_shield)
    if spec.kind == "import":
        return _imported(spec, config, core)
    raise ValueError(f"unknown policy kind {spec.kind!r}")


def _imported(spec: PolicySpec, config: EnvConfig, core) -> BatchPolicy:
    from platoon_env.envs.agents import agent_names
    from training.policy import import_policy

    obj = import_policy(spec.source)

    def make() -> Any:
        return obj.for_config(config) if hasattr(obj, "for_config") else obj(config)

    probe = make()
    shield = _shield(config, core.layout, spec.safety_shield)
    if hasattr(probe, "act_batch"):
        if hasattr(probe, "reset"):
            probe.reset()
        return _Stateless(probe.act_batch, shield, core.n_followers)
    if not (hasattr(probe, "reset") and hasattr(probe, "act")):
        raise ValueError(f"policy {spec.source!r}: the object it makes has neither act_batch(obs) nor "
                         "reset() and act(obs_dict)")
    return _PerWorld(make, core.num_worlds, agent_names(core.n_followers), shield)


@dataclass
class EpisodeArrays:
    """What one batch of episodes recorded: ``fields[name]`` of :data:`RECORDED`, shape ``(T, E, F)``,
    valid where ``stepped`` (T, E, F); the leader's true speed ``leader_speed_mps`` (T, E); each
    follower's return ``returns`` (E, F); each world's set-point change times; the step length."""

    seeds: list[int]
    agents: list[str]
    fields: dict[str, np.ndarray]
    stepped: np.ndarray
    leader_speed_mps: np.ndarray
    returns: np.ndarray
    change_times_s: list[tuple[float, ...]]
    control_period_s: float


def run_episodes(spec: PolicySpec, config: EnvConfig, seeds: Sequence[int]) -> EpisodeArrays:
    """One episode per seed of ``config`` played by the policy ``spec`` (see the module docstring)."""
    from platoon_env.core import BatchSim
    from platoon_env.envs.agents import agent_names
    from platoon_env.task.record import INDEX

    seeds = [int(s) for s in seeds]
    core = BatchSim(config, len(seeds), leader_scans=False)
    core.reset(seeds=seeds)
    policy = build_policy(spec, config, core, seeds)
    e_n, f_n = core.num_worlds, core.n_followers
    cols = [INDEX[name] for name in RECORDED]
    obs = core.out.obs.copy()
    rows, stepped, leader, returns = [], [], [], np.zeros((e_n, f_n))
    while core.live.any():
        live = core.live.reshape(-1)
        actions = policy.act(obs.reshape(e_n * f_n, -1), live).reshape(e_n, f_n, 2)
        out = core.step(np.clip(actions, -1.0, 1.0))
        obs = np.where(out.stepped[..., None], out.obs, obs)
        rows.append(out.record[:, :, cols].copy())
        stepped.append(out.stepped.copy())
        leader.append(core.velocities[:, 0, 0].copy())
        returns += np.where(out.stepped, out.reward, 0.0)
    table = np.array(rows) if rows else np.zeros((0, e_n, f_n, len(cols)))
    return EpisodeArrays(seeds=seeds, agents=agent_names(f_n),
                         fields={name: table[..., k] for k, name in enumerate(RECORDED)},
                         stepped=np.array(stepped).reshape(-1, e_n, f_n), leader_speed_mps=np.array(leader),
                         returns=returns, control_period_s=float(config.control_period_s),
                         change_times_s=[tuple(core.scenarios[e].schedule.change_times_s) for e in range(e_n)])
