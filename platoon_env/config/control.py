"""The paper's controller gains (eqs. 8, 9) and the target-path generation (section 4.1)."""

from __future__ import annotations

from dataclasses import dataclass, fields

from platoon_env.config import _validate as v
from platoon_env.config._validate import ConfigError

__all__ = ["ControllerGains", "PathConfig"]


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
