"""Parameters of the speed governor (:mod:`platoon_env.control.safety`)."""

from __future__ import annotations

from dataclasses import dataclass

from platoon_env.config import _validate as v
from platoon_env.config._validate import Real, spec_field

__all__ = ["SafetySpec"]


@dataclass(frozen=True)
class SafetySpec:
    """Parameters of the speed governor (:mod:`platoon_env.control.safety`): the baseline applies it
    to its own speed, :class:`platoon_env.envs.wrappers.SafetyShield` to any policy's."""

    # [m/s^2] deceleration the limits plan with (below the robot's 0.5)
    brake_decel_mps2: float = spec_field(0.4, Real(0.0, 100.0, lo_open=True))
    standoff_m: float = spec_field(0.3, Real(0.0, 10.0))  # [m] distance kept from what the scan sees ahead
    ttc_s: float = spec_field(1.0, Real(0.0, 60.0))  # [s] minimum time to collision with what the scan sees ahead
    # [m] the follower stops this far before the end of its known track
    track_end_margin_m: float = spec_field(0.6, Real(0.0, 10.0))

    def __post_init__(self) -> None:
        v.check_fields(self)
