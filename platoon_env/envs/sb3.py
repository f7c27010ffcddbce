"""The batched simulator as a stable-baselines3 ``VecEnv``: one entry per follower per world.

``platoon_env.vector_env(num_envs=E, **config)`` builds it (it needs ``stable-baselines3``, the
``train`` extra). Entry ``j = e * F + f`` is follower ``f`` of world ``e``, so a single SB3 policy
acts for every follower (parameter sharing) and learns from all their steps.

**Episode end and auto-reset** (SB3 semantics): when a follower of a world is terminated (it
collided) the world's episode is over: its other followers are truncated on the same step (SB3
bootstraps their value); when every follower is truncated (``max_cycles`` or the end of the
scenario) likewise. Every entry of a finished world then reports ``done`` with its
``terminal_observation`` and ``TimeLimit.truncated`` in its info, and the observation returned is
the first of the world's next episode. A world never waits for the others.

**Seeds**: ``seed(s)`` seeds world ``e`` with ``s + e`` at the next ``reset()``; later episodes
continue each world's generator, or follow ``episode_seeds`` (see
:data:`platoon_env.envs.vector.EpisodeSeeds`).

**Residual mode** (``residual_scale > 0``): an entry's action is a correction to the paper's
controller, ``clip(a_law + residual_scale * a, -1, 1)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from platoon_env.config import EnvConfig
from platoon_env.core import make_generator
from platoon_env.envs.spaces import action_space, observation_space
from platoon_env.envs.vector import EpisodeSeeds, FollowerBatch

__all__ = ["PlatoonVecEnv"]

class PlatoonVecEnv(VecEnv):
    """``num_envs`` worlds x their followers as one SB3 ``VecEnv`` (see the module docstring).

    Args:
        num_envs: worlds ``E`` (the VecEnv has ``E * n_followers`` entries).
        config: an :class:`~platoon_env.config.EnvConfig`, or its fields as keywords.
        residual_scale: None (direct control) or the residual scale.
        episode_seeds: per-world episode seeds.
        safety_shield: cap every entry's speed by the governor (:mod:`platoon_env.envs.wrappers`).

    ``slots[j] = (world, agent name)`` says which follower entry ``j`` is; ``batch`` is the
    underlying :class:`~platoon_env.envs.vector.FollowerBatch` (``batch.core`` the simulator).
    """

    def __init__(self, num_envs: int = 1, *, config: EnvConfig | None = None, residual_scale: float | None = None,
                 episode_seeds: EpisodeSeeds = None, safety_shield: bool = False, **kwargs: Any) -> None:
        if config is not None and kwargs:
            raise TypeError(f"pass either config=EnvConfig(...) or keyword fields, not both (got {sorted(kwargs)})")
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        cfg = config if config is not None else EnvConfig(**kwargs)
        self.config = cfg
        self.batch = FollowerBatch(cfg, int(num_envs), learner=None, residual_scale=residual_scale,
                                   episode_seeds=episode_seeds, safety_shield=safety_shield)
        b = self.batch
        self.n_worlds, self.n_followers = b.num_worlds, b.n_followers
        self.slots = [(e, a) for e in range(self.n_worlds) for a in b.agents]
        self.render_mode = None
        self.residual_scale = b.residual_scale
        self._actions: np.ndarray | None = None
        self._world_seeds: list[int | None] = [None] * self.n_worlds
        super().__init__(self.n_worlds * self.n_followers, observation_space(b.core.layout), action_space())

    # ------------------------------------------------------------------ VecEnv API
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """World ``e`` is reset with ``seed + e`` at the next :meth:`reset` (returned per entry).
        ``seed``: None (fresh entropy) or an integer >= 0, as for ``reset(seed=...)``; anything else
        raises ``ValueError`` naming it, here rather than at the next reset."""
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1)[0])
        make_generator(seed)  # the check reset(seed=...) makes: ValueError unless an integer >= 0
        self._world_seeds = [int(seed) + e for e in range(self.n_worlds)]
        return [self._world_seeds[e] for e, _ in self.slots]

    def reset(self) -> np.ndarray:
        seeds, self._world_seeds = self._world_seeds, [None] * self.n_worlds
        self.batch.reset(seeds)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = self._reset_infos(np.arange(self.n_worlds))
        return self.batch.obs.reshape(self.num_envs, -1).copy()

    def _reset_infos(self, worlds: np.ndarray) -> list[dict[str, Any]]:
        """Info of every entry of ``worlds`` right after their reset, with ``episode_seed``."""
        f_n = self.n_followers
        out = self.batch.core.out
        n = worlds.size * f_n
        infos = self.batch.info.dicts(out.record[worlds].reshape(n, -1), out.terms[worlds].reshape(n, -1),
                                      out.ended_by[worlds].reshape(n))
        for i, info in enumerate(infos):
            info["episode_seed"] = self.batch.episode_seed[int(worlds[i // f_n])]
        return infos

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        actions, self._actions = self._actions, None
        b = self.batch
        arr = np.asarray(actions)
        if arr.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2) (one row per follower entry), got "
                             f"{arr.shape}")
        b.step(b.validate(arr.reshape(self.n_worlds, self.n_followers, 2), (self.n_worlds, self.n_followers, 2)))
        out = b.core.out
        term, stepped = out.terminated.copy(), out.stepped.copy()  # the auto-reset below overwrites them
        ended = term.any(axis=1) | ~b.core.live.any(axis=1)
        rewards = out.reward.reshape(-1).astype(np.float32)
        infos = b.info.dicts(out.record.reshape(self.num_envs, -1), out.terms.reshape(self.num_envs, -1),
                             out.ended_by.reshape(self.num_envs))
        dones = np.repeat(ended, self.n_followers)
        final_obs = b.obs.copy()
        b.ended_worlds(ended)
        idx = np.flatnonzero(ended)
        if idx.size:
            for i, info in zip(range(idx.size * self.n_followers), self._reset_infos(idx)):
                e, f = int(idx[i // self.n_followers]), i % self.n_followers
                self.reset_infos[e * self.n_followers + f] = info
        for e in idx:
            for f in range(self.n_followers):
                if not stepped[e, f]:
                    continue
                info = infos[e * self.n_followers + f]
                info["terminal_observation"] = final_obs[e, f]
                info["TimeLimit.truncated"] = not bool(term[e, f])
        obs = b.obs.reshape(self.num_envs, -1).copy()
        return obs, rewards, dones, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Per entry: an attribute of this VecEnv, of its configuration, or of the simulator (a
        per-world array of :class:`~platoon_env.core.BatchSim` gives each entry its world's value)."""
        idx = list(self._get_indices(indices))
        if attr_name in self.__dict__ or hasattr(type(self), attr_name):
            return [getattr(self, attr_name)] * len(idx)
        if hasattr(self.config, attr_name):
            return [getattr(self.config, attr_name)] * len(idx)
        core = self.batch.core
        value = getattr(core, attr_name, None)
        if isinstance(value, np.ndarray) and value.ndim >= 1 and value.shape[0] == self.n_worlds:
            return [value[j // self.n_followers].tolist() for j in idx]
        if value is not None:
            return [value] * len(idx)
        raise AttributeError(f"PlatoonVecEnv has no attribute {attr_name!r}")

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(f"PlatoonVecEnv attributes cannot be set per entry (tried {attr_name!r}): "
                             "build a new vector env with the configuration you want")

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        raise AttributeError(f"PlatoonVecEnv has no per-entry env to call {method_name!r} on")

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
