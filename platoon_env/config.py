"""Frozen, validated specifications of every part of the system.

Each dataclass checks its fields in ``__post_init__`` and raises
:class:`platoon_env._validate.ConfigError` (a ``ValueError``) naming the field and the value.
Units are SI and are carried in the field names (``_m``, ``_s``, ``_mps``, ``_rad``...).
Change a field with :func:`dataclasses.replace`::

    cfg = EnvConfig(localization="slam", laser=replace(LaserSpec(), range_noise_std_m=0.02))
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from platoon_env import _validate as v
from platoon_env._validate import ConfigError
from platoon_env.faults import Kidnapping, LaserFaults, MotionNoise, PeopleSpec, SafetySpec
from platoon_env.slam.config import SlamConfig

__all__ = [
    "ConfigError",
    "RobotSpec",
    "LaserSpec",
    "OdometryNoise",
    "CommsSpec",
    "ControllerGains",
    "PathConfig",
    "RewardConfig",
    "ObservationConfig",
    "EnvConfig",
    "SlamConfig",
    "MotionNoise",
    "LaserFaults",
    "PeopleSpec",
    "Kidnapping",
    "SafetySpec",
    "LOCALIZATION_MODES",
    "replace",
]

LOCALIZATION_MODES = ("ground_truth", "odometry", "slam")
MAX_LATENCY_SCANS = 1000  # [scan periods] the channel keeps this many messages in flight at most
MAX_CYCLES = 1_000_000  # largest EnvConfig.max_cycles (see EnvConfig.__post_init__)
MIN_FOV_RAD = math.radians(1.0)  # [rad] narrowest laser field of view
MIN_BEAM_STEP_RAD = 1e-4  # [rad] finest angular step between beams (0.006 deg; real scanners: 0.1-1 deg)
MAX_RANGE_NOISE_M = 1.0  # [m] largest range noise std (real scanners: 1-3 cm)
MAX_MOUNT_OFFSET_M = 2.0  # [m] largest |LaserSpec.mount_x_m| (EnvConfig also keeps it within the robot)
MAX_ROBOT_RADIUS_M = 2.0  # [m] largest RobotSpec.radius_m (EnvConfig also checks it against the map)


@dataclass(frozen=True)
class RobotSpec:
    """A differential-drive robot with two independently driven wheels.

    The footprint is a disc of ``radius_m``; the same disc is used for collisions and is what
    other robots' laser beams hit.
    """

    radius_m: float = 0.25  # [m] footprint (collision and laser occlusion)
    track_width_m: float = 0.40  # [m] distance between the two wheel contact points
    wheel_radius_m: float = 0.075  # [m]
    max_speed_mps: float = 0.5  # [m/s] |v| limit of the body
    max_yaw_rate_radps: float = 1.5  # [rad/s] |omega| limit of the body
    max_wheel_speed_mps: float = 0.6  # [m/s] rim speed limit of each wheel
    max_accel_mps2: float = 0.5  # [m/s^2] |dv/dt| limit
    max_yaw_accel_radps2: float = 3.0  # [rad/s^2] |domega/dt| limit

    def __post_init__(self) -> None:
        for f in fields(self):
            v.positive("RobotSpec", f.name, getattr(self, f.name))
        v.in_range("RobotSpec", "radius_m", self.radius_m, 0.0, MAX_ROBOT_RADIUS_M, lo_open=True)
        if self.track_width_m > 2.0 * self.radius_m:
            raise ConfigError(
                f"RobotSpec.track_width_m must fit in the footprint (<= 2*radius_m = {2 * self.radius_m}),"
                f" got {self.track_width_m!r}")


@dataclass(frozen=True)
class LaserSpec:
    """Forward-looking 2-D laser range sensor (LRS), as in the paper: 270 deg field of view.

    Beam ``k`` points at ``-fov/2 + k * fov/(n_beams-1)`` in the sensor frame (0 = straight ahead,
    counter-clockwise positive). A beam that hits nothing within ``max_range_m`` reads exactly
    ``max_range_m`` (a no-return).
    """

    fov_rad: float = math.radians(270.0)  # [rad]
    n_beams: int = 1081  # 0.25 deg spacing over 270 deg
    max_range_m: float = 30.0  # [m]
    min_range_m: float = 0.02  # [m] returns closer than this are dropped (read as no-return)
    range_noise_std_m: float = 0.01  # [m] Gaussian range noise on returns
    mount_x_m: float = 0.12  # [m] sensor ahead of the robot centre, on the heading axis

    def __post_init__(self) -> None:
        # a real scanner spans at least a degree; below that (1e-12 rad) every beam is one beam
        v.in_range("LaserSpec", "fov_rad", self.fov_rad, MIN_FOV_RAD, 2 * math.pi)
        v.positive_int("LaserSpec", "n_beams", self.n_beams, minimum=2)
        v.positive("LaserSpec", "max_range_m", self.max_range_m)
        # upper bounds no real scanner reaches (every beam is cast every scan for every robot)
        if self.n_beams > 10_000:
            raise ConfigError(f"LaserSpec.n_beams must be <= 10000, got {self.n_beams!r}")
        if self.max_range_m > 1000.0:
            raise ConfigError(f"LaserSpec.max_range_m must be <= 1000 m, got {self.max_range_m!r}")
        v.non_negative("LaserSpec", "min_range_m", self.min_range_m)
        if self.min_range_m >= self.max_range_m:
            raise ConfigError(f"LaserSpec.min_range_m must be < max_range_m, got {self.min_range_m!r}")
        if self.fov_rad / (self.n_beams - 1) < MIN_BEAM_STEP_RAD:
            raise ConfigError(f"LaserSpec.n_beams must space the beams >= {MIN_BEAM_STEP_RAD} rad apart over "
                              f"fov_rad ({self.fov_rad}), got {self.n_beams!r}")
        v.in_range("LaserSpec", "range_noise_std_m", self.range_noise_std_m, 0.0, MAX_RANGE_NOISE_M)
        # the sensor sits on the robot (EnvConfig checks it against the robot's radius)
        v.in_range("LaserSpec", "mount_x_m", self.mount_x_m, -MAX_MOUNT_OFFSET_M, MAX_MOUNT_OFFSET_M)

    @property
    def beam_angles_rad(self) -> np.ndarray:
        """Beam directions in the sensor frame [rad], shape ``(n_beams,)``, float64."""
        return np.linspace(-self.fov_rad / 2.0, self.fov_rad / 2.0, self.n_beams)


@dataclass(frozen=True)
class OdometryNoise:
    """Wheel-encoder odometry errors.

    Over a wheel travel ``ds`` the encoder reports ``(1 + scale_error) * ds + e`` with
    ``e ~ N(0, wheel_noise_var_per_m * |ds|)``: the variance of the random part grows linearly with
    the distance the wheel rolled (independent of how the motion is sliced into sub-steps). The
    ``*_scale_error`` fractions model a systematic wheel-radius error (e.g. 0.004 = the wheel is
    0.4 % larger than the odometry assumes), which makes dead reckoning drift without bound.
    """

    wheel_noise_var_per_m: float = 1.0e-4  # [m^2/m] => std 1 cm after 1 m of wheel travel
    left_scale_error: float = 0.004  # [-] systematic wheel-radius error, left wheel
    right_scale_error: float = -0.002  # [-] systematic wheel-radius error, right wheel

    def __post_init__(self) -> None:
        v.non_negative("OdometryNoise", "wheel_noise_var_per_m", self.wheel_noise_var_per_m)
        v.in_range("OdometryNoise", "left_scale_error", self.left_scale_error, -0.5, 0.5)
        v.in_range("OdometryNoise", "right_scale_error", self.right_scale_error, -0.5, 0.5)


@dataclass(frozen=True)
class CommsSpec:
    """The leader's wireless broadcast channel (scan + odometry + velocity every scan period).

    Every follower has its own link to the leader. A message reaches a follower after
    ``latency_scans`` scan periods unless its copy is lost on that link:

    - **independent loss**: each copy with probability ``loss_probability`` (up to 1: nothing arrives);
    - **bursty loss** (``p_good_to_bad > 0``): a two-state Gilbert-Elliott chain per link, stepped
      once per scan period — good to bad with ``p_good_to_bad``, bad to good with ``p_bad_to_good``
      (a burst lasts ``1 / p_bad_to_good`` scans on average) — losing copies with
      ``loss_probability`` in the good state and ``burst_loss_probability`` in the bad one;
    - **outages**: ``(start_s, duration_s)`` windows in which every message sent is lost;
    - **relay** (a mesh): follower ``k`` forwards the leader message it received to follower
      ``k + 1`` over a link with the same loss model, so a copy lost on the direct link can still
      arrive through the platoon.
    """

    loss_probability: float = 0.0  # [-] each copy is dropped with this probability (good state)
    latency_scans: int = 0  # [scan periods] delivery delay
    p_good_to_bad: float = 0.0  # [-] per scan period and link: a burst of losses starts (0: no bursts)
    p_bad_to_good: float = 0.25  # [-] per scan period and link: the burst ends
    burst_loss_probability: float = 1.0  # [-] loss probability of a copy during a burst
    outages: tuple[tuple[float, float], ...] = ()  # [s] (start, duration) windows with no delivery
    relay: bool = False  # followers forward the leader's messages down the platoon

    def __post_init__(self) -> None:
        o = "CommsSpec"
        v.in_range(o, "loss_probability", self.loss_probability, 0.0, 1.0)
        if isinstance(self.latency_scans, bool) or not isinstance(self.latency_scans, int) \
                or not 0 <= self.latency_scans <= MAX_LATENCY_SCANS:
            raise ConfigError(f"{o}.latency_scans must be an integer in [0, {MAX_LATENCY_SCANS}], got "
                              f"{self.latency_scans!r}")
        v.in_range(o, "p_good_to_bad", self.p_good_to_bad, 0.0, 1.0)
        v.in_range(o, "p_bad_to_good", self.p_bad_to_good, 0.0, 1.0, lo_open=True)
        v.in_range(o, "burst_loss_probability", self.burst_loss_probability, 0.0, 1.0)
        try:
            windows = tuple((float(a), float(b)) for a, b in self.outages)
        except (TypeError, ValueError):
            raise ConfigError(f"{o}.outages must be (start_s, duration_s) pairs, got {self.outages!r}") from None
        for k, (start, dur) in enumerate(windows):
            v.non_negative(o, f"outages[{k}].start_s", start)
            v.non_negative(o, f"outages[{k}].duration_s", dur)
        object.__setattr__(self, "outages", windows)
        v.boolean(o, "relay", self.relay)

    @property
    def bursty(self) -> bool:
        return self.p_good_to_bad > 0.0

    def in_outage(self, t_s: float) -> bool:
        """Whether a message sent at ``t_s`` falls in an outage."""
        return any(start <= t_s < start + dur for start, dur in self.outages)


@dataclass(frozen=True)
class ControllerGains:
    """Gains of the paper's tracking law, eq. (8), and gap law, eq. (9).

    In arc length ``s`` the linearised lateral error obeys ``y'' + K2 y' + K1 y = 0``, so
    ``sqrt(K1)`` is a spatial natural frequency [1/m] and ``K2 / (2 sqrt(K1))`` the damping ratio.
    The gap error ``e`` obeys ``e'' + K3 e' + K4 e = 0`` in time.
    """

    k1_per_m2: float = 4.0  # [1/m^2] lateral error gain (spatial natural frequency 2 /m)
    k2_per_m: float = 3.2  # [1/m] heading error gain (damping ratio 0.8)
    k3_per_s: float = 1.2  # [1/s] gap proportional gain
    k4_per_s2: float = 0.3  # [1/s^2] gap integral gain (damping ratio 1.1)
    integral_limit_m_s: float = 2.0  # [m*s] anti-windup clamp on the gap-error integral

    def __post_init__(self) -> None:
        for f in fields(self):
            v.non_negative("ControllerGains", f.name, getattr(self, f.name))


@dataclass(frozen=True)
class PathConfig:
    """Target-path generation from the leader's track (paper §4.1)."""

    knot_spacing_m: float = 0.4  # [m] arc length between selected knots
    smoothing_std_m: float = 0.02  # [m] expected knot noise; spline smoothing s = n_knots * std^2
    sample_spacing_m: float = 0.05  # [m] resolution of the sampled target path
    behind_m: float = 1.5  # [m] track kept behind the follower's projection when selecting knots
    max_curvature_per_m: float = 5.0  # [1/m] curvature clamp of the sampled target path

    def __post_init__(self) -> None:
        v.positive("PathConfig", "knot_spacing_m", self.knot_spacing_m)
        v.non_negative("PathConfig", "smoothing_std_m", self.smoothing_std_m)
        v.positive("PathConfig", "sample_spacing_m", self.sample_spacing_m)
        v.positive("PathConfig", "behind_m", self.behind_m)
        v.positive("PathConfig", "max_curvature_per_m", self.max_curvature_per_m)
        if self.sample_spacing_m > self.knot_spacing_m:
            raise ConfigError(
                f"PathConfig.sample_spacing_m must be <= knot_spacing_m ({self.knot_spacing_m}),"
                f" got {self.sample_spacing_m!r}")
        # lower/upper bounds: the target path holds (track length / spacing) points; 1 mm samples and
        # 1 cm knots are far below the robots' 0.25 m footprint
        if self.sample_spacing_m < 1e-3:
            raise ConfigError(f"PathConfig.sample_spacing_m must be >= 0.001 m, got {self.sample_spacing_m!r}")
        if not 0.01 <= self.knot_spacing_m <= 100.0:
            raise ConfigError(f"PathConfig.knot_spacing_m must be in [0.01, 100] m, got {self.knot_spacing_m!r}")
        if self.behind_m > 1000.0:
            raise ConfigError(f"PathConfig.behind_m must be <= 1000 m, got {self.behind_m!r}")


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


@dataclass(frozen=True)
class EnvConfig:
    """Everything the environment needs. Keyword arguments of ``platoon_env.parallel_env`` are its
    fields; nested specs are passed as objects (``robot=RobotSpec(radius_m=0.3)``)."""

    scenario: str = "paper"  # name from platoon_env.scenarios.SCENARIOS
    n_followers: int | None = None  # None: the scenario's default (2 in the paper)
    localization: str = "ground_truth"  # "ground_truth" | "odometry" | "slam"
    control_period_s: float = 0.1  # [s] one env step
    scan_period_s: float = 0.3  # [s] laser scan and leader broadcast period (paper: 0.3 s)
    physics_substeps: int = 5  # integration sub-steps per control period
    max_cycles: int | None = None  # None: until the end of the scenario
    robot: RobotSpec = field(default_factory=RobotSpec)
    laser: LaserSpec = field(default_factory=LaserSpec)
    odometry: OdometryNoise = field(default_factory=OdometryNoise)
    comms: CommsSpec = field(default_factory=CommsSpec)
    gains: ControllerGains = field(default_factory=ControllerGains)
    path: PathConfig = field(default_factory=PathConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    slam: SlamConfig = field(default_factory=SlamConfig)
    motion: MotionNoise = field(default_factory=MotionNoise)
    laser_faults: LaserFaults = field(default_factory=LaserFaults)
    people: PeopleSpec = field(default_factory=PeopleSpec)
    kidnappings: tuple[Kidnapping, ...] = ()
    safety: SafetySpec = field(default_factory=SafetySpec)

    def __post_init__(self) -> None:
        from platoon_env.scenarios import SCENARIOS  # local: scenarios imports config

        if not isinstance(self.scenario, str) or self.scenario not in SCENARIOS:
            raise ConfigError(f"EnvConfig.scenario must be one of {tuple(SCENARIOS)}, got {self.scenario!r}")
        if self.n_followers is not None:
            v.positive_int("EnvConfig", "n_followers", self.n_followers)
            if self.n_followers > 8:
                raise ConfigError(f"EnvConfig.n_followers must be <= 8, got {self.n_followers!r}")
        v.one_of("EnvConfig", "localization", self.localization, LOCALIZATION_MODES)
        v.positive("EnvConfig", "control_period_s", self.control_period_s)
        v.positive("EnvConfig", "scan_period_s", self.scan_period_s)
        ratio = self.scan_period_s / self.control_period_s
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigError(
                "EnvConfig.scan_period_s must be a whole multiple of control_period_s "
                f"({self.control_period_s}), got {self.scan_period_s!r}")
        v.positive_int("EnvConfig", "physics_substeps", self.physics_substeps)
        if self.max_cycles is not None:
            v.positive_int("EnvConfig", "max_cycles", self.max_cycles)
        # upper bounds: an episode is recorded step by step (experiment.run_episode); 1e6 steps of
        # 0.1 s are 28 h simulated, several times the longest scenario at the finest sensible period
        if self.max_cycles is not None and self.max_cycles > MAX_CYCLES:
            raise ConfigError(f"EnvConfig.max_cycles must be <= {MAX_CYCLES}, got {self.max_cycles!r}")
        if not 1e-3 <= self.control_period_s <= 10.0:
            raise ConfigError(f"EnvConfig.control_period_s must be in [0.001, 10] s, got {self.control_period_s!r}")
        if self.scan_period_s > 60.0:
            raise ConfigError(f"EnvConfig.scan_period_s must be <= 60 s, got {self.scan_period_s!r}")
        if self.physics_substeps > 1000:
            raise ConfigError(f"EnvConfig.physics_substeps must be <= 1000, got {self.physics_substeps!r}")
        for name, cls in (("robot", RobotSpec), ("laser", LaserSpec), ("odometry", OdometryNoise),
                          ("comms", CommsSpec), ("gains", ControllerGains), ("path", PathConfig),
                          ("reward", RewardConfig), ("observation", ObservationConfig),
                          ("slam", SlamConfig), ("motion", MotionNoise), ("laser_faults", LaserFaults),
                          ("people", PeopleSpec), ("safety", SafetySpec)):
            v.instance("EnvConfig", name, getattr(self, name), cls)
        try:
            kids = tuple(self.kidnappings)
        except TypeError:
            raise ConfigError(f"EnvConfig.kidnappings must be a tuple of Kidnapping, got "
                              f"{self.kidnappings!r}") from None
        for k, kid in enumerate(kids):
            v.instance("EnvConfig", f"kidnappings[{k}]", kid, Kidnapping)
        object.__setattr__(self, "kidnappings", kids)
        if abs(self.laser.mount_x_m) > self.robot.radius_m:
            raise ConfigError(f"LaserSpec.mount_x_m must put the sensor on the robot (|mount_x_m| <= "
                              f"RobotSpec.radius_m = {self.robot.radius_m}), got {self.laser.mount_x_m!r}")
        if self.observation.include_scan and self.observation.scan_sectors > self.laser.n_beams:
            raise ConfigError(f"ObservationConfig.scan_sectors must be <= LaserSpec.n_beams "
                              f"({self.laser.n_beams}), got {self.observation.scan_sectors!r}")

    @classmethod
    def v0(cls, **fields) -> EnvConfig:
        """This configuration with everything platoon_v0 (the per-world simulator before the
        batched core) did not have turned off, so its episodes are v0's: no actuation noise in the
        true motion, the v0 observation (no governor inputs, so the paper's controller does not
        govern its speed), the SLAM without its guard and without seeding the EM from the own first
        scan. ``tests/test_golden_v0.py`` replays v0's recorded episodes with it."""
        fields.setdefault("motion", MotionNoise.off())
        slam = fields.get("slam", SlamConfig())
        fields["slam"] = slam.replace(seed_own_scan=False, **{"guard.enabled": False})
        obs = fields.get("observation", ObservationConfig())
        fields["observation"] = replace(obs, safety=False)
        return cls(**fields)

    @property
    def steps_per_scan(self) -> int:
        return int(round(self.scan_period_s / self.control_period_s))
