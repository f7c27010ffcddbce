"""Observation layout and action scaling, shared by the simulator, the envs and every policy.

Policies (the paper's controller in ``baselines`` included) read observation entries by name
through :class:`ObservationLayout`, so they never depend on hard-coded indices. Gymnasium is only
imported to build the spaces (:meth:`ObservationLayout.space`, :meth:`ActionScaler.space`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from platoon_env.config import ObservationConfig, RobotSpec

__all__ = ["ObservationLayout", "ActionScaler", "BASE_FIELDS", "SAFETY_FIELDS"]

#: (name, low, high, unit, description) of the fixed part of the observation. Bounds given as
#: None scale with the configuration (see :meth:`ObservationLayout.bounds`).
BASE_FIELDS: tuple[tuple[str, float | None, float | None, str, str], ...] = (
    ("own_speed", None, None, "m/s", "own linear speed from wheel odometry"),
    ("own_yaw_rate", None, None, "rad/s", "own yaw rate from wheel odometry"),
    ("leader_speed", None, None, "m/s", "leader speed v_t from its latest broadcast"),
    ("offset_setpoint", -3.0, 3.0, "m", "formation offset d1 (positive = left of the leader's track)"),
    ("gap_setpoint", 0.0, None, "m", "formation gap d2"),
    ("lateral_error", -3.0, 3.0, "m", "y_d: lateral error from the target path (positive = left)"),
    ("heading_error", -np.pi, np.pi, "rad", "theta_d: own heading minus target-path heading"),
    ("path_curvature", -5.0, 5.0, "1/m", "target-path curvature at the projection (1/rho_d)"),
    ("gap_error", None, None, "m", "l_t - d2: gap along the leader's track minus the set-point"),
)
#: the speed governor's inputs (``ObservationConfig.safety``), after the base fields
SAFETY_FIELDS: tuple[tuple[str, float | None, float | None, str, str], ...] = (
    ("path_remaining", 0.0, None, "m", "known target path ahead of the projection, to the newest leader pose"),
    ("forward_clearance", 0.0, None, "m", "free distance straight ahead before the disc touches a return of the "
                                          "own latest scan"),
    ("leader_age", 0.0, 60.0, "s", "age of the newest leader pose on the track (since its scan was taken)"),
)
MAX_LEADER_AGE_S = 60.0  # [s] upper bound of leader_age (older is clipped)
MIN_GAP_BOUND_M = 10.0  # [m] smallest bound of the gap set-point and gap error
MIN_LOOKAHEAD_BOUND_M = 10.0  # [m] smallest bound of the lookahead point coordinates


@dataclass(frozen=True)
class ObservationLayout:
    """Names, bounds and slices of the observation vector for one configuration.

    Bounds: speeds ``±2 · robot.max_speed_mps``, yaw rate ``±2 · robot.max_yaw_rate_radps`` (odometry
    noise and the leader's broadcast stay inside), gap set-point ``[0, gap_bound_m]`` and gap error
    ``±gap_bound_m``, remaining path ``[0, gap_bound_m]``, forward clearance ``[0, max_range_m]``,
    leader age ``[0, 60 s]``, lookahead coordinates ``±max(10 m, 2 · lookahead_points · spacing)``."""

    config: ObservationConfig
    robot: RobotSpec = RobotSpec()
    gap_bound_m: float = MIN_GAP_BOUND_M
    max_range_m: float = 30.0  # [m] the laser's (bound of forward_clearance)

    @property
    def fields(self) -> tuple[tuple[str, float | None, float | None, str, str], ...]:
        """``(name, low, high, unit, description)`` of the named entries, in order."""
        return BASE_FIELDS + (SAFETY_FIELDS if self.config.safety else ())

    @property
    def index(self) -> dict[str, int]:
        return {name: i for i, (name, *_rest) in enumerate(self.fields)}

    @property
    def lookahead_slice(self) -> slice:
        n = len(self.fields)
        return slice(n, n + 2 * self.config.lookahead_points)

    @property
    def scan_slice(self) -> slice:
        start = self.lookahead_slice.stop
        return slice(start, start + (self.config.scan_sectors if self.config.include_scan else 0))

    @property
    def size(self) -> int:
        return self.scan_slice.stop

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        low = np.empty(self.size, dtype=np.float32)
        high = np.empty(self.size, dtype=np.float32)
        scaled = {"own_speed": 2.0 * self.robot.max_speed_mps, "own_yaw_rate": 2.0 * self.robot.max_yaw_rate_radps,
                  "leader_speed": 2.0 * self.robot.max_speed_mps, "gap_setpoint": self.gap_bound_m,
                  "gap_error": self.gap_bound_m, "path_remaining": self.gap_bound_m,
                  "forward_clearance": self.max_range_m}
        for i, (name, lo, hi, *_r) in enumerate(self.fields):
            low[i] = -scaled[name] if lo is None else lo
            high[i] = scaled[name] if hi is None else hi
        c = self.config
        look = max(MIN_LOOKAHEAD_BOUND_M, 2.0 * c.lookahead_points * c.lookahead_spacing_m)
        low[self.lookahead_slice], high[self.lookahead_slice] = -look, look
        low[self.scan_slice], high[self.scan_slice] = 0.0, 1.0
        return low, high

    def get(self, obs: np.ndarray, name: str) -> float:
        """The named entry of an observation vector."""
        return float(obs[self.index[name]])


@dataclass(frozen=True)
class ActionScaler:
    """Maps the normalised action ``a`` in [-1, 1]^2 to the body-velocity command and back:
    ``v = a[0] * max_speed_mps``, ``omega = a[1] * max_yaw_rate_radps``."""

    robot: RobotSpec

    def to_command(self, action: np.ndarray) -> tuple[float, float]:
        a0, a1 = min(max(float(action[0]), -1.0), 1.0), min(max(float(action[1]), -1.0), 1.0)
        return a0 * self.robot.max_speed_mps, a1 * self.robot.max_yaw_rate_radps

    def to_action(self, v_mps: float, omega_radps: float) -> np.ndarray:
        a0 = min(max(v_mps / self.robot.max_speed_mps, -1.0), 1.0)
        a1 = min(max(omega_radps / self.robot.max_yaw_rate_radps, -1.0), 1.0)
        return np.array([a0, a1], dtype=np.float32)
