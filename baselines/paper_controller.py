"""The paper's controller (§4.2) as a policy: eq. (8) tracking law + eq. (9) feed-forward PI gap law.

It reads only the observation vector every policy gets (target-path errors, curvature, the
leader's broadcast speed, the gap error) and keeps one gap-error integral per agent. The target
path itself (knots, smoothed cubic spline, §4.1) is built by the env from the follower's own
leader-track estimate, so the controller and a learned policy see exactly the same information.
The law itself is :class:`platoon_env.control.PaperControlLaw` (compiled, batched); this class
gives it the PettingZoo interface (dicts keyed by agent).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from platoon_env.config import ControllerGains, EnvConfig, ObservationConfig, RobotSpec, SafetySpec
from platoon_env.control.controller import PaperControlLaw
from platoon_env.task.observation import ObservationLayout

__all__ = ["PaperController"]


class PaperController:
    """Spline + PI platooning controller of Esaka et al., as a policy on observation dicts: one
    :class:`platoon_env.control.controller.PaperControlLaw` slot per agent (the arguments, the
    anti-windup, the yaw-rate saturation and the speed governor are the law's; see its docstring).
    """

    def __init__(self, gains: ControllerGains | None = None, robot: RobotSpec | None = None,
                 control_period_s: float = 0.1, observation: ObservationConfig | None = None,
                 allow_reverse: bool = False, safety: SafetySpec | None = None) -> None:
        self.layout = ObservationLayout(observation or ObservationConfig())
        self.law = PaperControlLaw(self.layout.index, gains, robot, control_period_s, allow_reverse, safety=safety)
        self.gains, self.robot = self.law.gains, self.law.robot
        self.dt = self.law.dt
        self.allow_reverse = self.law.allow_reverse
        self._slots: dict[str, int] = {}

    @classmethod
    def for_config(cls, config: EnvConfig, **kwargs) -> PaperController:
        """The controller matching an env configuration (its gains, robot limits, period, layout)."""
        return cls(config.gains, config.robot, config.control_period_s, config.observation, safety=config.safety,
                   **kwargs)

    @classmethod
    def for_env(cls, env, **kwargs) -> PaperController:
        """Same as :meth:`for_config` with ``env.config`` (env may be wrapped; only its config is read)."""
        return cls.for_config(env.unwrapped.config if hasattr(env, "unwrapped") else env.config, **kwargs)

    def reset(self) -> None:
        """Forget every agent's integral state (call at every env reset)."""
        self._slots.clear()
        self.law.reset()

    @property
    def integrals(self) -> dict[str, float]:
        """A copy of every agent's gap-integral state (eq. 9) [m s]."""
        return {a: float(self.law.integrals[i]) for a, i in self._slots.items()}

    def _slot(self, agent: str) -> int:
        i = self._slots.get(agent)
        if i is None:
            i = self._slots[agent] = len(self._slots)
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
        return float(a[0]) * self.robot.max_speed_mps, float(a[1]) * self.robot.max_yaw_rate_radps
