"""The paper's controller (§4.2) over a batch of observations: eq. (8) tracking law + eq. (9)
feed-forward PI gap law, with the anti-windup and saturation handling of a real robot.

:class:`PaperControlLaw` keeps one gap-error integral per slot (one slot per follower it drives)
and maps ``N`` observation vectors to ``N`` normalised actions in one compiled call. It reads only
the observation every policy gets (target-path errors, curvature, the leader's broadcast speed,
the gap error), so it is a policy in the RL sense; :class:`baselines.PaperController` wraps it
with the PettingZoo dict interface, and the Gymnasium single-agent view and the vector envs use it
to drive the followers that are not learning.
"""

from __future__ import annotations

from collections import namedtuple
from collections.abc import Mapping, Sequence

import numpy as np
from numba import njit

from platoon_env.config import ControllerGains, EnvConfig, RobotSpec, SafetySpec
from platoon_env.control.laws import gap_speed, tracking_yaw_rate
from platoon_env.control.safety import governed_speed

__all__ = ["PaperControlLaw", "paper_law_kernel", "LawIndex", "LawGains", "SlotLimits"]

#: the observation entries the law reads (positions; -1: not in the observation)
LawIndex = namedtuple("LawIndex", ["leader_speed", "lateral", "heading", "curvature", "gap", "remaining",
                                   "clearance"])
#: K1..K4 of eqs. (8) and (9), the integral's clamp [m s] and the control period [s]
LawGains = namedtuple("LawGains", ["k1", "k2", "k3", "k4", "integral_limit", "dt"])
#: each slot's speed bounds ``v_lo, v_hi`` [m/s] and yaw-rate limit ``w_max`` [rad/s] ``(n_slots,)``
#: (its robot's), and the governor's parameters (brake deceleration, standoff, ttc, track-end margin)
SlotLimits = namedtuple("SlotLimits", ["v_lo", "v_hi", "w_max", "safety"])


@njit(cache=True)
def _law(obs_row, integral, ix, g, v_lo, v_hi, w_max, safety):
    """Eqs. (8) and (9) for one observation: ``(v, omega, new integral)`` (see :func:`paper_law_kernel`)."""
    v_t = np.float64(obs_row[ix.leader_speed])
    e = np.float64(obs_row[ix.gap])
    hi = v_hi
    if ix.remaining >= 0:
        hi = min(hi, governed_speed(np.float64(obs_row[ix.remaining]), np.float64(obs_row[ix.clearance]), safety[0],
                                    safety[1], safety[2], safety[3]))
    candidate = min(max(integral + e * g.dt, -g.integral_limit), g.integral_limit)
    v_raw = gap_speed(v_t, e, candidate, g.k3, g.k4)
    saturated_high = v_raw > hi and e > 0
    saturated_low = v_raw < v_lo and e < 0
    if not (saturated_high or saturated_low):
        integral = candidate
    v = min(max(gap_speed(v_t, e, integral, g.k3, g.k4), v_lo), hi)
    omega = tracking_yaw_rate(v, np.float64(obs_row[ix.lateral]), np.float64(obs_row[ix.heading]),
                              np.float64(obs_row[ix.curvature]), g.k1, g.k2)
    if abs(omega) > w_max:
        k = w_max / abs(omega)
        v *= k
        omega *= k
    return v, omega, integral


@njit(cache=True)
def paper_law_kernel(obs, slots, integrals, ix, g, lim, out):
    """Actions ``out (N, 2)`` (float32, normalised by each slot's robot limits) from observations
    ``obs (N, D)``; row ``i`` is slot ``slots[i]`` (skipped if negative), whose gap integral
    ``integrals[slots[i]]`` [m s] is updated in place. ``ix`` :data:`LawIndex`, ``g``
    :data:`LawGains`, ``lim`` :data:`SlotLimits`.

    Eq. (9) with anti-windup: the integral accumulates ``e * dt`` (clamped to
    ``±integral_limit``) only while the speed command is not saturated in the direction the error
    pushes it. With the governor's inputs in the observation (``ix.remaining``, ``ix.clearance`` >=
    0) the speed is also capped by :func:`platoon_env.control.safety.governed_speed`, which counts
    as saturation. Eq. (8) at that speed; if it asks for more than the yaw-rate limit, speed and yaw
    rate are scaled down together (the robot keeps the curvature the law wants)."""
    for i in range(obs.shape[0]):
        slot = slots[i]
        if slot < 0:
            continue
        v_hi = lim.v_hi[slot]
        w_max = lim.w_max[slot]
        v, omega, integral = _law(obs[i], integrals[slot], ix, g, lim.v_lo[slot], v_hi, w_max, lim.safety)
        integrals[slot] = integral
        out[i, 0] = np.float32(min(max(v / v_hi, -1.0), 1.0))
        out[i, 1] = np.float32(min(max(omega / w_max, -1.0), 1.0))


class PaperControlLaw:
    """Spline + PI platooning controller of Esaka et al. for ``n_slots`` followers.

    Args:
        obs_index: position of each named observation entry (``ObservationLayout.index``): the law
            reads ``leader_speed``, ``lateral_error``, ``heading_error``, ``path_curvature``,
            ``gap_error`` and, when present, the governor's ``path_remaining`` and
            ``forward_clearance``.
        gains: K1..K4 of eqs. (8) and (9) and the anti-windup clamp of the integral.
        robot: speed limits used to scale the command into the normalised action: one
            ``RobotSpec`` for every slot, or one per follower (slot ``i`` drives follower
            ``i % len(robot)``: the slots of a vector env are world-major).
        control_period_s: the env's step [s] (the integral of eq. (9) accumulates ``e * dt``).
        allow_reverse: if False (default, as in the paper) the target speed is kept >= 0.
        n_slots: followers driven (one integral each).
        safety: the speed governor's parameters (applied when the observation has its inputs,
            ``ObservationConfig.safety``).

    Anti-windup: the integral only accumulates while the speed command is not saturated (or when
    the new error would bring it back from saturation), and is clamped to
    ``gains.integral_limit_m_s``. Yaw-rate saturation: when eq. (8) asks for more than the robot's
    yaw-rate limit, speed and yaw rate are scaled down together, so the robot still turns on the
    curvature the law wants (far from the path this means turning almost in place). Speed
    governor (:mod:`platoon_env.control.safety`, when the observation carries its inputs): the
    speed never exceeds what lets the robot stop before the end of its known track and short of
    what its own laser sees ahead.
    """

    def __init__(self, obs_index: Mapping[str, int], gains: ControllerGains | None = None,
                 robot: RobotSpec | Sequence[RobotSpec] | None = None, control_period_s: float = 0.1,
                 allow_reverse: bool = False, n_slots: int = 1, safety: SafetySpec | None = None) -> None:
        self.gains = gains or ControllerGains()
        self.robots = tuple(robot) if isinstance(robot, (list, tuple)) else (robot or RobotSpec(),)
        if not self.robots:
            raise ValueError("PaperControlLaw.robot must be a RobotSpec or a non-empty sequence of them")
        self.robot = self.robots[0]
        if not control_period_s > 0:
            raise ValueError(f"PaperControlLaw.control_period_s must be > 0, got {control_period_s!r}")
        if isinstance(n_slots, bool) or not isinstance(n_slots, (int, np.integer)) or n_slots < 1:
            raise ValueError(f"PaperControlLaw.n_slots must be an integer >= 1, got {n_slots!r}")
        self.dt = float(control_period_s)
        self.allow_reverse = bool(allow_reverse)
        idx = dict(obs_index)
        missing = [k for k in ("leader_speed", "lateral_error", "heading_error", "path_curvature", "gap_error")
                   if k not in idx]
        if missing:
            raise ValueError(f"PaperControlLaw.obs_index must name the entries the law reads, missing {missing}")
        self._index = LawIndex(idx["leader_speed"], idx["lateral_error"], idx["heading_error"], idx["path_curvature"],
                               idx["gap_error"], idx.get("path_remaining", -1), idx.get("forward_clearance", -1))
        g = self.gains
        self._gains = LawGains(g.k1_per_m2, g.k2_per_m, g.k3_per_s, g.k4_per_s2, g.integral_limit_m_s, self.dt)
        self.safety = safety or SafetySpec()
        sf = self.safety
        self._safety = np.array([sf.brake_decel_mps2, sf.standoff_m, sf.ttc_s, sf.track_end_margin_m])
        self.integrals = np.zeros(0)
        self._limits = SlotLimits(np.zeros(0), np.zeros(0), np.zeros(0), self._safety)
        self.resize(int(n_slots))

    @classmethod
    def for_config(cls, config: EnvConfig, obs_index: Mapping[str, int], n_slots: int = 1,
                   **kwargs) -> PaperControlLaw:
        """The law matching an env configuration (its gains, robot limits, period) for observations
        laid out as ``obs_index`` (name -> position, e.g. ``env.layout.index``)."""
        robots = config.robots[1:] if config.robots else config.robot
        return cls(obs_index, config.gains, robots, config.control_period_s, n_slots=n_slots,
                   safety=config.safety, **kwargs)

    @property
    def n_slots(self) -> int:
        return self.integrals.shape[0]

    def resize(self, n_slots: int) -> None:
        """Room for ``n_slots`` slots (new slots start with a zero integral)."""
        if n_slots <= self.n_slots:
            return
        self.integrals = np.concatenate([self.integrals, np.zeros(n_slots - self.n_slots)])
        specs = [self.robots[i % len(self.robots)] for i in range(n_slots)]
        v_hi = np.array([r.max_speed_mps for r in specs])
        self._limits = SlotLimits(-v_hi if self.allow_reverse else np.zeros(n_slots), v_hi,
                                  np.array([r.max_yaw_rate_radps for r in specs]), self._safety)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Zero the integrals of the slots in ``mask`` (all by default)."""
        if mask is None:
            self.integrals[:] = 0.0
        else:
            self.integrals[np.asarray(mask, dtype=bool)] = 0.0

    def act(self, obs: np.ndarray, mask: np.ndarray | None = None, out: np.ndarray | None = None) -> np.ndarray:
        """Actions ``(N, 2)`` float32 for the observations ``(N, D)`` of the slots ``0..N-1``; only
        the slots in ``mask`` are computed (and their integrals updated; the other rows of ``out``
        are left as they are)."""
        n = np.shape(obs)[0]
        slots = np.arange(n) if mask is None else np.where(np.asarray(mask, dtype=bool), np.arange(n), -1)
        return self.act_slots(obs, slots, out)

    def act_slots(self, obs: np.ndarray, slots: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Actions ``(N, 2)`` float32 for observations ``(N, D)``, row ``i`` for slot ``slots[i]``
        (-1: skipped)."""
        obs = np.asarray(obs)
        slots = np.asarray(slots, dtype=np.int64)
        if slots.shape != (obs.shape[0],):
            raise ValueError(f"slots must have one entry per observation ({obs.shape[0]}), got shape {slots.shape}")
        if slots.size and slots.max() >= self.n_slots:
            raise ValueError(f"PaperControlLaw has {self.n_slots} slots, got slot {int(slots.max())}")
        if out is None:
            out = np.zeros((obs.shape[0], 2), dtype=np.float32)
        paper_law_kernel(obs, slots, self.integrals, self._index, self._gains, self._limits, out)
        return out
