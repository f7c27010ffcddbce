"""The default task's reward weights and observation options."""

from __future__ import annotations

from dataclasses import dataclass

from platoon_env.config import _validate as v
from platoon_env.config._validate import Flag, Integer, Real, spec_field

__all__ = ["RewardConfig", "ObservationConfig"]

# a step's reward is a sum of weight * (clipped error)^2 terms: these bounds keep it finite and within
# what a learner's float32 value estimates resolve
MAX_REWARD_WEIGHT = 1.0e6
MAX_COLLISION_PENALTY = 1.0e9


@dataclass(frozen=True)
class RewardConfig:
    """Per-step reward of each follower, computed from its *true* errors::

        r = alive_bonus - tracking_weight * e_track^2 - gap_weight * e_gap^2
            - effort_weight * a_omega^2 - rate_weight * |a - a_prev|^2
            - collision_penalty * collided

    with errors in metres clipped at ``error_clip_m`` and ``a`` the normalised action in [-1, 1].
    """

    alive_bonus: float = spec_field(0.0, Real(-MAX_REWARD_WEIGHT, MAX_REWARD_WEIGHT))
    tracking_weight_per_m2: float = spec_field(10.0, Real(0.0, MAX_REWARD_WEIGHT))  # [1/m^2]
    gap_weight_per_m2: float = spec_field(10.0, Real(0.0, MAX_REWARD_WEIGHT))  # [1/m^2]
    effort_weight: float = spec_field(0.01, Real(0.0, MAX_REWARD_WEIGHT))
    rate_weight: float = spec_field(0.05, Real(0.0, MAX_REWARD_WEIGHT))
    # large: with 100 a learner found crashing cheaper than a transient
    collision_penalty: float = spec_field(1000.0, Real(0.0, MAX_COLLISION_PENALTY))
    error_clip_m: float = spec_field(2.0, Real(0.0, 100.0, lo_open=True))  # [m]

    def __post_init__(self) -> None:
        v.check_fields(self)


@dataclass(frozen=True)
class ObservationConfig:
    """What each follower's observation vector holds (see the env docstring for the table)."""

    # target-path points ahead of the follower, in its own frame
    lookahead_points: int = spec_field(5, Integer(0, 1000))
    lookahead_spacing_m: float = spec_field(0.5, Real(0.0, 100.0, lo_open=True))  # [m] arc length between them
    # append the follower's own (decimated, normalised) laser scan
    include_scan: bool = spec_field(False, Flag())
    # the scan is reduced to this many sectors (min range per sector; at most LaserSpec.n_beams)
    scan_sectors: int = spec_field(54, Integer(1, 10_000))
    # path_remaining, forward_clearance and leader_age (the speed governor's inputs)
    safety: bool = spec_field(True, Flag())

    def __post_init__(self) -> None:
        v.check_fields(self)
