"""Gymnasium single-agent view of the platoon: one learning follower, the others scripted.

Made for plain ``gymnasium.make`` users::

    import gymnasium as gym
    import platoon_env.envs  # registers the id (or: gym.make("platoon_env.envs:platoon_env/PlatoonFollower-v2"))

    env = gym.make("platoon_env/PlatoonFollower-v2", scenario="random", agent="follower_1")
    obs, info = env.reset(seed=0)
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from platoon_env.config import EnvConfig
from platoon_env.control.controller import PaperControlLaw
from platoon_env.envs.actions import check_residual_scale, combine_residual, validated_action
from platoon_env.envs.parallel import PlatoonParallelEnv

__all__ = ["PlatoonFollowerEnv"]


class PlatoonFollowerEnv(gymnasium.Env):
    """One follower of :class:`~platoon_env.envs.parallel.PlatoonParallelEnv` as a Gymnasium env.

    The learning follower is ``agent`` (default ``"follower_1"``); every other follower is driven by
    the paper's controller (:class:`platoon_env.control.PaperControlLaw`, the law behind
    :class:`baselines.PaperController`) on its own observation. Observation and action spaces,
    reward, infos and timing are those of the multi-agent env (see its docstring for the table).

    **Episode end**: *terminated* when the learning follower collides; *truncated* at ``max_cycles``
    or at the end of the scenario. A scripted follower that collides simply drops out.

    **Residual mode** (``residual_scale > 0``): the learner's action is added to the paper
    controller's action for the same follower, ``a = clip(a_baseline + residual_scale * a_policy)``,
    so a zero action reproduces the baseline.

    Args:
        agent: the learning follower's name (``"follower_1"`` ... ``"follower_n"``).
        residual_scale: ``None`` or 0 for direct control; > 0 for the residual mode above.
        render_mode: ``None``, ``"rgb_array"`` or ``"human"`` (passed to the multi-agent env).
        config: an :class:`~platoon_env.config.EnvConfig`, or its fields as keywords.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": PlatoonParallelEnv.metadata["render_fps"]}

    def __init__(self, agent: str = "follower_1", residual_scale: float | None = None,
                 render_mode: str | None = None, config: EnvConfig | None = None, **kwargs: Any) -> None:
        self.parallel_env = PlatoonParallelEnv(config=config, render_mode=render_mode, **kwargs)
        if agent not in self.parallel_env.possible_agents:
            raise ValueError(f"agent must be one of {self.parallel_env.possible_agents}, got {agent!r}")
        self.metadata = {**type(self).metadata, "render_fps": self.parallel_env.metadata["render_fps"]}
        self.agent = agent
        self.residual_scale = check_residual_scale(residual_scale)
        self.render_mode = render_mode
        self.observation_space = self.parallel_env.observation_space(agent)
        self.action_space = self.parallel_env.action_space(agent)
        agents = self.parallel_env.possible_agents
        self.controller = PaperControlLaw.for_config(self.parallel_env.config, self.parallel_env.layout.index,
                                                     n_slots=len(agents))
        self._slot = {a: k for k, a in enumerate(agents)}
        self._obs: dict[str, np.ndarray] = {}

    @property
    def np_random(self) -> np.random.Generator:
        """The generator that drives the simulation: the wrapped parallel env's (seeded by
        :meth:`reset`)."""
        return self.parallel_env.np_random

    @property
    def config(self) -> EnvConfig:
        return self.parallel_env.config

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._obs, infos = self.parallel_env.reset(seed=seed, options=options)
        self.controller.reset()
        return self._obs[self.agent], infos[self.agent]

    def step(self, action: np.ndarray):
        if self.agent not in self.parallel_env.agents:
            raise RuntimeError("step() called before reset() or after the episode ended; call reset()")
        own = validated_action(self.agent, action).astype(np.float32)  # before any state changes
        live = [a for a in self.parallel_env.agents if a in self._obs]
        scripted = [a for a in live if a != self.agent or self.residual_scale > 0]
        actions = {}
        if scripted:
            base = self.controller.act_slots(np.stack([self._obs[a] for a in scripted]),
                                             np.array([self._slot[a] for a in scripted]))
            actions = {a: base[i] for i, a in enumerate(scripted)}
        if self.residual_scale > 0:
            own = combine_residual(actions[self.agent], own, self.residual_scale)
        actions[self.agent] = own
        obs, rewards, terms, truncs, infos = self.parallel_env.step(actions)
        self._obs = obs
        a = self.agent
        return obs[a], float(rewards[a]), bool(terms[a]), bool(truncs[a]), infos[a]

    def render(self):
        return self.parallel_env.render()

    def close(self) -> None:
        self.parallel_env.close()
