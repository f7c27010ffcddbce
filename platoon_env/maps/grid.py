"""The occupancy grid the simulator ray-casts against and the robots collide with."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from platoon_env.config._validate import ConfigError, positive
from platoon_env.maps.distance import distance_to_blocked_cells

__all__ = ["OccupancyMap"]


@dataclass(frozen=True, eq=False)
class OccupancyMap:
    """A 2-D occupancy grid in the map frame.

    Cell ``(i, j)`` (row ``i``, column ``j``) covers
    ``x ∈ [ox + j·res, ox + (j+1)·res)`` and ``y ∈ [oy + i·res, oy + (i+1)·res)``: row 0 is the
    *bottom* of the map (smallest y). This is the ROS ``nav_msgs/OccupancyGrid`` convention; PGM
    images store the top row first and are flipped on load and save (see :mod:`.ros`).

    Attributes:
        occupied: ``(H, W)`` bool, True where a static obstacle is.
        resolution_m: cell edge length [m].
        origin_xy_m: map-frame position [m] of the lower-left corner of cell ``(0, 0)``.
        unknown: optional ``(H, W)`` bool of cells whose state is unknown (ROS value -1). The
            simulator treats them as obstacles (beams stop there and robots cannot enter).
        name: a human-readable label.
    """

    occupied: np.ndarray
    resolution_m: float
    origin_xy_m: tuple[float, float] = (0.0, 0.0)
    unknown: np.ndarray | None = None
    name: str = ""
    _blocked: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        occ = np.asarray(self.occupied)
        if occ.ndim != 2 or occ.shape[0] < 1 or occ.shape[1] < 1:
            raise ConfigError(f"OccupancyMap.occupied must be a non-empty 2-D array, got shape {occ.shape}")
        occ = occ.astype(bool, copy=True)
        occ.setflags(write=False)
        object.__setattr__(self, "occupied", occ)
        positive("OccupancyMap", "resolution_m", self.resolution_m)
        object.__setattr__(self, "resolution_m", float(self.resolution_m))
        ox, oy = (float(v) for v in self.origin_xy_m)
        if not (np.isfinite(ox) and np.isfinite(oy)):
            raise ConfigError(f"OccupancyMap.origin_xy_m must be finite, got {self.origin_xy_m!r}")
        object.__setattr__(self, "origin_xy_m", (ox, oy))
        blocked = occ.copy()
        if self.unknown is not None:
            unk = np.asarray(self.unknown).astype(bool, copy=True)
            if unk.shape != occ.shape:
                raise ConfigError(
                    f"OccupancyMap.unknown must have the shape of occupied {occ.shape}, got {unk.shape}")
            unk.setflags(write=False)
            object.__setattr__(self, "unknown", unk)
            blocked |= unk
        blocked.setflags(write=False)
        object.__setattr__(self, "_blocked", blocked)

    # ------------------------------------------------------------------ geometry
    @property
    def shape(self) -> tuple[int, int]:
        return self.occupied.shape

    @property
    def blocked(self) -> np.ndarray:
        """Cells a beam stops at and a robot may not overlap: occupied or unknown."""
        return self._blocked

    @property
    def width_m(self) -> float:
        return self.shape[1] * self.resolution_m

    @property
    def height_m(self) -> float:
        return self.shape[0] * self.resolution_m

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` of the grid [m]."""
        ox, oy = self.origin_xy_m
        return (ox, ox + self.width_m, oy, oy + self.height_m)

    def world_to_cell(self, xy) -> np.ndarray:
        """Integer cell indices ``(..., 2)`` as ``(row, col)`` of map-frame points ``(..., 2)``."""
        xy = np.asarray(xy, dtype=float)
        ox, oy = self.origin_xy_m
        col = np.floor((xy[..., 0] - ox) / self.resolution_m).astype(np.int64)
        row = np.floor((xy[..., 1] - oy) / self.resolution_m).astype(np.int64)
        return np.stack([row, col], axis=-1)

    def cell_center(self, row, col) -> np.ndarray:
        ox, oy = self.origin_xy_m
        r = self.resolution_m
        return np.stack([ox + (np.asarray(col) + 0.5) * r, oy + (np.asarray(row) + 0.5) * r], axis=-1)

    def is_blocked(self, xy) -> np.ndarray:
        """True for points on a blocked cell or outside the grid."""
        rc = self.world_to_cell(xy)
        h, w = self.shape
        inside = (rc[..., 0] >= 0) & (rc[..., 0] < h) & (rc[..., 1] >= 0) & (rc[..., 1] < w)
        out = np.ones(rc.shape[:-1], dtype=bool)
        out[inside] = self._blocked[rc[..., 0][inside], rc[..., 1][inside]]
        return out

    @cached_property
    def free_distance_cells(self) -> np.ndarray:
        """Euclidean distance [cells], float32, from each cell centre to the nearest blocked cell
        centre (0 on blocked cells). Used by the ray caster to take safe long steps."""
        if not self._blocked.any():
            h, w = self.shape
            return np.full(self.shape, float(h + w), dtype=np.float32)
        d = distance_to_blocked_cells(self._blocked).astype(np.float32)
        d.setflags(write=False)
        return d

    def with_name(self, name: str) -> "OccupancyMap":
        return OccupancyMap(self.occupied, self.resolution_m, self.origin_xy_m, self.unknown, name)
