"""Wrappers: the speed governor as an action shield for any policy.

The paper's controller never asks for more speed than lets it stop before the end of its known
track and short of what its own laser sees (:mod:`platoon_env.control.safety`). A learned policy
can be given the same guarantee by wrapping its env: the shield lowers the speed part of each
action to the governor's limit computed from the agent's latest observation (so it uses only what
the agent knows) and leaves the yaw-rate part alone.

- :class:`SafetyShield` — PettingZoo parallel env;
- :class:`SafetyShieldWrapper` — Gymnasium env (the single-agent view);
- the vector envs take ``safety_shield=True`` (``platoon_env.vector_env``).

The observation must carry the governor's inputs (``ObservationConfig.safety``, on by default).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from pettingzoo.utils.wrappers import BaseParallelWrapper

from platoon_env.config import EnvConfig
from platoon_env.control.safety import governed_speed
from platoon_env.envs.agents import follower_index
from platoon_env.task.observation import ObservationLayout

__all__ = ["ActionShield", "SafetyShield", "SafetyShieldWrapper"]


class ActionShield:
    """The governor's cap on normalised actions, from observations of one env configuration.

    Direct control: the speed part of an action is capped at the governor's limit, the yaw rate
    left alone. Residual control (a ``fallback`` given: the paper controller's own, governed
    action the residual was added to): the shield is a simplex switch — whenever the governor
    would have to cap the speed, or the follower is farther than
    ``SafetySpec.shield_max_lateral_m`` from its target path, the residual is dropped and the
    paper's action drives, steering included (a learned residual that has steered the follower
    off its path cannot steer it back past another robot)."""

    def __init__(self, config: EnvConfig, layout: ObservationLayout) -> None:
        idx = layout.index
        if "path_remaining" not in idx:
            raise ValueError("the safety shield needs the governor's inputs in the observation: "
                             "ObservationConfig(safety=True)")
        self._i_rem, self._i_clear = idx["path_remaining"], idx["forward_clearance"]
        self._i_lat = idx.get("lateral_error")
        s = config.safety
        self._params = (s.brake_decel_mps2, s.standoff_m, s.ttc_s, s.track_end_margin_m)
        self._max_lateral = s.shield_max_lateral_m
        followers = config.robots[1:] if config.robots else (config.robot,)
        self._max_speed = np.array([r.max_speed_mps for r in followers])  # per follower (cycled)

    def limit(self, obs: np.ndarray, follower: int = 0) -> float:
        """The highest normalised forward speed ``a[0]`` the governor allows for this observation of
        follower ``follower`` (0-based; its robot's speed limit normalises)."""
        v = governed_speed(float(obs[self._i_rem]), float(obs[self._i_clear]), *self._params)
        return min(v / self._max_speed[follower % self._max_speed.size], 1.0)

    def _row(self, obs: np.ndarray, a: np.ndarray, follower: int, fallback) -> np.ndarray:
        """One shielded action (``a`` is changed in place unless ``fallback`` is returned)."""
        lim = self.limit(obs, follower)
        if fallback is not None and (a[0] > lim or (self._i_lat is not None
                                                    and abs(float(obs[self._i_lat])) > self._max_lateral)):
            return fallback  # residual control handed back to the paper's controller (see the class)
        a[0] = min(a[0], lim)
        return a

    def apply(self, obs: np.ndarray, action, follower: int = 0, fallback=None) -> np.ndarray:
        """``action`` with its speed part capped, or ``fallback`` where the shield hands back
        (float32 copy)."""
        a = np.array(action, dtype=np.float32).reshape(-1)
        if a.shape == (2,) and np.all(np.isfinite(a)):
            fb = None if fallback is None else np.array(fallback, dtype=np.float32).reshape(-1)
            a = self._row(obs, a, follower, fb)
        return a

    def apply_batch(self, obs: np.ndarray, actions: np.ndarray, followers: np.ndarray | None = None,
                    fallback: np.ndarray | None = None) -> np.ndarray:
        """Actions ``(N, 2)`` for observations ``(N, D)`` of ``followers (N,)`` (0-based; default
        all 0): :meth:`apply` row by row (``fallback (N, 2)`` for residual control)."""
        out = np.array(actions, dtype=np.float64, copy=True)
        for i in range(out.shape[0]):
            f = 0 if followers is None else int(followers[i])
            out[i] = self._row(obs[i], out[i], f, None if fallback is None else fallback[i])
        return out


class SafetyShield(BaseParallelWrapper):
    """A PettingZoo parallel env whose agents' actions pass the speed governor first."""

    def __init__(self, env) -> None:
        super().__init__(env)
        base = env.unwrapped
        self.shield = ActionShield(base.config, base.layout)
        self._obs: dict[str, np.ndarray] = {}

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self._obs = dict(obs)
        return obs, infos

    def step(self, actions: dict[str, Any]):
        shielded = {a: (self.shield.apply(self._obs[a], act, follower_index(a) or 0) if a in self._obs else act)
                    for a, act in actions.items()}
        obs, rew, term, trunc, infos = self.env.step(shielded)
        self._obs.update(obs)
        return obs, rew, term, trunc, infos


class SafetyShieldWrapper(gymnasium.ActionWrapper):
    """A Gymnasium env (the single-agent view) whose action passes the speed governor first."""

    def __init__(self, env: gymnasium.Env) -> None:
        super().__init__(env)
        base = env.unwrapped
        cfg = base.config
        layout = base.parallel_env.layout if hasattr(base, "parallel_env") else base.layout
        self.shield = ActionShield(cfg, layout)
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def step(self, action):
        obs, rew, term, trunc, info = self.env.step(self.action(action))
        self._obs = obs
        return obs, rew, term, trunc, info

    def action(self, action):
        agent = getattr(self.env.unwrapped, "agent", None)
        return action if self._obs is None else self.shield.apply(self._obs, action, follower_index(agent) or 0)
