"""platoon_env: leader-follower platooning of differential-drive robots with laser-based SLAM.

Quick start::

    import platoon_env
    env = platoon_env.parallel_env(scenario="paper", localization="ground_truth")
    obs, infos = env.reset(seed=0)

See :class:`platoon_env.envs.parallel.PlatoonParallelEnv` for the full manual.

The API layer (``parallel_env``, ``env``, ``PlatoonParallelEnv``) is imported lazily, so the
physics and SLAM layers (``platoon_env.sim``, ``platoon_env.slam``, ``platoon_env.maps``) can be
used without importing Gymnasium or PettingZoo.
"""

from __future__ import annotations

import sys as _sys
from typing import Any

__version__ = "0.1.0"
__all__ = ["EnvConfig", "PlatoonParallelEnv", "PlatoonFollowerEnv", "parallel_env", "env", "vector_env", "__version__"]


if "gymnasium" in _sys.modules:  # free then (importing Gymnasium here would cost every ``import platoon_env.sim``)
    import platoon_env.envs  # noqa: F401  (registers the Gymnasium ids: platoon_env.envs.registration)


def vector_env(num_envs: int = 1, **kwargs: Any):
    """The stable-baselines3 ``VecEnv`` of ``num_envs`` worlds, one entry per follower per world
    (:class:`platoon_env.envs.sb3.PlatoonVecEnv`; needs ``stable-baselines3``). Keywords: the fields
    of ``EnvConfig`` (or ``config=EnvConfig(...)``), ``residual_scale``, ``episode_seeds``."""
    try:
        from platoon_env.envs.sb3 import PlatoonVecEnv
    except ImportError as exc:  # pragma: no cover - the train extra is missing
        raise ImportError(f"platoon_env.vector_env needs stable-baselines3 (pip install -e '.[train]'): {exc}") from exc
    return PlatoonVecEnv(num_envs, **kwargs)


def __getattr__(name: str) -> Any:
    if name in ("parallel_env", "env", "PlatoonParallelEnv", "PlatoonFollowerEnv"):
        from platoon_env import envs

        return getattr(envs, name)
    if name == "EnvConfig":
        from platoon_env.config import EnvConfig

        return EnvConfig
    raise AttributeError(f"module 'platoon_env' has no attribute {name!r}")
