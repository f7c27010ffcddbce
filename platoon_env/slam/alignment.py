"""Orientation of the EM grid: align the cell rows with the environment's walls.

Binary correlation on a square grid (eqs. 2-5) scores a wall higher when it runs along a row of
cells (its returns fill fewer distinct cells), so a map whose walls are oblique to the grid is
slowly rotated towards the grid axes as it is built. Orienting the grid along the dominant wall
direction of the first scan turns that attraction into a restoring force towards the true heading.
For environments that are already axis-aligned the angle found is ~0.
"""

from __future__ import annotations

import math

import numpy as np

from platoon_env.slam._se2 import wrap
from platoon_env.util.geometry import transform_points

__all__ = ["dominant_orientation", "GridFrame"]


def dominant_orientation(points_xy_m: np.ndarray, max_gap_m: float = 0.3, min_strength: float = 0.25) -> float:
    """Dominant wall direction modulo 90° [rad] in ``(-π/4, π/4]`` of an ordered scan's returns.

    Direction ψ of the segments between every other return when they are closer than
    ``2 max_gap_m`` (same surface), folded modulo 90°. The mode of a length-weighted 1° histogram of
    4ψ (circularly smoothed) is refined by the weighted circular mean within ±6° of it, so clutter
    does not bias the estimate. Returns 0 when fewer than 10 segments qualify or the folded mean
    resultant length is below ``min_strength`` (no dominant direction).
    """
    p = np.asarray(points_xy_m, dtype=np.float64).reshape(-1, 2)
    if p.shape[0] < 3:
        return 0.0
    d = p[2:] - p[:-2]  # every other neighbour: less sensitive to range noise
    length = np.hypot(d[:, 0], d[:, 1])
    ok = (length > 1e-6) & (length < 2.0 * max_gap_m)
    if np.count_nonzero(ok) < 10:
        return 0.0
    a4 = 4.0 * np.arctan2(d[ok, 1], d[ok, 0])  # folded direction, any real value
    w = length[ok]
    if math.hypot(float(np.sum(w * np.cos(a4))), float(np.sum(w * np.sin(a4)))) < min_strength * float(np.sum(w)):
        return 0.0
    bins = np.mod(np.rint(np.degrees(a4) / 4.0), 90).astype(np.int64)  # 1° bins of the folded angle
    hist = np.bincount(bins, weights=w, minlength=90)
    smooth = hist + 0.5 * (np.roll(hist, 1) + np.roll(hist, -1))
    peak = math.radians(4.0 * float(np.argmax(smooth)))
    near = np.abs(np.angle(np.exp(1j * (a4 - peak)))) <= math.radians(24.0)  # ±6° after folding
    c = float(np.sum(w[near] * np.cos(a4[near])))
    s = float(np.sum(w[near] * np.sin(a4[near])))
    phi = 0.25 * math.atan2(s, c)
    return phi if phi > -math.pi / 4 else phi + math.pi / 2


class GridFrame:
    """The EM grid frame: the caller's frame rotated by ``yaw_rad`` about its origin, then shifted
    by ``-offset_m`` in both axes (so the grid lines, at integer multiples of the cell size in the
    grid frame, lie at ``offset_m + j * cell`` in the rotated frame; see ``SlamConfig.grid_offset_m``).

    ``to_grid`` maps caller poses into the grid frame, ``to_world`` maps them back; ``to_map`` maps
    them into the *map frame*: rotated, not shifted (the frame of ``EnvironmentalMap.extent_m``).
    """

    def __init__(self, yaw_rad: float = 0.0, offset_m: float = 0.0) -> None:
        self.yaw_rad = float(yaw_rad)
        self.offset_m = float(offset_m)
        self._c = math.cos(self.yaw_rad)
        self._s = math.sin(self.yaw_rad)

    def to_map(self, pose) -> np.ndarray:
        if self.yaw_rad == 0.0:
            return np.array(pose, dtype=np.float64)
        x, y, th = pose[0], pose[1], pose[2]
        return np.array([self._c * x + self._s * y, -self._s * x + self._c * y, wrap(th - self.yaw_rad)])

    def to_grid(self, pose) -> np.ndarray:
        p = self.to_map(pose)
        p[0] -= self.offset_m
        p[1] -= self.offset_m
        return p

    def to_world(self, pose) -> np.ndarray:
        x, y, th = pose[0] + self.offset_m, pose[1] + self.offset_m, pose[2]
        if self.yaw_rad == 0.0:
            return np.array([x, y, th], dtype=np.float64)
        return np.array([self._c * x - self._s * y, self._s * x + self._c * y, wrap(th + self.yaw_rad)])

    @classmethod
    def from_scan(cls, pose_world, hits_robot_xy_m: np.ndarray, max_gap_m: float,
                  offset_m: float = 0.0) -> GridFrame:
        """Frame whose axes follow the dominant wall direction of a scan taken at ``pose_world``."""
        pts = transform_points(np.asarray(pose_world, dtype=np.float64), hits_robot_xy_m)
        return cls(dominant_orientation(pts, max_gap_m), offset_m)
