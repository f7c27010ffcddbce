"""The training VecEnv: :func:`platoon_env.vector_env` with the training seed discipline.

The vector env itself is :class:`platoon_env.envs.sb3.PlatoonVecEnv` (``E`` worlds of the batched
simulator, one entry per follower per world, one shared policy, auto-reset per world, residual
mode, the safety shield). This module decides which episodes the worlds play and, for a training
mix, joins the worlds of several envs into one VecEnv:

- **training** (``seed``): world ``e`` draws each episode's seed in :data:`training.seeds.TRAIN_SEEDS`
  from its own generator (``SeedSequence(seed).spawn(E)[e]``), so training never sees a validation
  or test map and a run is reproducible from its seed;
- **evaluation** (``episode_seeds``): a fixed list, world ``e`` playing
  ``episode_seeds[(k * E + e) % len]`` as its ``k``-th episode; every ``reset()`` starts the list
  over, so every evaluation plays the same episodes;
- **a mix** (:class:`training.mix_env.MixedVecEnv`, ``TrainConfig.mix``): the entries of one ``PlatoonVecEnv`` per
  part, in order; world ``e`` of the whole mix (counted over the parts) keeps generator ``e``.

Each reset world's seed is reported as ``reset_infos[j]["episode_seed"]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from platoon_env.config import EnvConfig
from training.seeds import TRAIN_SEEDS

__all__ = ["TrainSeeds", "make_vec_env", "make_train_env"]


class TrainSeeds:
    """Episode seeds in :data:`TRAIN_SEEDS`, one generator per world (a callable ``f(world) -> seed``)."""

    def __init__(self, seed: int | None, n_worlds: int) -> None:
        self._rngs = [np.random.default_rng(ss) for ss in np.random.SeedSequence(seed).spawn(n_worlds)]

    def __call__(self, world: int) -> int:
        return int(self._rngs[world].integers(TRAIN_SEEDS.start, TRAIN_SEEDS.stop))

    def offset(self, first: int) -> _OffsetSeeds:
        """The seeds of worlds ``first, first + 1, ...`` as world ``0, 1, ...`` of a part."""
        return _OffsetSeeds(self, first)


class _OffsetSeeds:
    def __init__(self, seeds: TrainSeeds, first: int) -> None:
        self.seeds, self.first = seeds, first

    def __call__(self, world: int) -> int:
        return self.seeds(self.first + world)


def make_vec_env(config: EnvConfig, n_envs: int = 1, *, seed: int | None = None,
                 episode_seeds: Sequence[int] | None = None, residual_scale: float | None = None,
                 safety_shield: bool = False):
    """``n_envs`` worlds of ``config`` as one SB3 ``VecEnv`` (``n_envs x n_followers`` entries):
    training seeds from ``seed``, or the fixed ``episode_seeds`` (see the module docstring)."""
    import platoon_env

    if isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs < 1:
        raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")
    if episode_seeds is not None and len(episode_seeds) == 0:
        raise ValueError("episode_seeds must not be empty")
    seeds = [int(s) for s in episode_seeds] if episode_seeds is not None else TrainSeeds(seed, n_envs)
    return platoon_env.vector_env(n_envs, config=config, residual_scale=residual_scale, episode_seeds=seeds,
                                  safety_shield=safety_shield)


def make_train_env(cfg, seeds: TrainSeeds):
    """The training VecEnv of a :class:`training.config.TrainConfig`: ``cfg.n_envs`` worlds of
    ``cfg.env``, or the worlds of its mix (:class:`~training.mix_env.MixedVecEnv`), with the shield if
    ``cfg.safety_shield``."""
    import platoon_env
    from training.mix_env import MixedVecEnv

    kw = {"residual_scale": cfg.residual_scale, "safety_shield": cfg.safety_shield}
    if not cfg.mix:
        return platoon_env.vector_env(cfg.n_envs, config=cfg.env, episode_seeds=seeds, **kw)
    parts, first = [], 0
    for entry in cfg.mix:
        parts.append(platoon_env.vector_env(entry.worlds, config=entry.env, episode_seeds=seeds.offset(first), **kw))
        first += entry.worlds
    return MixedVecEnv(parts, [entry.name for entry in cfg.mix])
