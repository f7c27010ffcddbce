"""Realism and faults as configuration: actuation noise and wheel slip in the true motion, laser
faults, glass, pedestrians, kidnapping. (Channel faults — bursty loss, outages, relays — are part
of :class:`platoon_env.config.CommsSpec`; the speed governor that keeps a follower safe under them
is :class:`platoon_env.config.SafetySpec`.)

Every spec is a frozen dataclass validated at construction (a bad value raises
:class:`~platoon_env.config.ConfigError` naming the field and the value); units are in the names.
Every random draw comes from the episode's generators (children of the streams the env already
splits per episode), so a fault is seeded like everything else, and a fault that is off draws
nothing (episodes without it are unchanged).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from platoon_env.config import _validate as v
from platoon_env.config._validate import ConfigError, Integer, Real, spec_field

__all__ = ["MotionNoise", "LaserFaults", "PeopleSpec", "Kidnapping", "MAX_PEOPLE", "check_kidnapped_robots"]

MAX_PEOPLE = 32  # pedestrians per world (each is a disc every laser beam is tested against)
MAX_KIDNAP_TIME_S = 1.0e7  # [s] latest kidnapping (115 days, beyond any episode)
MAX_KIDNAP_ROBOT = 1000  # largest robot index a Kidnapping takes (the platoon size is checked later)


@dataclass(frozen=True)
class MotionNoise:
    """What the wheel encoders do not see: the ground moves each wheel a little more or less than
    it turned.

    **Actuation noise** (speed-proportional): each wheel's ground speed is its rim speed times
    ``1 + g``, where ``g`` is a Gauss-Markov process (std ``wheel_speed_noise``, correlation time
    ``noise_correlation_s``) per wheel and robot — a floor that is a bit slippery here and grippier
    there, tyres that deform with load. The encoders count the rim, so odometry does not see it;
    the robot's true path wanders off its commanded one by an amount that grows with speed.

    **Wheel slip events**: a Poisson process of rate ``slip_rate_per_s`` per robot; during an event
    (``slip_duration_s``) one wheel, chosen at random, loses ``slip_loss`` of its travel: the robot
    yaws towards that wheel while the odometry says it went straight.

    The default (2 % actuation noise with a 0.5 s correlation time, no slip events) is the realistic
    level the README justifies: on it the paper controller's steady-state errors stay within the
    paper's reported maxima. ``MotionNoise.off()`` is the noise-free motion of platoon_v0.
    """

    wheel_speed_noise: float = spec_field(0.02, Real(0.0, 0.5))  # [-] std of each wheel's ground-speed gain error
    noise_correlation_s: float = spec_field(0.5, Real(0.0, 3600.0, lo_open=True))  # [s] correlation time of that error
    slip_rate_per_s: float = spec_field(0.0, Real(0.0, 10.0))  # [1/s] wheel-slip events per robot and second
    slip_duration_s: float = spec_field(0.5, Real(0.0, 60.0, lo_open=True))  # [s] length of one event
    slip_loss: float = spec_field(0.5, Real(0.0, 1.0))  # [-] fraction of the slipping wheel's travel lost in an event

    def __post_init__(self) -> None:
        v.check_fields(self)

    @classmethod
    def off(cls) -> MotionNoise:
        """No actuation noise, no slip (the true motion is exactly the commanded one)."""
        return cls(wheel_speed_noise=0.0, slip_rate_per_s=0.0)

    @property
    def active(self) -> bool:
        return self.wheel_speed_noise > 0.0 or self.slip_rate_per_s > 0.0


@dataclass(frozen=True)
class LaserFaults:
    """Sensor faults of every robot's laser (the leader's included), applied to each scan.

    - ``dropout_probability``: each beam independently reads no return;
    - a dead sector of ``dead_sector_width_rad`` centred on ``dead_sector_center_rad`` (sensor frame,
      0 = ahead) reads no return (dirt on the window, a broken mirror segment);
    - ``spurious_probability``: each beam independently reads a spurious short return, uniform in
      ``(min range, spurious_max_range_m)``, if that is nearer than what it would have measured
      (dust, reflections);
    - ``glass_fraction`` of the map's wall runs (chosen with ``glass_seed``, fixed per map) are
      glass: solid to robots, transparent to the laser.
    """

    dropout_probability: float = spec_field(0.0, Real(0.0, 1.0))  # [-] per beam and scan
    dead_sector_width_rad: float = spec_field(0.0, Real(0.0, 2.0 * math.pi))  # [rad]
    dead_sector_center_rad: float = spec_field(0.0, Real(-math.pi, math.pi))  # [rad] sensor frame
    spurious_probability: float = spec_field(0.0, Real(0.0, 1.0))  # [-] per beam and scan
    # [m] (EnvConfig keeps it beyond LaserSpec.min_range_m when spurious returns are on)
    spurious_max_range_m: float = spec_field(2.0, Real(0.0, 1000.0, lo_open=True))
    glass_fraction: float = spec_field(0.0, Real(0.0, 1.0))  # [-] of the map's wall runs
    glass_seed: int = spec_field(0, Integer(0, 2**63 - 1))

    def __post_init__(self) -> None:
        v.check_fields(self)

    @property
    def per_beam(self) -> bool:
        """Whether scans need per-beam random draws."""
        return self.dropout_probability > 0.0 or self.spurious_probability > 0.0

    @property
    def active(self) -> bool:
        return self.per_beam or self.dead_sector_width_rad > 0.0


@dataclass(frozen=True)
class PeopleSpec:
    """Pedestrians walking the corridors: discs the lasers see and the robots can hit.

    Each person walks at ``speed_mps`` in straight lines between random free points near the
    leader's route (so they cross and walk along the platoon's corridors), pausing ``pause_s`` on
    average at each; a person who has a robot within ``keep_clear_m`` ahead of them waits (people
    do not walk into robots; robots that drive into people collide).
    """

    count: int = spec_field(0, Integer(0, MAX_PEOPLE))
    speed_mps: float = spec_field(1.0, Real(0.0, 5.0, lo_open=True))  # [m/s]
    radius_m: float = spec_field(0.25, Real(0.05, 1.0))  # [m] body disc
    pause_s: float = spec_field(2.0, Real(0.0, 600.0))  # [s] mean pause at a waypoint
    keep_clear_m: float = spec_field(0.5, Real(0.0, 10.0))  # [m] a person waits while a robot is this close in front
    spread_m: float = spec_field(3.0, Real(0.0, 50.0))  # [m] waypoints lie within this distance of the route

    def __post_init__(self) -> None:
        v.check_fields(self)


@dataclass(frozen=True)
class Kidnapping:
    """At ``time_s`` robot ``robot`` (0 the leader, ``k`` follower ``k``) is picked up and set down
    ``(dx_m, dy_m)`` away (map frame) and turned by ``dtheta_rad``: its true pose jumps, its
    odometry does not. If the new footprint overlaps a wall or a robot the displacement is
    shortened until it does not. ``robot`` must exist in the platoon (checked by EnvConfig when it
    gives ``n_followers``, else against the scenario's platoon when the env is built)."""

    time_s: float = spec_field(domain=Real(0.0, MAX_KIDNAP_TIME_S))  # [s]
    robot: int = spec_field(1, Integer(0, MAX_KIDNAP_ROBOT))
    dx_m: float = spec_field(0.0, Real(-100.0, 100.0))  # [m]
    dy_m: float = spec_field(0.0, Real(-100.0, 100.0))  # [m]
    dtheta_rad: float = spec_field(0.0, Real(-math.pi, math.pi))  # [rad]

    def __post_init__(self) -> None:
        v.check_fields(self)


def check_kidnapped_robots(kidnappings: tuple[Kidnapping, ...], n_followers: int, platoon: str = "") -> None:
    """Raise :class:`ConfigError` naming the first of ``kidnappings`` whose robot is not in a platoon
    of ``n_followers`` followers (robots 0 .. n_followers; ``platoon`` says where that size comes from)."""
    for k, kid in enumerate(kidnappings):
        if kid.robot > n_followers:
            raise ConfigError(f"EnvConfig.kidnappings[{k}].robot must be in [0, {n_followers}] (0 = the leader"
                              f"{'; ' + platoon if platoon else ''}), got {kid.robot!r}")
