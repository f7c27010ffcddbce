"""Parameters of the speed governor (:mod:`platoon_env.control.safety`)."""

from __future__ import annotations

from dataclasses import dataclass

from platoon_env.config import _validate as v

__all__ = ["SafetySpec"]


@dataclass(frozen=True)
class SafetySpec:
    """Parameters of the speed governor (:mod:`platoon_env.control.safety`): the baseline applies it
    to its own speed, :class:`platoon_env.envs.wrappers.SafetyShield` to any policy's."""

    brake_decel_mps2: float = 0.4  # [m/s^2] deceleration the limits plan with (below the robot's 0.5)
    standoff_m: float = 0.3  # [m] distance kept from what the scan sees ahead
    ttc_s: float = 1.0  # [s] minimum time to collision with what the scan sees ahead
    track_end_margin_m: float = 0.6  # [m] the follower stops this far before the end of its known track

    def __post_init__(self) -> None:
        o = "SafetySpec"
        v.in_range(o, "brake_decel_mps2", self.brake_decel_mps2, 0.0, 100.0, lo_open=True)
        v.in_range(o, "standoff_m", self.standoff_m, 0.0, 10.0)
        v.in_range(o, "ttc_s", self.ttc_s, 0.0, 60.0)
        v.in_range(o, "track_end_margin_m", self.track_end_margin_m, 0.0, 10.0)
