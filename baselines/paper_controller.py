"""The paper's controller (§4.2) as a policy: eq. (8) tracking law + eq. (9) feed-forward PI gap law.

It reads only the observation vector every policy gets (target-path errors, curvature, the
leader's broadcast speed, the gap error) and keeps one gap-error integral per agent. The target
path itself (knots, smoothed cubic spline, §4.1) is built by the env from the follower's own
leader-track estimate, so the controller and a learned policy see exactly the same information.
The law itself is :class:`platoon_env.control.PaperControlLaw` (compiled, batched); this class
gives it the PettingZoo interface (dicts keyed by agent).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from platoon_env.config import ControllerGains, EnvConfig, ObservationConfig, RobotSpec, SafetySpec
from platoon_env.control.controller import PaperControlLaw
from platoon_env.envs.agents import follower_index
from platoon_env.task.observation import ObservationLayout

__all__ = ["PaperController"]


class PaperController:
    """Spline + PI platooning controller of Esaka et al., as a policy on observation dicts: one
    :class:`platoon_env.control.controller.PaperControlLaw` slot per agent (the arguments, the
    anti-windup, the yaw-rate saturation and the speed governor are the law's; see its docstring).
    """

    def __init__(self, gains: ControllerGains | None = None, robot: RobotSpec | Sequence[RobotSpec] | None = None,
                 control_period_s: float = 0.1, observation: ObservationConfig | ObservationLayout | None = None,
                 allow_reverse: bool = False, safety: SafetySpec | None = None) -> None:
        self.layout = observation if isinstance(observation, ObservationLayout) else \
            ObservationLayout.default(observation)
        self.law = PaperControlLaw(self.layout.index, gains, robot, control_period_s, allow_reverse, safety=safety)
        self.gains, self.robot, self.robots = self.law.gains, self.law.robot, self.law.robots
        self.dt = self.law.dt
        self.allow_reverse = self.law.allow_reverse
        self._slots: dict[str, int] = {}

    @classmethod
    def for_config(cls, config: EnvConfig, **kwargs) -> PaperController:
        """The controller matching an env configuration (its gains, robot limits, period, layout)."""
        return cls(config.gains, _followers(config), config.control_period_s, config.observation, safety=config.safety,
                   **kwargs)

    @classmethod
    def for_env(cls, env, **kwargs) -> PaperController:
        """The controller of ``env`` (may be wrapped): its configuration and its observation layout
        (so observations with a task's extra entries work too)."""
        base = env.unwrapped if hasattr(env, "unwrapped") else env
        cfg = base.config
        layout = getattr(base, "layout", None) or cfg.observation
        return cls(cfg.gains, _followers(cfg), cfg.control_period_s, layout, safety=cfg.safety, **kwargs)

    def reset(self) -> None:
        """Forget every agent's integral state (call at every env reset)."""
        self._slots.clear()
        self.law.reset()

    @property
    def integrals(self) -> dict[str, float]:
        """A copy of every agent's gap-integral state (eq. 9) [m s]."""
        return {a: float(self.law.integrals[i]) for a, i in self._slots.items()}

    def _slot(self, agent: str) -> int:
        """The law's slot of ``agent``: ``k - 1`` for ``follower_k`` (so that slot drives that
        follower's robot), the next free one for any other name."""
        i = self._slots.get(agent)
        if i is None:
            k = follower_index(agent)
            taken = set(self._slots.values())
            i = k if k is not None and k not in taken else max(taken | {len(self.robots) - 1}) + 1
            self._slots[agent] = i
            self.law.resize(i + 1)
            self.law.integrals[i] = 0.0
        return i

    def act(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Actions (normalised, float32, shape (2,)) for every agent in ``observations``."""
        agents = list(observations)
        if not agents:
            return {}
        slots = np.array([self._slot(a) for a in agents])
        out = self.law.act_slots(np.stack([np.asarray(observations[a], dtype=np.float32) for a in agents]), slots)
        return {a: out[i] for i, a in enumerate(agents)}

    def act_one(self, agent: str, obs: np.ndarray) -> np.ndarray:
        """The action of one agent (updates its integral)."""
        return self.law.act_slots(np.asarray(obs, dtype=np.float32).reshape(1, -1), np.array([self._slot(agent)]))[0]

    def command(self, agent: str, obs: np.ndarray) -> tuple[float, float]:
        """Body-velocity command ``(v* [m/s], theta_dot* [rad/s])`` for one agent (updates its integral)."""
        a = self.act_one(agent, obs)
        robot = self.robots[self._slot(agent) % len(self.robots)]
        return float(a[0]) * robot.max_speed_mps, float(a[1]) * robot.max_yaw_rate_radps


def _followers(config: EnvConfig) -> RobotSpec | tuple[RobotSpec, ...]:
    """The followers' robot specs of a configuration (one spec when the platoon is homogeneous)."""
    return config.robots[1:] if config.robots else config.robot

