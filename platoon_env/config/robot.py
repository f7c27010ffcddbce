"""The robots: a differential-drive body, its wheel odometry and its 2-D laser range sensor."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from platoon_env.config import _validate as v
from platoon_env.config._validate import ConfigError, Integer, Real, spec_field

__all__ = ["RobotSpec", "LaserSpec", "OdometryNoise", "MIN_FOV_RAD", "MIN_BEAM_STEP_RAD", "MAX_RANGE_NOISE_M",
           "MAX_MOUNT_OFFSET_M", "MAX_ROBOT_RADIUS_M", "MAX_WHEEL_NOISE_VAR_PER_M"]

MIN_FOV_RAD = math.radians(1.0)  # [rad] narrowest laser field of view
MIN_BEAM_STEP_RAD = 1e-4  # [rad] finest angular step between beams (0.006 deg; real scanners: 0.1-1 deg)
MAX_RANGE_NOISE_M = 1.0  # [m] largest range noise std (real scanners: 1-3 cm)
MAX_MOUNT_OFFSET_M = 2.0  # [m] largest |LaserSpec.mount_x_m| (EnvConfig also keeps it within the robot)
MAX_ROBOT_RADIUS_M = 2.0  # [m] largest RobotSpec.radius_m (the scenario check also fits it to the map)
MAX_WHEEL_NOISE_VAR_PER_M = 0.1  # [m^2/m] largest odometry noise: std 0.32 m after 1 m of wheel travel


@dataclass(frozen=True)
class RobotSpec:
    """A differential-drive robot with two independently driven wheels.

    The footprint is a disc of ``radius_m``; the same disc is used for collisions and is what
    other robots' laser beams hit. The bounds are those of wheeled indoor robots, with room to
    spare: up to 10 m/s, 20 rad/s, 20 m/s^2 and 100 rad/s^2.
    """

    radius_m: float = spec_field(0.25, Real(0.01, MAX_ROBOT_RADIUS_M))  # [m] footprint (collision, laser occlusion)
    track_width_m: float = spec_field(0.40, Real(0.01, 2 * MAX_ROBOT_RADIUS_M))  # [m] between the wheel contacts
    wheel_radius_m: float = spec_field(0.075, Real(0.005, 1.0))  # [m]
    max_speed_mps: float = spec_field(0.5, Real(0.0, 10.0, lo_open=True))  # [m/s] |v| limit of the body
    max_yaw_rate_radps: float = spec_field(1.5, Real(0.0, 20.0, lo_open=True))  # [rad/s] |omega| limit of the body
    max_wheel_speed_mps: float = spec_field(0.6, Real(0.0, 10.0, lo_open=True))  # [m/s] rim speed limit of each wheel
    max_accel_mps2: float = spec_field(0.5, Real(0.0, 20.0, lo_open=True))  # [m/s^2] |dv/dt| limit
    max_yaw_accel_radps2: float = spec_field(3.0, Real(0.0, 100.0, lo_open=True))  # [rad/s^2] |domega/dt| limit

    def __post_init__(self) -> None:
        v.check_fields(self)
        if self.track_width_m > 2.0 * self.radius_m:
            raise ConfigError(
                f"RobotSpec.track_width_m must fit in the footprint (<= 2*radius_m = {2 * self.radius_m}),"
                f" got {self.track_width_m!r}")


@dataclass(frozen=True)
class LaserSpec:
    """Forward-looking 2-D laser range sensor (LRS), as in the paper: 270 deg field of view.

    Beam ``k`` points at ``-fov/2 + k * fov/(n_beams-1)`` in the sensor frame (0 = straight ahead,
    counter-clockwise positive). A beam that hits nothing within ``max_range_m`` reads exactly
    ``max_range_m`` (a no-return). The bounds are beyond what real scanners do (every beam is cast
    every scan for every robot): at most 10000 beams and 1000 m of range.
    """

    fov_rad: float = spec_field(math.radians(270.0), Real(MIN_FOV_RAD, 2 * math.pi))  # [rad]
    n_beams: int = spec_field(1081, Integer(2, 10_000))  # 0.25 deg spacing over 270 deg
    max_range_m: float = spec_field(30.0, Real(0.1, 1000.0))  # [m]
    min_range_m: float = spec_field(0.02, Real(0.0, 1000.0, hi_open=True))  # [m] closer returns read as no-return
    range_noise_std_m: float = spec_field(0.01, Real(0.0, MAX_RANGE_NOISE_M))  # [m] Gaussian noise on returns
    # [m] sensor ahead of the robot centre on the heading axis (EnvConfig keeps it within the robot)
    mount_x_m: float = spec_field(0.12, Real(-MAX_MOUNT_OFFSET_M, MAX_MOUNT_OFFSET_M))

    def __post_init__(self) -> None:
        v.check_fields(self)
        if self.min_range_m >= self.max_range_m:
            raise ConfigError(f"LaserSpec.min_range_m must be < max_range_m ({self.max_range_m}), "
                              f"got {self.min_range_m!r}")
        # a real scanner spans at least a degree and resolves no finer than a few millidegrees
        if self.fov_rad / (self.n_beams - 1) < MIN_BEAM_STEP_RAD:
            raise ConfigError(f"LaserSpec.n_beams must space the beams >= {MIN_BEAM_STEP_RAD} rad apart over "
                              f"fov_rad ({self.fov_rad}), got {self.n_beams!r}")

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

    # [m^2/m] default: std 1 cm after 1 m of wheel travel
    wheel_noise_var_per_m: float = spec_field(1.0e-4, Real(0.0, MAX_WHEEL_NOISE_VAR_PER_M))
    left_scale_error: float = spec_field(0.004, Real(-0.5, 0.5))  # [-] systematic wheel-radius error, left wheel
    right_scale_error: float = spec_field(-0.002, Real(-0.5, 0.5))  # [-] systematic wheel-radius error, right wheel

    def __post_init__(self) -> None:
        v.check_fields(self)
