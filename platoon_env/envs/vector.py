"""Vector envs over the batched simulator: many worlds stepped in one call, each resetting on its own.

:class:`FollowerBatch` holds a :class:`~platoon_env.core.BatchSim` of ``E`` worlds and does what
every vector interface needs on top of it: validated batched actions (a bad action names its world
and agent), the residual mode on the paper's control law, the followers that do not learn driven
by that law, episode seeds, and the auto-reset of each world whose episode ended, keeping its final
observation and info. Two interfaces use it:

- :class:`PlatoonFollowerVectorEnv` — a Gymnasium ``VectorEnv`` of the single-agent view (one
  learning follower per world, the others scripted):
  ``gymnasium.make_vec("platoon_env/PlatoonFollower-v2", num_envs=E, vectorization_mode="vector_entry_point")``;
- :class:`platoon_env.envs.sb3.PlatoonVecEnv` — a stable-baselines3 ``VecEnv`` with one entry per
  follower per world (one shared policy): ``platoon_env.vector_env(num_envs=E, ...)``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from platoon_env.config import EnvConfig
from platoon_env.control.controller import PaperControlLaw
from platoon_env.core import BatchSim
from platoon_env.envs.actions import check_residual_scale, combine_residual, validated_batch
from platoon_env.envs.agents import agent_names, follower_index
from platoon_env.envs.info import InfoConverter
from platoon_env.envs.spaces import action_space, observation_space

__all__ = ["FollowerBatch", "PlatoonFollowerVectorEnv", "EpisodeSeeds"]

#: how each world's episodes are seeded: None (seeded by ``reset(seed=...)``, then each world's
#: generator continues), a sequence (world ``e``'s ``k``-th episode plays ``seeds[(k * E + e) % len]``,
#: restarted by every ``reset``) or a callable ``f(world) -> seed`` called at every episode start
EpisodeSeeds = Sequence[int] | Callable[[int], int] | None


class FollowerBatch:
    """``E`` worlds of one configuration with per-world episodes (see the module docstring).

    Args:
        config: the worlds' configuration.
        num_worlds: ``E``.
        learner: index of the one learning follower per world, or None: every follower learns.
        residual_scale: None or 0 (direct control) or the residual scale ``s > 0``: a learner's
            action ``a`` becomes ``clip(a_law + s * a, -1, 1)``.
        episode_seeds: see :data:`EpisodeSeeds`.
        leader_scans: cast the leader's scan in ground-truth/odometry mode too (off: nothing uses it).
        safety_shield: cap the learners' speed by the governor (:mod:`platoon_env.envs.wrappers`).
    """

    def __init__(self, config: EnvConfig, num_worlds: int, *, learner: int | None = None,
                 residual_scale: float | None = None, episode_seeds: EpisodeSeeds = None,
                 leader_scans: bool = False, safety_shield: bool = False) -> None:
        scale = check_residual_scale(residual_scale)
        if isinstance(episode_seeds, Sequence) and len(episode_seeds) == 0:
            raise ValueError("episode_seeds must not be empty")
        self.core = core = BatchSim(config, num_worlds, leader_scans=leader_scans)
        self.config = config
        self.num_worlds, self.n_followers = core.num_worlds, core.n_followers
        self.agents = agent_names(self.n_followers)
        if learner is not None and not 0 <= learner < self.n_followers:
            raise ValueError(f"learner must be a follower index in [0, {self.n_followers - 1}], got {learner!r}")
        self.learner = learner
        self.learns = np.zeros(self.n_followers, dtype=bool)
        if learner is None:
            self.learns[:] = True
        else:
            self.learns[learner] = True
        self.residual_scale = scale
        self.info = InfoConverter.for_core(core)
        self.law = PaperControlLaw.for_config(config, core.layout.index, n_slots=self.num_worlds * self.n_followers)
        self.episode_seeds = episode_seeds
        self.obs = np.zeros(core.out.obs.shape, dtype=np.float32)
        self.episodes = np.zeros(self.num_worlds, dtype=np.int64)
        self.episode_seed: list[int | None] = [None] * self.num_worlds  # seed of each world's current episode
        self._actions = np.zeros((self.num_worlds, self.n_followers, 2))
        self._slots = np.arange(self.num_worlds * self.n_followers).reshape(self.num_worlds, self.n_followers)
        self.final_obs = np.zeros_like(self.obs)
        self.final_record = np.zeros_like(core.out.record)
        self.final_terms = np.zeros_like(core.out.terms)
        self.final_ended_by = np.zeros_like(core.out.ended_by)
        self.final_mask = np.zeros((self.num_worlds, self.n_followers), dtype=bool)
        self.shield = None
        if safety_shield:
            from platoon_env.envs.wrappers import ActionShield

            self.shield = ActionShield(config, core.layout)

    # ------------------------------------------------------------------ seeds and resets
    def _episode_seed(self, e: int, explicit: int | None) -> int | None:
        es = self.episode_seeds
        if explicit is not None or es is None:
            return explicit
        if callable(es):
            return int(es(e))
        return int(es[(int(self.episodes[e]) * self.num_worlds + e) % len(es)])

    def reset(self, seeds: Sequence[int | None] | None = None) -> None:
        """Start every world anew (``seeds[e]`` or the episode-seed rule); a sequence of episode
        seeds starts over."""
        self.episodes[:] = 0
        self.reset_worlds(np.arange(self.num_worlds), seeds)

    def reset_worlds(self, worlds: np.ndarray, seeds: Sequence[int | None] | None = None) -> None:
        worlds = np.asarray(worlds, dtype=np.int64)
        if seeds is None:
            seeds = [None] * worlds.size
        s = [self._episode_seed(int(e), sd) for e, sd in zip(worlds, seeds)]
        for e, sd in zip(worlds, s):
            self.episode_seed[int(e)] = sd
        self.core.reset(worlds, s)
        self.episodes[worlds] += 1
        self.obs[worlds] = self.core.out.obs[worlds]
        self.law.reset(np.isin(np.arange(self.law.n_slots) // self.n_followers, worlds))

    # ------------------------------------------------------------------ step
    def validate(self, actions, shape: tuple[int, ...]) -> np.ndarray:
        """``actions`` as float64 of ``shape`` (learners only), finite, clipped to [-1, 1]; errors
        name the world and the agent (:func:`platoon_env.envs.actions.validated_batch`)."""
        return validated_batch(actions, shape, [self.agents[j] for j in np.flatnonzero(self.learns)])

    def step(self, learner_actions: np.ndarray) -> None:
        """One step of every world with a live follower: ``learner_actions (E, L, 2)`` for the
        ``L`` learning followers (validated already); the others act by the paper's law, and the
        learners too in residual mode. Worlds whose episode ends are reset; their last observation
        and info are in :attr:`final_obs` / :attr:`final_info` where :attr:`final_mask`."""
        core = self.core
        acts = self._actions
        scripted = core.live & (~self.learns[None, :] | (self.residual_scale > 0))
        if scripted.any():
            slots = np.where(scripted, self._slots, -1).reshape(-1)
            base = self.law.act_slots(self.obs.reshape(-1, self.obs.shape[2]), slots).reshape(acts.shape)
            acts[scripted] = base[scripted]
        learn = self.learns
        residual = self.residual_scale > 0
        paper = acts.copy() if residual and self.shield is not None else None  # the shield's fallback
        if residual:
            acts[:, learn] = combine_residual(acts[:, learn], learner_actions, self.residual_scale)
        else:
            acts[:, learn] = learner_actions
        np.clip(acts, -1.0, 1.0, out=acts)
        if self.shield is not None:
            live_learners = core.live & learn[None, :]
            flat = acts.reshape(-1, 2)
            sel = np.flatnonzero(live_learners.reshape(-1))
            flat[sel] = self.shield.apply_batch(self.obs.reshape(-1, self.obs.shape[2])[sel], flat[sel],
                                                sel % self.n_followers,
                                                None if paper is None else paper.reshape(-1, 2)[sel])
        out = core.step(acts)
        stepped = out.stepped
        self.obs[stepped] = out.obs[stepped]

    def ended_worlds(self, ended: np.ndarray) -> None:
        """Keep the final observation and info of the worlds ``ended`` and reset them."""
        out = self.core.out
        self.final_mask[:] = False
        idx = np.flatnonzero(ended)
        if idx.size == 0:
            return
        self.final_obs[idx] = self.obs[idx]
        self.final_record[idx] = out.record[idx]
        self.final_terms[idx] = out.terms[idx]
        self.final_ended_by[idx] = out.ended_by[idx]
        self.final_mask[idx] = out.stepped[idx]
        self.reset_worlds(idx)


class PlatoonFollowerVectorEnv(VectorEnv):
    """``num_envs`` worlds of the single-agent view (:class:`~platoon_env.envs.single.PlatoonFollowerEnv`)
    as one Gymnasium ``VectorEnv``: in each world ``agent`` learns and the other followers are
    driven by the paper's controller.

    Observations ``(num_envs, D)`` float32, rewards ``(num_envs,)``, flags ``(num_envs,)``; infos are
    dicts of arrays (Gymnasium's ``{key, _key}`` convention) with the keys of the single env.
    **Auto-reset** (``metadata["autoreset_mode"] = SAME_STEP``): a world whose learner is terminated
    (it collided) or truncated is reset inside the same ``step``; the returned observation is the
    new episode's first, the last one is in ``infos["final_obs"]`` and its info in
    ``infos["final_info"]``. Seeding: ``reset(seed=s)`` seeds world ``i`` with ``s + i`` (or a list
    of seeds); later episodes continue each world's generator.

    Args:
        num_envs: worlds.
        agent: the learning follower (``"follower_1"`` ...).
        residual_scale: None (direct control) or the residual scale (see the single env).
        episode_seeds: per-world episode seeds (see :data:`EpisodeSeeds`).
        safety_shield: cap the learner's speed by the governor (:mod:`platoon_env.envs.wrappers`).
        config: an :class:`~platoon_env.config.EnvConfig`, or its fields as keywords.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, agent: str = "follower_1", residual_scale: float | None = None,
                 episode_seeds: EpisodeSeeds = None, safety_shield: bool = False, config: EnvConfig | None = None,
                 **kwargs: Any) -> None:
        if config is not None and kwargs:
            raise TypeError(f"pass either config=EnvConfig(...) or keyword fields, not both (got {sorted(kwargs)})")
        cfg = config if config is not None else EnvConfig(**kwargs)
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        self.config = cfg
        self.num_envs = int(num_envs)
        k = follower_index(agent)
        try:
            if k is None:
                raise ValueError
            batch = FollowerBatch(cfg, self.num_envs, learner=k, residual_scale=residual_scale,
                                  episode_seeds=episode_seeds, safety_shield=safety_shield)
        except ValueError as exc:
            if k is not None and "learner" not in str(exc):
                raise
            n = BatchSim(cfg, 1).n_followers
            raise ValueError(f"agent must be one of {agent_names(n)}, got {agent!r}") from None
        self.batch = batch
        self.agent = agent
        self._k = k
        layout = batch.core.layout
        self.single_observation_space = observation_space(layout)
        self.single_action_space = action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._started = False

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None):
        if seed is None:
            seeds = None
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed must be an int or one seed per env ({self.num_envs}), got {len(seeds)}")
        if seed is not None:
            self._np_random, self._np_random_seed = gymnasium.utils.seeding.np_random(seeds[0])
        self.batch.reset(seeds)
        self._started = True
        k = self._k
        out = self.batch.core.out
        return self.batch.obs[:, k].copy(), self.batch.info.arrays(out.record[:, k], out.terms[:, k],
                                                                   out.ended_by[:, k], np.ones(self.num_envs, bool))

    def step(self, actions):
        if not self._started:
            raise RuntimeError("step() called before reset(); call reset()")
        b, k = self.batch, self._k
        a = b.validate(actions, (self.num_envs, 2))
        b.step(a[:, None, :])
        out = b.core.out
        reward = out.reward[:, k].copy()
        term = out.terminated[:, k].copy()
        trunc = out.truncated[:, k].copy()
        ended = term | trunc
        b.ended_worlds(ended)  # the ended worlds' rows are their new episodes' first ones now
        everyone = np.ones(self.num_envs, bool)
        infos = b.info.arrays(out.record[:, k], out.terms[:, k], out.ended_by[:, k], everyone)
        if ended.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            for e in np.flatnonzero(ended):
                final_obs[e] = b.final_obs[e, k].copy()
            infos["final_obs"] = final_obs
            infos["_final_obs"] = ended.copy()
            infos["final_info"] = b.info.arrays(b.final_record[:, k], b.final_terms[:, k], b.final_ended_by[:, k],
                                                ended)
            infos["_final_info"] = ended.copy()
        return b.obs[:, k].copy(), reward, term, trunc, infos

    def close_extras(self, **kwargs: Any) -> None:
        pass
