"""Environments: the PettingZoo parallel env, its AEC form and the Gymnasium single-agent view."""

from __future__ import annotations

from typing import Any

from platoon_env.envs.platoon import PlatoonParallelEnv
from platoon_env.envs.registration import FOLLOWER_ENV_ID, register_envs
from platoon_env.envs.single import PlatoonFollowerEnv
from platoon_env.envs.spaces import ActionScaler, ObservationLayout

__all__ = ["PlatoonParallelEnv", "PlatoonFollowerEnv", "parallel_env", "env", "ActionScaler", "ObservationLayout",
           "FOLLOWER_ENV_ID", "register_envs"]

register_envs()  # gymnasium.make("platoon_env/PlatoonFollower-v1") works after `import platoon_env.envs`


def parallel_env(**kwargs: Any) -> PlatoonParallelEnv:
    """The PettingZoo ``ParallelEnv``. Keywords: ``render_mode`` and the fields of ``EnvConfig``
    (or ``config=EnvConfig(...)``)."""
    return PlatoonParallelEnv(**kwargs)


def env(**kwargs: Any):
    """The AEC form of :func:`parallel_env` (``pettingzoo.utils.parallel_to_aec``, order-enforced)."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(**kwargs))
