"""The paper's controller gains (eqs. 8, 9) and the target-path generation (section 4.1)."""

from __future__ import annotations

from dataclasses import dataclass

from platoon_env.config import _validate as v
from platoon_env.config._validate import ConfigError, Real, spec_field

__all__ = ["ControllerGains", "PathConfig"]


@dataclass(frozen=True)
class ControllerGains:
    """Gains of the paper's tracking law, eq. (8), and gap law, eq. (9).

    In arc length ``s`` the linearised lateral error obeys ``y'' + K2 y' + K1 y = 0``, so
    ``sqrt(K1)`` is a spatial natural frequency [1/m] and ``K2 / (2 sqrt(K1))`` the damping ratio.
    The gap error ``e`` obeys ``e'' + K3 e' + K4 e = 0`` in time.
    """

    # [1/m^2] lateral error gain (spatial natural frequency 2 /m); at most 100 /m
    k1_per_m2: float = spec_field(4.0, Real(0.0, 1.0e4))
    k2_per_m: float = spec_field(3.2, Real(0.0, 1.0e3))  # [1/m] heading error gain (damping ratio 0.8)
    k3_per_s: float = spec_field(1.2, Real(0.0, 100.0))  # [1/s] gap proportional gain
    k4_per_s2: float = spec_field(0.3, Real(0.0, 100.0))  # [1/s^2] gap integral gain (damping ratio 1.1)
    integral_limit_m_s: float = spec_field(2.0, Real(0.0, 1.0e3))  # [m*s] anti-windup clamp on the gap-error integral

    def __post_init__(self) -> None:
        v.check_fields(self)


@dataclass(frozen=True)
class PathConfig:
    """Target-path generation from the leader's track (paper §4.1). The target path holds (track
    length / spacing) points; 1 mm samples and 1 cm knots are far below the robots' footprint."""

    knot_spacing_m: float = spec_field(0.4, Real(0.01, 100.0))  # [m] arc length between selected knots
    # [m] expected knot noise; spline smoothing s = n_knots * std^2
    smoothing_std_m: float = spec_field(0.02, Real(0.0, 10.0))
    # [m] resolution of the sampled target path (<= knot_spacing_m)
    sample_spacing_m: float = spec_field(0.05, Real(1.0e-3, 100.0))
    # [m] track kept behind the follower's projection when selecting knots
    behind_m: float = spec_field(1.5, Real(0.0, 1000.0, lo_open=True))
    # [1/m] curvature clamp of the sampled target path (1 mm radius at most)
    max_curvature_per_m: float = spec_field(5.0, Real(0.0, 1000.0, lo_open=True))

    def __post_init__(self) -> None:
        v.check_fields(self)
        if self.sample_spacing_m > self.knot_spacing_m:
            raise ConfigError(
                f"PathConfig.sample_spacing_m must be <= knot_spacing_m ({self.knot_spacing_m}),"
                f" got {self.sample_spacing_m!r}")
