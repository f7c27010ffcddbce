"""The robots: a differential-drive body, its wheel odometry and its 2-D laser range sensor."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from platoon_env.config import _validate as v
from platoon_env.config._validate import ConfigError

__all__ = ["RobotSpec", "LaserSpec", "OdometryNoise", "MIN_FOV_RAD", "MIN_BEAM_STEP_RAD", "MAX_RANGE_NOISE_M",
           "MAX_MOUNT_OFFSET_M", "MAX_ROBOT_RADIUS_M"]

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
