"""Pure pursuit steering + constant-time-headway spacing: the textbook platooning baseline.

A second classical controller beside the paper's (:class:`baselines.PaperController`), acting on
the same observation vector (entries read by name through
:class:`platoon_env.task.observation.ObservationLayout`), so both see exactly what a learned policy sees.

**Steering (pure pursuit).** The follower steers on the circle through its own position, tangent
to its heading, that passes through the *pursued point* ``(x_L, y_L)`` (own frame, x ahead, y left):
the point of the target path ``lookahead_m`` of arc length ahead of the follower's projection,
interpolated between the observation's lookahead points (every ``lookahead_spacing_m`` ahead, the
projection itself being ``(-y_d sin theta_d, -y_d cos theta_d)``)::

    kappa = 2 y_L / l^2,   l^2 = x_L^2 + y_L^2        [1/m]
    omega = v kappa                                    [rad/s]

(``l`` the straight-line distance to the pursued point). A pursued point at or behind the
follower's axle line (``x_L <= 0``) makes it turn in place towards it (``v = 0``,
``omega = ±max_yaw_rate``).

**Spacing (constant time headway, predecessor-follower with the leader's broadcast speed).** The
spacing policy ``d = r + h v_own`` (standstill distance ``r``, time headway ``h``) with ``r``
anchored so that the formation's set-point ``d2`` holds at the leader's broadcast speed,
``r = d2 - h v_t``: the desired gap is ``d2 + h (v_own - v_t)``, a follower faster than the leader
wants more room. With the observation's gap error ``e = l_t - d2``::

    e_s = e - h (v_own - v_t)                          [m]  spacing error
    v   = v_t + k_p e_s + k_d (v_t - v_own)            [m/s]

``v_t`` feeds the leader's speed forward; ``v_t - v_own`` is the rate of change of the gap, so
``k_d`` (and ``k_p h``) damp it. There is no integral term: with an exact ``v_t`` the gap error
settles to zero.

**Limits, exactly as the paper controller applies them.** ``v`` is clipped to
``[0, min(max_speed, governed_speed(path_remaining, forward_clearance))]`` — the speed governor of
:func:`platoon_env.control.safety.governed_speed` (when the observation carries its inputs); if
``|omega|`` exceeds the yaw-rate limit, speed and yaw rate are scaled down together, keeping the
curvature.

Parameters (:class:`PurePursuitGains`): ``lookahead_m`` = 0.5 m, ``gap_kp_per_s`` = 1.5 1/s,
``gap_kd`` = 0.5 (dimensionless), ``time_headway_s`` = 0.3 s. Measured on the paper scenario
(ground truth, seed 0, 722 s, ``gap_kd`` 0.5, ``time_headway_s`` 0.3 s; steady-state RMS of
follower 1 / follower 2; the paper controller: tracking 9 / 17 mm, gap 8 / 12 mm):

===========  ======  =========================  ====================
lookahead    k_p     tracking RMS (steady)      gap RMS (steady)
===========  ======  =========================  ====================
0.5 m        1.5     8 / 16 mm                  15 / 13 mm
0.5 m        1.0     8 / 16 mm                  19 / 15 mm
0.75 m       1.5     20 / 26 mm                 16 / 13 mm
1.0 m        1.0     30 / 35 mm                 21 / 15 mm
1.5 m        1.0     71 / 75 mm                 24 / 15 mm
1.0 m        2.0     30 / 35 mm                 14 / 13 mm
===========  ======  =========================  ====================

Pure pursuit cuts corners by about ``L^2 kappa / 2`` (a longer lookahead smooths more and
tracks worse); the spacing law, without an integral and without the curvature's effect on an
offset follower's path length, keeps a gap error in curves that the paper's PI law integrates away.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numba import njit

from platoon_env.config import EnvConfig, ObservationConfig, RobotSpec, SafetySpec
from platoon_env.config import _validate as v
from platoon_env.config._validate import ConfigError
from platoon_env.control.safety import governed_speed
from platoon_env.task.observation import ObservationLayout

__all__ = ["PurePursuitGains", "PurePursuitController", "pure_pursuit_kernel"]

MIN_DISTANCE_SQ_M2 = 1e-6  # [m^2] a pursued point closer than 1 mm: drive straight (no curvature)


@dataclass(frozen=True)
class PurePursuitGains:
    """Parameters of the pure-pursuit + constant-time-headway controller (see the module docstring)."""

    lookahead_m: float = 0.5  # [m] arc length ahead of the projection of the pursued point
    gap_kp_per_s: float = 1.5  # [1/s] spacing-error gain k_p
    gap_kd: float = 0.5  # [-] relative-speed gain k_d
    time_headway_s: float = 0.3  # [s] time headway h of the spacing policy

    def __post_init__(self) -> None:
        o = "PurePursuitGains"
        v.in_range(o, "lookahead_m", self.lookahead_m, 0.0, 100.0, lo_open=True)
        v.in_range(o, "gap_kp_per_s", self.gap_kp_per_s, 0.0, 100.0)
        v.in_range(o, "gap_kd", self.gap_kd, 0.0, 100.0)
        v.in_range(o, "time_headway_s", self.time_headway_s, 0.0, 10.0)


@njit(cache=True)
def _pursued_point(obs_row, i_y, i_th, i_look, n_look, spacing_m, lookahead_m):
    """``(x_L, y_L)``: the target-path point ``lookahead_m`` ahead, interpolated along the polyline
    projection -> lookahead point 1 -> ... -> lookahead point ``n_look`` (beyond it: the last)."""
    y_d = np.float64(obs_row[i_y])
    th_d = np.float64(obs_row[i_th])
    q = lookahead_m / spacing_m
    k = min(int(math.floor(q)), n_look)
    frac = q - k if k < n_look else 0.0
    if k == 0:
        ax, ay = -y_d * math.sin(th_d), -y_d * math.cos(th_d)
    else:
        ax, ay = np.float64(obs_row[i_look + 2 * (k - 1)]), np.float64(obs_row[i_look + 2 * (k - 1) + 1])
    j = min(k + 1, n_look)
    bx, by = np.float64(obs_row[i_look + 2 * (j - 1)]), np.float64(obs_row[i_look + 2 * (j - 1) + 1])
    return ax + frac * (bx - ax), ay + frac * (by - ay)


@njit(cache=True)
def pure_pursuit_kernel(obs, idx, params, safety, out):
    """Actions ``out (N, 2)`` (float32, normalised) from observations ``obs (N, D)``.

    ``idx`` = indices of (own_speed, leader_speed, gap_error, lateral_error, heading_error, first
    lookahead coordinate, number of lookahead points, path_remaining, forward_clearance), the last
    two -1 without the governor's inputs; ``params`` = (lookahead_m, lookahead_spacing_m, k_p,
    k_d, h, max_speed, max_yaw_rate); ``safety`` = (brake deceleration, standoff, time to
    collision, track-end margin)."""
    lookahead, spacing, kp, kd, h, v_max, w_max = params[0], params[1], params[2], params[3], params[4], \
        params[5], params[6]
    for i in range(obs.shape[0]):
        v_own = np.float64(obs[i, idx[0]])
        v_t = np.float64(obs[i, idx[1]])
        e = np.float64(obs[i, idx[2]])
        x_l, y_l = _pursued_point(obs[i], idx[3], idx[4], idx[5], idx[6], spacing, lookahead)
        hi = v_max
        if idx[7] >= 0:
            hi = min(hi, governed_speed(np.float64(obs[i, idx[7]]), np.float64(obs[i, idx[8]]), safety[0],
                                        safety[1], safety[2], safety[3]))
        e_s = e - h * (v_own - v_t)
        speed = min(max(v_t + kp * e_s + kd * (v_t - v_own), 0.0), hi)
        d2 = x_l * x_l + y_l * y_l
        if x_l <= 0.0 and d2 >= MIN_DISTANCE_SQ_M2:
            speed = 0.0
            omega = w_max if y_l >= 0.0 else -w_max
        else:
            omega = speed * 2.0 * y_l / d2 if d2 >= MIN_DISTANCE_SQ_M2 else 0.0
        if abs(omega) > w_max:
            scale = w_max / abs(omega)
            speed *= scale
            omega *= scale
        out[i, 0] = np.float32(min(max(speed / v_max, -1.0), 1.0))
        out[i, 1] = np.float32(min(max(omega / w_max, -1.0), 1.0))


class PurePursuitController:
    """Pure pursuit + constant-time-headway controller as a policy on observation dicts (the
    interface of :class:`baselines.PaperController`); stateless, so one batched call serves any
    number of followers (:meth:`act_batch`)."""

    def __init__(self, gains: PurePursuitGains | None = None, robot: RobotSpec | None = None,
                 observation: ObservationConfig | None = None, safety: SafetySpec | None = None,
                 layout: ObservationLayout | None = None) -> None:
        self.gains = gains or PurePursuitGains()
        self.robot = robot or RobotSpec()
        self.safety = safety or SafetySpec()
        config = observation or ObservationConfig()
        self.layout = layout or ObservationLayout.default(config)
        reach = config.lookahead_points * config.lookahead_spacing_m
        if config.lookahead_points < 1 or self.gains.lookahead_m > reach:
            raise ConfigError(f"PurePursuitGains.lookahead_m must be within the observation's lookahead points "
                              f"({config.lookahead_points} x {config.lookahead_spacing_m} m = {reach} m), got "
                              f"{self.gains.lookahead_m!r}")
        i = self.layout.index
        self._idx = np.array([i["own_speed"], i["leader_speed"], i["gap_error"], i["lateral_error"],
                              i["heading_error"], self.layout.lookahead_slice.start, config.lookahead_points,
                              i.get("path_remaining", -1), i.get("forward_clearance", -1)], dtype=np.int64)
        g, r, s = self.gains, self.robot, self.safety
        self._params = np.array([g.lookahead_m, config.lookahead_spacing_m, g.gap_kp_per_s, g.gap_kd,
                                 g.time_headway_s, r.max_speed_mps, r.max_yaw_rate_radps])
        self._safety = np.array([s.brake_decel_mps2, s.standoff_m, s.ttc_s, s.track_end_margin_m])

    @classmethod
    def for_config(cls, config: EnvConfig, **kwargs) -> PurePursuitController:
        """The controller matching an env configuration (robot limits, observation layout, governor)."""
        return cls(robot=config.robot, observation=config.observation, safety=config.safety, **kwargs)

    @classmethod
    def for_env(cls, env, **kwargs) -> PurePursuitController:
        """The controller of ``env`` (may be wrapped): its configuration and observation layout."""
        base = env.unwrapped if hasattr(env, "unwrapped") else env
        return cls.for_config(base.config, layout=getattr(base, "layout", None), **kwargs)

    def reset(self) -> None:
        """Nothing to forget (the law has no state); part of the policy interface."""

    def act_batch(self, obs: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Actions ``(N, 2)`` float32 for observations ``(N, D)``."""
        obs = np.asarray(obs)
        if obs.ndim != 2 or obs.shape[1] != self.layout.size:
            raise ValueError(f"observations must have shape (N, {self.layout.size}), got {obs.shape}")
        if out is None:
            out = np.zeros((obs.shape[0], 2), dtype=np.float32)
        pure_pursuit_kernel(obs, self._idx, self._params, self._safety, out)
        return out

    def act(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Actions (normalised, float32, shape (2,)) for every agent in ``observations``."""
        agents = list(observations)
        if not agents:
            return {}
        out = self.act_batch(np.stack([np.asarray(observations[a], dtype=np.float32) for a in agents]))
        return {a: out[k] for k, a in enumerate(agents)}

    def act_one(self, agent: str, obs: np.ndarray) -> np.ndarray:
        """The action of one agent."""
        return self.act_batch(np.asarray(obs, dtype=np.float32).reshape(1, -1))[0]

    def command(self, agent: str, obs: np.ndarray) -> tuple[float, float]:
        """Body-velocity command ``(v* [m/s], omega* [rad/s])`` for one agent."""
        a = self.act_one(agent, obs)
        return float(a[0]) * self.robot.max_speed_mps, float(a[1]) * self.robot.max_yaw_rate_radps
