"""Measurement maps (LMM / FMM) of eq. (1)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from platoon_env.slam.config import SlamConfig
from platoon_env.slam.kernels import measurement_window
from platoon_env.slam.scan import ScanGeometry, ScanPoints

__all__ = ["MeasurementMap", "build_measurement_map", "effective_p_add"]


@dataclass(frozen=True, eq=False)
class MeasurementMap:
    """One scan on a ``window_cells x window_cells`` window of the EM grid (eq. 1).

    Attributes:
        row0, col0: global cell index of the window's cell ``(0, 0)`` (row 0 = smallest y).
        hits: ``(W, W)`` int32, number ``n`` of returns in each cell.
        free: ``(W, W)`` bool, a beam passed through the cell.
        config: the parameters (p_min, cap, cell size).
        p_add: the per-return increment of eq. (1) used for this scanner (see :func:`effective_p_add`).
    """

    row0: int
    col0: int
    hits: np.ndarray
    free: np.ndarray
    config: SlamConfig
    p_add: float

    @property
    def shape(self) -> tuple[int, int]:
        return self.hits.shape

    @property
    def probability(self) -> np.ndarray:
        """Eq. (1): ``0.5 + p_add·n`` (capped at ``p_hit_max``) where n > 0, ``p_min`` where a beam
        passed (n = 0 inside the sensed area), 0.5 elsewhere. ``(W, W)`` float64."""
        cfg = self.config
        p = np.full(self.hits.shape, 0.5)
        p[self.free] = cfg.maps.p_min
        hit = self.hits > 0
        p[hit] = np.minimum(0.5 + self.p_add * self.hits[hit], cfg.maps.p_hit_max)
        return p

    @property
    def binary(self) -> np.ndarray:
        """Eq. (3): ``b_M = [p_M > measurement_threshold]`` (the hit cells for the paper's 0.5)."""
        return self.probability > self.config.maps.measurement_threshold

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` [m] of the window."""
        r = self.config.cell_size_m
        h, w = self.hits.shape
        return (self.col0 * r, (self.col0 + w) * r, self.row0 * r, (self.row0 + h) * r)


def effective_p_add(config: SlamConfig, geometry: ScanGeometry | None) -> float:
    """p_add of eq. (1) for a scanner and grid (see :mod:`.config`), at most 0.5::

        p_add · (Δφ / p_add_beam_spacing_rad) · (p_add_cell_size_m / cell_size_m)

    Each factor is left out when its reference is 0 (or no geometry is given).
    """
    p = config.maps.p_add
    if geometry is not None and config.maps.p_add_beam_spacing_rad > 0.0 and geometry.beam_spacing_rad > 0.0:
        p *= geometry.beam_spacing_rad / config.maps.p_add_beam_spacing_rad
    if config.maps.p_add_cell_size_m > 0.0:
        p *= config.maps.p_add_cell_size_m / config.cell_size_m
    return min(0.5, p)


def build_measurement_map(points: ScanPoints, pose, config: SlamConfig,
                          p_add: float | None = None) -> MeasurementMap:
    """Eq. (1) map of a scan (already in the robot frame) taken at ``pose`` = (x, y, θ) [m, rad].

    The window is centred on the cell of ``pose``; hit cells come from the continuous transformed
    end points, free cells from compiled ray traversal (see :func:`kernels.measurement_window`).
    ``p_add`` overrides ``config.maps.p_add`` (the estimators pass :func:`effective_p_add`).
    """
    x, y, th = (float(v) for v in pose)
    row0, col0, hits, free = measurement_window(x, y, th, points.ray_end_xy_m, points.ray_is_hit,
                                                points.ray_free_frac, float(points.sensor_xy_m[0]),
                                                float(points.sensor_xy_m[1]), config.cell_size_m,
                                                config.window_cells)
    return MeasurementMap(int(row0), int(col0), hits, free, config,
                          float(config.maps.p_add if p_add is None else p_add))
