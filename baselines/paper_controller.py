"""The paper's controller (§4.2) as a policy: eq. (8) tracking law + eq. (9) feed-forward PI gap law.

It reads only the observation vector every policy gets (target-path errors, curvature, the
leader's broadcast speed, the gap error) and keeps one gap-error integral per agent. The target
path itself (knots, smoothed cubic spline, §4.1) is built by the env from the follower's own
leader-track estimate, so the controller and a learned policy see exactly the same information.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from platoon_env.config import ControllerGains, EnvConfig, ObservationConfig, RobotSpec
from platoon_env.control.laws import gap_speed, tracking_yaw_rate
from platoon_env.envs.spaces import ActionScaler, ObservationLayout

__all__ = ["PaperController"]


class PaperController:
    """Spline + PI platooning controller of Esaka et al.

    Args:
        gains: K1..K4 of eqs. (8) and (9) and the anti-windup clamp of the integral.
        robot: speed limits used to scale the command into the normalised action.
        control_period_s: the env's step [s] (the integral of eq. (9) accumulates ``e * dt``).
        observation: the env's observation configuration (to find the entries by name).
        allow_reverse: if False (default, as in the paper) the target speed is kept >= 0.

    Anti-windup: the integral only accumulates while the speed command is not saturated (or when
    the new error would bring it back from saturation), and is clamped to
    ``gains.integral_limit_m_s``. Yaw-rate saturation: when eq. (8) asks for more than the robot's
    yaw-rate limit, speed and yaw rate are scaled down together, so the robot still turns on the
    curvature the law wants (far from the path this means turning almost in place).
    """

    def __init__(self, gains: ControllerGains | None = None, robot: RobotSpec | None = None,
                 control_period_s: float = 0.1, observation: ObservationConfig | None = None,
                 allow_reverse: bool = False) -> None:
        self.gains = gains or ControllerGains()
        self.robot = robot or RobotSpec()
        if not control_period_s > 0:
            raise ValueError(f"PaperController.control_period_s must be > 0, got {control_period_s!r}")
        self.dt = float(control_period_s)
        self.layout = ObservationLayout(observation or ObservationConfig())
        self.scaler = ActionScaler(self.robot)
        self.allow_reverse = allow_reverse
        self._integral: dict[str, float] = {}
        idx = self.layout.index
        self._i = (idx["leader_speed"], idx["lateral_error"], idx["heading_error"], idx["path_curvature"],
                   idx["gap_error"])

    @classmethod
    def for_config(cls, config: EnvConfig, **kwargs) -> "PaperController":
        """The controller matching an env configuration (its gains, robot limits, period, layout)."""
        return cls(config.gains, config.robot, config.control_period_s, config.observation, **kwargs)

    @classmethod
    def for_env(cls, env, **kwargs) -> "PaperController":
        """Same as :meth:`for_config` with ``env.config`` (env may be wrapped; only its config is read)."""
        return cls.for_config(env.unwrapped.config if hasattr(env, "unwrapped") else env.config, **kwargs)

    def reset(self) -> None:
        """Forget every agent's integral state (call at every env reset)."""
        self._integral.clear()

    @property
    def integrals(self) -> dict[str, float]:
        """A copy of every agent's gap-integral state (eq. 9) [m s]."""
        return dict(self._integral)

    def act(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Actions (normalised, float32, shape (2,)) for every agent in ``observations``."""
        return {agent: self.act_one(agent, obs) for agent, obs in observations.items()}

    def command(self, agent: str, obs: np.ndarray) -> tuple[float, float]:
        """Body-velocity command ``(v* [m/s], theta_dot* [rad/s])`` for one agent (updates its integral)."""
        i_vt, i_y, i_th, i_k, i_e = self._i
        v_t, y_d, th_d, kappa, e = (float(obs[i]) for i in (i_vt, i_y, i_th, i_k, i_e))
        g = self.gains
        integral = self._integral.get(agent, 0.0)
        v_lo = -self.robot.max_speed_mps if self.allow_reverse else 0.0
        v_hi = self.robot.max_speed_mps
        lim = g.integral_limit_m_s
        candidate = min(max(integral + e * self.dt, -lim), lim)
        v_raw = gap_speed(v_t, e, candidate, g.k3_per_s, g.k4_per_s2)
        saturated_high = v_raw > v_hi and e > 0
        saturated_low = v_raw < v_lo and e < 0
        if not (saturated_high or saturated_low):
            integral = candidate
        self._integral[agent] = integral
        v = min(max(gap_speed(v_t, e, integral, g.k3_per_s, g.k4_per_s2), v_lo), v_hi)
        omega = tracking_yaw_rate(v, y_d, th_d, kappa, g.k1_per_m2, g.k2_per_m)
        w_max = self.robot.max_yaw_rate_radps
        if abs(omega) > w_max:
            # keep the curvature eq. (8) asks for and slow down, rather than clip the yaw rate at full
            # speed: a clipped yaw rate at speed drives circles around a path that is far off
            k = w_max / abs(omega)
            v *= k
            omega *= k
        return v, omega

    def act_one(self, agent: str, obs: np.ndarray) -> np.ndarray:
        v, omega = self.command(agent, obs)
        return self.scaler.to_action(v, omega)
