"""The whole environment's configuration: :class:`EnvConfig`."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from platoon_env.config import _validate as v
from platoon_env.config._validate import ConfigError
from platoon_env.config.comms import CommsSpec
from platoon_env.config.control import ControllerGains, PathConfig
from platoon_env.config.faults import Kidnapping, LaserFaults, MotionNoise, PeopleSpec, check_kidnapped_robots
from platoon_env.config.robot import LaserSpec, OdometryNoise, RobotSpec
from platoon_env.config.safety import SafetySpec
from platoon_env.config.task import ObservationConfig, RewardConfig
from platoon_env.slam.config import SlamConfig

__all__ = ["EnvConfig", "LOCALIZATION_MODES", "MAX_CYCLES", "MAX_FOLLOWERS"]

LOCALIZATION_MODES = ("ground_truth", "odometry", "slam")
MAX_FOLLOWERS = 16  # largest platoon (followers besides the leader)
MAX_CYCLES = 1_000_000  # largest EnvConfig.max_cycles (see EnvConfig.__post_init__)


@dataclass(frozen=True)
class EnvConfig:
    """Everything the environment needs. Keyword arguments of ``platoon_env.parallel_env`` are its
    fields; nested specs are passed as objects (``robot=RobotSpec(radius_m=0.3)``)."""

    #: a scenario name (built-in, registered, an entry point, or "module:attr") or a
    #: :class:`platoon_env.task.scenarios.Scenario`
    scenario: Any = "paper"
    n_followers: int | None = None  # None: the scenario's default (2 in the paper)
    localization: str = "ground_truth"  # "ground_truth" | "odometry" | "slam"
    control_period_s: float = 0.1  # [s] one env step
    scan_period_s: float = 0.3  # [s] laser scan and leader broadcast period (paper: 0.3 s)
    physics_substeps: int = 5  # integration sub-steps per control period
    max_cycles: int | None = None  # None: until the end of the scenario
    robot: RobotSpec = field(default_factory=RobotSpec)  # every robot's, unless ``robots`` gives one per robot
    laser: LaserSpec = field(default_factory=LaserSpec)  # every robot's, unless ``lasers`` gives one per robot
    #: a heterogeneous platoon: one RobotSpec per robot, leader first (1 + n_followers); () = ``robot``
    robots: tuple[RobotSpec, ...] = ()
    #: one LaserSpec per robot, leader first (1 + n_followers); () = ``laser`` for every robot
    lasers: tuple[LaserSpec, ...] = ()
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
    #: what the followers observe, how they are rewarded and when episodes end: None (the default
    #: task), a :class:`platoon_env.task.Task` or an import path ``"module:attr"`` naming one
    task: Any = None

    def __post_init__(self) -> None:
        from platoon_env.task.scenarios import get_scenario  # local: scenarios imports config

        get_scenario(self.scenario)  # ConfigError naming the known ones when it is none of them
        if self.n_followers is not None:
            v.positive_int("EnvConfig", "n_followers", self.n_followers)
            if self.n_followers > MAX_FOLLOWERS:
                raise ConfigError(f"EnvConfig.n_followers must be <= {MAX_FOLLOWERS}, got {self.n_followers!r}")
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
        _check_task(self.task)
        self._check_per_robot()
        fewest = min(las.n_beams for las in (self.lasers or (self.laser,)))
        if self.observation.include_scan and self.observation.scan_sectors > fewest:
            raise ConfigError(f"ObservationConfig.scan_sectors must be <= the fewest LaserSpec.n_beams ({fewest}), "
                              f"got {self.observation.scan_sectors!r}")
        self._check_cross_fields()

    def _check_cross_fields(self) -> None:
        """Constraints between fields of different specs (those that need the built scenario are
        checked when the env is built: :func:`platoon_env.core.checks.check_scenario_fits`)."""
        if self.n_followers is not None:
            check_kidnapped_robots(self.kidnappings, self.n_followers, f"n_followers = {self.n_followers}")
        lf = self.laser_faults
        nearest = max(las.min_range_m for las in (self.lasers or (self.laser,)))
        if lf.spurious_probability > 0.0 and lf.spurious_max_range_m <= nearest:
            raise ConfigError(f"LaserFaults.spurious_max_range_m must be > LaserSpec.min_range_m ({nearest}) when "
                              f"spurious returns are on, got {lf.spurious_max_range_m!r}")
        weakest = min(r.max_accel_mps2 for r in (self.robots or (self.robot,)))
        if self.safety.brake_decel_mps2 > weakest:
            raise ConfigError(f"SafetySpec.brake_decel_mps2 must be <= RobotSpec.max_accel_mps2 ({weakest}): the "
                              f"governor plans stops the robot can make, got {self.safety.brake_decel_mps2!r}")

    def _check_per_robot(self) -> None:
        """``robots`` / ``lasers``: tuples of specs, one per robot when ``n_followers`` says how many;
        every robot's sensor sits on it."""
        for name, cls in (("robots", RobotSpec), ("lasers", LaserSpec)):
            try:
                specs = tuple(getattr(self, name))
            except TypeError:
                raise ConfigError(f"EnvConfig.{name} must be a tuple of {cls.__name__}, got "
                                  f"{getattr(self, name)!r}") from None
            for k, spec in enumerate(specs):
                v.instance("EnvConfig", f"{name}[{k}]", spec, cls)
            if specs and len(specs) < 2:
                raise ConfigError(f"EnvConfig.{name} must hold one spec per robot (the leader and every follower), "
                                  f"got {len(specs)}")
            if specs and self.n_followers is not None and len(specs) != 1 + self.n_followers:
                raise ConfigError(f"EnvConfig.{name} must hold 1 + n_followers = {1 + self.n_followers} specs, got "
                                  f"{len(specs)}")
            object.__setattr__(self, name, specs)
        n = max(len(self.robots), len(self.lasers), 1)
        if self.robots and self.lasers and len(self.robots) != len(self.lasers):
            raise ConfigError(f"EnvConfig.robots and lasers must have the same length, got {len(self.robots)} and "
                              f"{len(self.lasers)}")
        for k, (robot, laser) in enumerate(zip(self.robot_specs(n), self.laser_specs(n))):
            if abs(laser.mount_x_m) > robot.radius_m:
                where = "" if not (self.robots or self.lasers) else f" (robot {k})"
                raise ConfigError(f"LaserSpec.mount_x_m must put the sensor on the robot{where} (|mount_x_m| <= "
                                  f"RobotSpec.radius_m = {robot.radius_m}), got {laser.mount_x_m!r}")

    def robot_specs(self, n_robots: int) -> tuple[RobotSpec, ...]:
        """Each robot's spec (leader first) for a platoon of ``n_robots``."""
        return self._per_robot("robots", self.robots, self.robot, n_robots)

    def laser_specs(self, n_robots: int) -> tuple[LaserSpec, ...]:
        """Each robot's laser (leader first) for a platoon of ``n_robots``."""
        return self._per_robot("lasers", self.lasers, self.laser, n_robots)

    @staticmethod
    def _per_robot(name: str, specs: tuple, default: Any, n_robots: int) -> tuple:
        if not specs:
            return (default,) * n_robots
        if len(specs) != n_robots:
            raise ConfigError(f"EnvConfig.{name} holds {len(specs)} specs for a platoon of {n_robots} robots (the "
                              f"leader and {n_robots - 1} followers)")
        return specs

    @classmethod
    def v0(cls, **fields) -> EnvConfig:
        """This configuration with everything platoon_v0 (the per-world simulator before the
        batched core) did not have turned off, so its episodes are v0's: no actuation noise in the
        true motion, the v0 observation (no governor inputs, so the paper's controller does not
        govern its speed), the SLAM without its guard, without seeding the EM from the own first
        scan and without placing a late first leader message by odometry, no reliable start of the
        broadcast. ``tests/test_golden_v0.py`` replays v0's recorded episodes with it."""
        fields.setdefault("motion", MotionNoise.off())
        fields["comms"] = replace(fields.get("comms", CommsSpec()), reliable_start=False)
        slam = fields.get("slam", SlamConfig())
        fields["slam"] = slam.replace(seed_own_scan=False, leader_start_by_odometry=False, **{"guard.enabled": False})
        obs = fields.get("observation", ObservationConfig())
        fields["observation"] = replace(obs, safety=False)
        return cls(**fields)

    @property
    def steps_per_scan(self) -> int:
        return int(round(self.scan_period_s / self.control_period_s))


def _check_task(task: Any) -> None:
    """``EnvConfig.task`` is None, a task object (it has ``plan``), or an import path ``"module:attr"``
    that imports (the env resolves it to a :class:`platoon_env.task.Task`)."""
    if task is None or (not isinstance(task, str) and callable(getattr(task, "plan", None))):
        return
    if not isinstance(task, str):
        raise ConfigError(f"EnvConfig.task must be None, a platoon_env.task.Task or an import path 'module:attr', "
                          f"got {task!r}")
    v.import_object("EnvConfig.task", task)

