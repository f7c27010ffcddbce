"""Gymnasium registration of the single-agent view: the one table of ids and entry points.

``import platoon_env.envs`` registers :data:`FOLLOWER_ENV_ID`; ``import platoon_env`` calls the same
:func:`register_envs` when Gymnasium is already imported (for free). Without any import, Gymnasium's ``module:id``
form imports the module itself::

    gymnasium.make("platoon_env.envs:platoon_env/PlatoonFollower-v2", scenario="random")

The id also has a vector entry point, the batched :class:`~platoon_env.envs.vector.PlatoonFollowerVectorEnv`::

    gymnasium.make_vec(FOLLOWER_ENV_ID, num_envs=64, vectorization_mode="vector_entry_point")
"""

from __future__ import annotations

__all__ = ["FOLLOWER_ENV_ID", "FOLLOWER_ENTRY_POINT", "FOLLOWER_VECTOR_ENTRY_POINT", "register_envs"]

#: Gymnasium id of :class:`platoon_env.envs.single.PlatoonFollowerEnv`
FOLLOWER_ENV_ID = "platoon_env/PlatoonFollower-v2"
FOLLOWER_ENTRY_POINT = "platoon_env.envs.single:PlatoonFollowerEnv"
FOLLOWER_VECTOR_ENTRY_POINT = "platoon_env.envs.vector:PlatoonFollowerVectorEnv"


def register_envs() -> None:
    """Register the Gymnasium ids (idempotent; the entry point is a string, so nothing is built)."""
    import gymnasium

    if FOLLOWER_ENV_ID not in gymnasium.registry:
        # no max_episode_steps: the env truncates itself (max_cycles or the end of the scenario)
        gymnasium.register(id=FOLLOWER_ENV_ID, entry_point=FOLLOWER_ENTRY_POINT,
                           vector_entry_point=FOLLOWER_VECTOR_ENTRY_POINT)
