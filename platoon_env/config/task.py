"""The default task's reward weights and observation options."""

from __future__ import annotations

from dataclasses import dataclass

from platoon_env.config import _validate as v
from platoon_env.config._validate import ConfigError

__all__ = ["RewardConfig", "ObservationConfig"]


@dataclass(frozen=True)
class RewardConfig:
    """Per-step reward of each follower, computed from its *true* errors::

        r = alive_bonus - tracking_weight * e_track^2 - gap_weight * e_gap^2
            - effort_weight * a_omega^2 - rate_weight * |a - a_prev|^2
            - collision_penalty * collided

    with errors in metres clipped at ``error_clip_m`` and ``a`` the normalised action in [-1, 1].
    """

    alive_bonus: float = 0.0
    tracking_weight_per_m2: float = 10.0  # [1/m^2]
    gap_weight_per_m2: float = 10.0  # [1/m^2]
    effort_weight: float = 0.01
    rate_weight: float = 0.05
    collision_penalty: float = 1000.0  # large: with 100 a learner found crashing cheaper than a transient
    error_clip_m: float = 2.0  # [m]

    def __post_init__(self) -> None:
        v.finite("RewardConfig", "alive_bonus", self.alive_bonus)
        for name in ("tracking_weight_per_m2", "gap_weight_per_m2", "effort_weight", "rate_weight",
                     "collision_penalty"):
            v.non_negative("RewardConfig", name, getattr(self, name))
        v.positive("RewardConfig", "error_clip_m", self.error_clip_m)


@dataclass(frozen=True)
class ObservationConfig:
    """What each follower's observation vector holds (see the env docstring for the table)."""

    lookahead_points: int = 5  # target-path points ahead of the follower, in its own frame
    lookahead_spacing_m: float = 0.5  # [m] arc length between them
    include_scan: bool = False  # append the follower's own (decimated, normalised) laser scan
    scan_sectors: int = 54  # the scan is reduced to this many sectors (min range per sector)
    safety: bool = True  # path_remaining, forward_clearance and leader_age (the speed governor's inputs)

    def __post_init__(self) -> None:
        v.boolean("ObservationConfig", "safety", self.safety)
        v.positive_int("ObservationConfig", "lookahead_points", self.lookahead_points, minimum=0)
        v.positive("ObservationConfig", "lookahead_spacing_m", self.lookahead_spacing_m)
        v.boolean("ObservationConfig", "include_scan", self.include_scan)
        v.positive_int("ObservationConfig", "scan_sectors", self.scan_sectors)
        if self.lookahead_points > 1000:
            raise ConfigError(f"ObservationConfig.lookahead_points must be <= 1000, got {self.lookahead_points!r}")
        if self.scan_sectors > 10_000:
            raise ConfigError(f"ObservationConfig.scan_sectors must be <= 10000, got {self.scan_sectors!r}")
