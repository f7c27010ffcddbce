"""Frozen, validated specifications of every part of the system.

Each dataclass checks its fields in ``__post_init__`` and raises :class:`ConfigError` (a
``ValueError``) naming the field and the value. Units are SI and are carried in the field names
(``_m``, ``_s``, ``_mps``, ``_rad``...). Change a field with :func:`dataclasses.replace`::

    cfg = EnvConfig(localization="slam", laser=replace(LaserSpec(), range_noise_std_m=0.02))

========================  ===============================================================
module                    specs
========================  ===============================================================
:mod:`.env`               :class:`EnvConfig` (everything), the localisation modes
:mod:`.robot`             :class:`RobotSpec`, :class:`LaserSpec`, :class:`OdometryNoise`
:mod:`.comms`             :class:`CommsSpec` (the broadcast channel and its faults)
:mod:`.faults`            :class:`MotionNoise`, :class:`LaserFaults`, :class:`PeopleSpec`,
                          :class:`Kidnapping`
:mod:`.safety`            :class:`SafetySpec` (the speed governor)
:mod:`.control`           :class:`ControllerGains` (eqs. 8, 9), :class:`PathConfig` (section 4.1)
:mod:`.task`              :class:`RewardConfig`, :class:`ObservationConfig`
``platoon_env.slam``      :class:`SlamConfig` (the SLAM estimator)
========================  ===============================================================
"""

from __future__ import annotations

from dataclasses import replace

from platoon_env.config._validate import ConfigError
from platoon_env.config.comms import MAX_LATENCY_SCANS, CommsSpec
from platoon_env.config.control import ControllerGains, PathConfig
from platoon_env.config.env import LOCALIZATION_MODES, MAX_CYCLES, MAX_FOLLOWERS, EnvConfig
from platoon_env.config.faults import MAX_PEOPLE, Kidnapping, LaserFaults, MotionNoise, PeopleSpec
from platoon_env.config.robot import LaserSpec, OdometryNoise, RobotSpec
from platoon_env.config.safety import SafetySpec
from platoon_env.config.task import ObservationConfig, RewardConfig
from platoon_env.slam.config import SlamConfig

__all__ = [
    "ConfigError",
    "EnvConfig",
    "RobotSpec",
    "LaserSpec",
    "OdometryNoise",
    "CommsSpec",
    "ControllerGains",
    "PathConfig",
    "RewardConfig",
    "ObservationConfig",
    "SlamConfig",
    "MotionNoise",
    "LaserFaults",
    "PeopleSpec",
    "Kidnapping",
    "SafetySpec",
    "LOCALIZATION_MODES",
    "MAX_CYCLES",
    "MAX_FOLLOWERS",
    "MAX_LATENCY_SCANS",
    "MAX_PEOPLE",
    "replace",
]
