"""The leader's true track and each follower's true errors against it.

The *true* errors are measured against the leader's true track (its true position recorded every
control step), not against any follower's estimate:

- tracking error: ``|y - d1|`` where ``y`` is the follower's signed lateral distance from the
  leader's true track (positive = left) and ``d1`` the offset set-point;
- gap error: ``l - d2`` where ``l`` is the arc length along the leader's true track from the
  follower's projection on it to the leader's current position.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from platoon_env.control.path import project_polyline

__all__ = ["TrueLeaderTrack", "true_track_append", "true_track_seed", "true_track_seed_points", "true_track_errors",
           "prehistory_poses"]

_WINDOW = 400  # [samples] searched around the previous projection (loops cross themselves)


@njit(cache=True)
def true_track_append(xs, ys, ss, n, x, y):
    """Append ``(x, y)`` to the polyline ``xs, ys`` with arc lengths ``ss`` holding ``n`` points,
    unless it is within 1e-9 m (L1) of the last one; returns the new count. The arrays must have
    room."""
    if n and abs(x - xs[n - 1]) + abs(y - ys[n - 1]) < 1e-9:
        return n
    xs[n] = x
    ys[n] = y
    ss[n] = 0.0 if n == 0 else ss[n - 1] + math.hypot(x - xs[n - 1], y - ys[n - 1])
    return n + 1


@njit(cache=True)
def true_track_seed_points(xs, ys, ss, px, py):
    """Start the polyline with the points ``(px, py)`` (oldest first); returns the count."""
    n = 0
    for k in range(px.shape[0]):
        n = true_track_append(xs, ys, ss, n, px[k], py[k])
    return n


def prehistory_poses(route, start_s_m: float, length_m: float, spacing_m: float) -> np.ndarray:
    """The leader's path behind its start, ``(n, 3)`` poses (x, y, heading) oldest first, a pose every
    ``spacing_m`` over ``length_m`` and ending at the start: along the route where it exists (so a
    long platoon lined up round a corner has the corner behind it), straight back along the route's
    first heading before the route's beginning."""
    n_back = max(int(math.ceil(length_m / spacing_m)), 1)
    back = spacing_m * np.arange(n_back, -1, -1, dtype=np.float64)
    s = start_s_m - back
    on = s >= 0.0
    out = np.empty((back.size, 3))
    out[on, :2] = route.point_at(s[on])
    out[on, 2] = route.heading_at(s[on])
    if not on.all():
        x0, y0 = route.point_at(np.array([0.0]))[0]
        h0 = float(route.heading_at(np.array([0.0]))[0])
        before = -s[~on]
        out[~on, 0] = x0 - before * math.cos(h0)
        out[~on, 1] = y0 - before * math.sin(h0)
        out[~on, 2] = h0
    return out


@njit(cache=True)
def true_track_seed(xs, ys, ss, x, y, theta, length_m, spacing_m):
    """Start the polyline with a straight line of ``length_m`` ending at ``(x, y)`` along
    ``theta``, a point every ``spacing_m``; returns the count."""
    n_back = max(int(math.ceil(length_m / spacing_m)), 1)
    c = math.cos(theta)
    s = math.sin(theta)
    n = 0
    for k in range(n_back, 0, -1):
        b = k * spacing_m
        n = true_track_append(xs, ys, ss, n, x - b * c, y - b * s)
    return true_track_append(xs, ys, ss, n, x, y)


@njit(cache=True)
def true_track_errors(xs, ys, ss, n, x, y, hint, d1_m, d2_m):
    """``(signed lateral y [m], tracking error |y - d1| [m], gap error l - d2 [m], new hint)`` of the
    point ``(x, y)`` against the polyline's first ``n`` points, searching ``_WINDOW`` segments
    around ``hint``."""
    n_seg = n - 1
    i0 = max(0, min(hint, n_seg - 1) - _WINDOW)
    i1 = min(n_seg, hint + _WINDOW + 1)
    i, t, _ = project_polyline(xs, ys, x, y, i0, i1)
    ax = xs[i]
    ay = ys[i]
    dx = xs[i + 1] - ax
    dy = ys[i + 1] - ay
    ll = math.hypot(dx, dy)
    lateral = (-dy * (x - ax - t * dx) + dx * (y - ay - t * dy)) / max(ll, 1e-12)
    s = ss[i] + t * (ss[i + 1] - ss[i])
    gap = ss[n - 1] - s
    return lateral, abs(lateral - d1_m), gap - d2_m, i


class TrueLeaderTrack:
    """Polyline of the leader's true positions with cumulative arc length (one world; the batched
    simulator keeps the same arrays for every world and calls the same kernels)."""

    def __init__(self, capacity: int = 16384, arrays: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
                 count: np.ndarray | None = None, index: int = 0) -> None:
        if arrays is None:
            arrays = (np.zeros((1, capacity)), np.zeros((1, capacity)), np.zeros((1, capacity)))
            count = np.zeros(1, dtype=np.int64)
        self._arrays, self._count, self._index = arrays, count, index

    @property
    def n(self) -> int:
        return int(self._count[self._index])

    def _rows(self):
        e = self._index
        return self._arrays[0][e], self._arrays[1][e], self._arrays[2][e]

    def clear(self) -> None:
        self._count[self._index] = 0

    def _room(self, extra: int) -> None:
        xs = self._arrays[0]
        if self.n + extra > xs.shape[1]:
            if xs.shape[0] != 1:
                raise RuntimeError("a batched true track grows through its batch")
            cap = max(2 * xs.shape[1], self.n + extra)
            self._arrays = tuple(np.concatenate([a, np.zeros((1, cap - a.shape[1]))], axis=1) for a in self._arrays)

    def append(self, x: float, y: float) -> None:
        self._room(1)
        xs, ys, ss = self._rows()
        self._count[self._index] = true_track_append(xs, ys, ss, self.n, float(x), float(y))

    def seed_straight(self, pose: np.ndarray, length_m: float, spacing_m: float) -> None:
        """Start the track with a straight line of ``length_m`` [m] ending at ``pose``, points every
        ``spacing_m`` [m] (the truth behind the leader's start, as the localisers assume it)."""
        self._room(int(math.ceil(length_m / spacing_m)) + 2)
        xs, ys, ss = self._rows()
        self._count[self._index] = true_track_seed(xs, ys, ss, float(pose[0]), float(pose[1]), float(pose[2]),
                                                   float(length_m), float(spacing_m))

    @property
    def xy(self) -> np.ndarray:
        xs, ys, _ = self._rows()
        return np.column_stack([xs[: self.n], ys[: self.n]])

    @property
    def s_m(self) -> np.ndarray:
        return self._rows()[2][: self.n].copy()

    def errors(self, x: float, y: float, hint: int, d1_m: float, d2_m: float) -> tuple[float, float, float, int]:
        """``(signed lateral y [m], tracking error |y - d1| [m], gap error l - d2 [m], new hint)``."""
        xs, ys, ss = self._rows()
        lat, err, gap, i = true_track_errors(xs, ys, ss, self.n, float(x), float(y), int(hint), float(d1_m),
                                             float(d2_m))
        return float(lat), float(err), float(gap), int(i)
