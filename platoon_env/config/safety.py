"""Parameters of the speed governor (:mod:`platoon_env.control.safety`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from platoon_env.config import _validate as v
from platoon_env.config._validate import Real, spec_field

__all__ = ["SafetySpec"]


@dataclass(frozen=True)
class SafetySpec:
    """Parameters of the speed governor (:mod:`platoon_env.control.safety`): the baseline applies it
    to its own speed, :class:`platoon_env.envs.wrappers.SafetyShield` to any policy's.

    The clearance the governor plans with is the one the follower can vouch for (the rule is in
    :mod:`platoon_env.control.safety`): its latest scan's while that scan *sees* ahead (at least
    ``min_forward_valid`` of the beams within ``forward_half_angle_rad`` of straight ahead give a
    valid reading); blind, the distance to the robot ahead from that robot's broadcast (fresh
    within ``peer_max_age_s``, less ``peer_sigmas`` of both position uncertainties) while the
    follower is on its path (within ``trail_tolerance_m``) and that robot is ahead of it; else the
    last scan that saw, re-read from where odometry says the follower is now. With SLAM a follower
    knows it is lost, and stops, when its own-pose uncertainty exceeds ``max_pose_sigma_m`` (blind,
    that uncertainty grows by ``blind_drift_per_m`` per metre driven since the last scan that saw)
    or when its scan matcher rejected every scan over the last ``max_unmatched_m`` driven.
    """

    # [m/s^2] deceleration the limits plan with (below the robot's 0.5)
    brake_decel_mps2: float = spec_field(0.4, Real(0.0, 100.0, lo_open=True))
    standoff_m: float = spec_field(0.3, Real(0.0, 10.0))  # [m] distance kept from what the scan sees ahead
    ttc_s: float = spec_field(1.0, Real(0.0, 60.0))  # [s] minimum time to collision with what the scan sees ahead
    # [m] the follower stops this far before the end of its known track
    track_end_margin_m: float = spec_field(0.6, Real(0.0, 10.0))
    # [-] fraction of the forward beams that must read valid for a scan to see ahead (0: always sees)
    min_forward_valid: float = spec_field(0.5, Real(0.0, 1.0))
    # [rad] half-width of the forward sector that fraction is counted over
    forward_half_angle_rad: float = spec_field(math.radians(25.0), Real(0.01, math.pi))
    # [m] SLAM only: above this own-pose uncertainty (1 sigma) the follower knows it is lost and stops
    max_pose_sigma_m: float = spec_field(0.25, Real(0.0, 100.0, lo_open=True))
    # [m] SLAM only: a follower whose scan matches were all rejected over this distance driven is lost
    max_unmatched_m: float = spec_field(1.0, Real(0.0, 1000.0, lo_open=True))
    # [m/m] growth of the own-pose uncertainty per metre driven blind (dead reckoning)
    blind_drift_per_m: float = spec_field(0.02, Real(0.0, 1.0))
    # [s] a predecessor's broadcast older than this is not used to bound the gap
    peer_max_age_s: float = spec_field(2.0, Real(0.0, 60.0))
    # [-] position uncertainties (1 sigma, both robots') taken off the gap to the predecessor
    peer_sigmas: float = spec_field(3.0, Real(0.0, 10.0))
    # [m] blind, the robot ahead bounds the gap only while the follower is this close to its path
    trail_tolerance_m: float = spec_field(0.25, Real(0.0, 10.0))
    # [m] the shield hands a residual policy's follower back to the paper's controller when it is
    # farther than this from its target path (and whenever the governor must cap its speed)
    shield_max_lateral_m: float = spec_field(0.5, Real(0.0, 10.0, lo_open=True))

    def __post_init__(self) -> None:
        v.check_fields(self)
