"""Geometry of a laser scanner as the SLAM estimator sees it, and the scan → points step.

A reading ``r`` of beam ``k`` is

* a **return** (a hit of eq. 1) if ``min_range_m < r < max_range_m``;
* a **no-return** if ``r >= max_range_m`` (``+inf`` included): the beam saw nothing, so the cells
  along it up to ``max_range_m`` may be marked free (``SlamConfig.maps.free_on_no_return``);
* **invalid** otherwise (NaN, negative, ``<= min_range_m``): ignored entirely.

The free part of each return's ray may be shortened near grazing incidence
(``SlamConfig.maps.free_surface_cells``, see :func:`platoon_env.slam.kernels.scan_to_points`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from platoon_env.config import _validate as v
from platoon_env.config._validate import ConfigError
from platoon_env.slam.config import SlamConfig
from platoon_env.slam.kernels import scan_hits as _scan_hits
from platoon_env.slam.kernels import scan_to_points

__all__ = ["ScanGeometry", "ScanPoints", "scan_points", "scan_hits"]


@dataclass(frozen=True, eq=False)
class ScanGeometry:
    """Beam directions, range limits and mounting of one laser scanner.

    Attributes:
        angles_rad: ``(n_beams,)`` beam directions in the sensor frame [rad] (0 = ahead, CCW +).
        max_range_m: readings ``>=`` this are no-returns [m].
        min_range_m: readings ``<=`` this are invalid [m].
        mount_xy_m: sensor position ``(x, y)`` in the robot frame [m] (x ahead).
        mount_yaw_rad: sensor heading in the robot frame [rad].
    """

    angles_rad: np.ndarray
    max_range_m: float
    min_range_m: float = 0.0
    mount_xy_m: tuple[float, float] = (0.0, 0.0)
    mount_yaw_rad: float = 0.0
    _cos: np.ndarray = field(init=False, repr=False)
    _sin: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        o = "ScanGeometry"
        a = np.asarray(self.angles_rad, dtype=np.float64)
        if a.ndim != 1 or a.size < 1 or not np.all(np.isfinite(a)):
            raise ConfigError(f"{o}.angles_rad must be a non-empty 1-D array of finite angles, "
                              f"got shape {a.shape}")
        a = a.copy()
        a.setflags(write=False)
        object.__setattr__(self, "angles_rad", a)
        v.positive(o, "max_range_m", self.max_range_m)
        v.non_negative(o, "min_range_m", self.min_range_m)
        if self.min_range_m >= self.max_range_m:
            raise ConfigError(f"{o}.min_range_m must be < max_range_m ({self.max_range_m}), "
                              f"got {self.min_range_m!r}")
        try:
            mx, my = self.mount_xy_m
        except (TypeError, ValueError):
            raise ConfigError(f"{o}.mount_xy_m must be an (x, y) pair, got {self.mount_xy_m!r}") from None
        object.__setattr__(self, "mount_xy_m", (v.finite(o, "mount_xy_m[0]", mx), v.finite(o, "mount_xy_m[1]", my)))
        object.__setattr__(self, "mount_yaw_rad", v.finite(o, "mount_yaw_rad", self.mount_yaw_rad))
        object.__setattr__(self, "max_range_m", float(self.max_range_m))
        object.__setattr__(self, "min_range_m", float(self.min_range_m))
        c = np.cos(a + self.mount_yaw_rad)
        s = np.sin(a + self.mount_yaw_rad)
        c.setflags(write=False)
        s.setflags(write=False)
        object.__setattr__(self, "_cos", c)
        object.__setattr__(self, "_sin", s)

    @classmethod
    def uniform(cls, n_beams: int, fov_rad: float, max_range_m: float, *, min_range_m: float = 0.0,
                mount_xy_m: tuple[float, float] = (0.0, 0.0), mount_yaw_rad: float = 0.0) -> ScanGeometry:
        """``n_beams`` beams evenly spread from ``-fov/2`` to ``+fov/2`` inclusive."""
        v.positive_int("ScanGeometry", "n_beams", n_beams, minimum=2)
        v.in_range("ScanGeometry", "fov_rad", fov_rad, 0.0, 2.0 * math.pi, lo_open=True)
        angles = np.linspace(-fov_rad / 2.0, fov_rad / 2.0, n_beams)
        return cls(angles, max_range_m, min_range_m, mount_xy_m, mount_yaw_rad)

    @property
    def beam_angles_rad(self) -> np.ndarray:
        """Alias of ``angles_rad``."""
        return self.angles_rad

    @property
    def mount_x_m(self) -> float:
        return self.mount_xy_m[0]

    @property
    def mount_y_m(self) -> float:
        return self.mount_xy_m[1]

    @property
    def n_beams(self) -> int:
        return int(self.angles_rad.shape[0])

    @property
    def beam_spacing_rad(self) -> float:
        """Median angular spacing of adjacent beams [rad] (0 for a single beam)."""
        if self.n_beams < 2:
            return 0.0
        return float(np.median(np.abs(np.diff(self.angles_rad))))

    @property
    def beam_cos(self) -> np.ndarray:
        """cos of each beam direction in the robot frame (mount yaw included)."""
        return self._cos

    @property
    def beam_sin(self) -> np.ndarray:
        """sin of each beam direction in the robot frame (mount yaw included)."""
        return self._sin

    def check_ranges(self, ranges_m, what: str = "ranges_m") -> np.ndarray:
        """``ranges_m`` as a contiguous float64 array; raises ValueError if its length is wrong."""
        r = np.ascontiguousarray(ranges_m, dtype=np.float64)
        if r.ndim != 1 or r.shape[0] != self.n_beams:
            raise ValueError(f"{what} must have shape ({self.n_beams},) to match the scan geometry, "
                             f"got {r.shape}")
        return r


@dataclass(frozen=True, eq=False)
class ScanPoints:
    """One scan converted to the robot frame.

    Attributes:
        hits_xy_m: ``(n_hits, 2)`` return end points in the robot frame [m].
        ray_end_xy_m: ``(n_rays, 2)`` end points [m] of the rays that carry free space (returns,
            then no-returns cut at max range if ``free_on_no_return``).
        ray_is_hit: ``(n_rays,)`` True where the ray ends in a return (its end cell is not free).
        ray_free_frac: ``(n_rays,)`` fraction of each sensor → end segment that is free space.
        sensor_xy_m: ``(2,)`` sensor position in the robot frame [m].
    """

    hits_xy_m: np.ndarray
    ray_end_xy_m: np.ndarray
    ray_is_hit: np.ndarray
    ray_free_frac: np.ndarray
    sensor_xy_m: np.ndarray

    @property
    def n_hits(self) -> int:
        return int(self.hits_xy_m.shape[0])


def scan_points(ranges_m, geometry: ScanGeometry, config: SlamConfig | None = None) -> ScanPoints:
    """Classify the readings (see the module docstring) and project them into the robot frame.

    ``config`` gives the free-space rules (``free_on_no_return``, ``free_margin_m``,
    ``free_surface_cells``; see :func:`platoon_env.slam.kernels.scan_to_points`); without it
    no-returns are free and returns are free up to the return.
    """
    r = geometry.check_ranges(ranges_m)
    if config is None:
        free_on_no_return, free_margin_m, surface_margin_m = True, 0.0, 0.0
    else:
        free_on_no_return = config.maps.free_on_no_return
        free_margin_m = config.maps.free_margin_m
        surface_margin_m = config.maps.free_surface_cells * config.cell_size_m
    rays, is_hit, frac, n_hits = scan_to_points(r, geometry.beam_cos, geometry.beam_sin, geometry.mount_x_m,
                                                geometry.mount_y_m, geometry.min_range_m,
                                                geometry.max_range_m, free_on_no_return,
                                                float(free_margin_m), float(surface_margin_m))
    return ScanPoints(rays[:n_hits], rays, is_hit, frac,
                      np.array([geometry.mount_x_m, geometry.mount_y_m], dtype=np.float64))


def scan_hits(ranges_m, geometry: ScanGeometry) -> np.ndarray:
    """Only the returns of a scan, ``(n_hits, 2)`` in the robot frame: ``scan_points(...).hits_xy_m``
    without tracing the free-space rays (what a scan that is matched but not merged needs)."""
    r = geometry.check_ranges(ranges_m)
    return _scan_hits(r, geometry.beam_cos, geometry.beam_sin, geometry.mount_x_m, geometry.mount_y_m,
                      geometry.min_range_m, geometry.max_range_m)
