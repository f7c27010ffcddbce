"""Environments: thin views of the batched simulator (:mod:`platoon_env.core`).

========================  ============================================================
:mod:`.parallel`          :class:`PlatoonParallelEnv`, the PettingZoo parallel env (and
                          :func:`env`, its AEC form)
:mod:`.single`            :class:`PlatoonFollowerEnv`, the Gymnasium single-agent view
:mod:`.vector`            the Gymnasium vector env and the batch both vector envs share
:mod:`.sb3`               :class:`PlatoonVecEnv`, the stable-baselines3 ``VecEnv``
:mod:`.wrappers`          the safety shield for any policy
:mod:`.registration`      the Gymnasium ids (one table, registered on import)
========================  ============================================================

Importing this package registers the Gymnasium ids and nothing heavier; the env classes load on
first use.
"""

from __future__ import annotations

import importlib
from typing import Any

from platoon_env.envs.registration import FOLLOWER_ENV_ID, register_envs

__all__ = ["PlatoonParallelEnv", "PlatoonFollowerEnv", "parallel_env", "env", "FOLLOWER_ENV_ID", "register_envs"]

register_envs()  # gymnasium.make("platoon_env/PlatoonFollower-v2") works after `import platoon_env.envs`

_LAZY = {"PlatoonParallelEnv": "parallel", "PlatoonFollowerEnv": "single", "parallel_env": "parallel",
         "env": "parallel"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f"platoon_env.envs.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'platoon_env.envs' has no attribute {name!r}")
