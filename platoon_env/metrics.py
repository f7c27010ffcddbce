"""True performance metrics: path-tracking, gap, localisation and safety.

The *true* errors are measured against the leader's true track (its true position recorded every
control step), not against any follower's estimate:

- tracking error: ``|y - d1|`` where ``y`` is the follower's signed lateral distance from the
  leader's true track (positive = left) and ``d1`` the offset set-point;
- gap error: ``l - d2`` where ``l`` is the arc length along the leader's true track from the
  follower's projection on it to the leader's current position.

Steady state leaves out ``exclude_s`` (20 s, as in the issue's acceptance criteria) after every
set-point change and after the start.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from platoon_env.control.path import project_polyline

__all__ = ["TrueLeaderTrack", "ErrorSummary", "summarize", "steady_state_mask", "STEADY_STATE_EXCLUDE_S"]

STEADY_STATE_EXCLUDE_S = 20.0  # [s] left out after each set-point change
_WINDOW = 400  # [samples] searched around the previous projection (loops cross themselves)


class TrueLeaderTrack:
    """Polyline of the leader's true positions with cumulative arc length."""

    def __init__(self, capacity: int = 16384) -> None:
        self._x = np.zeros(capacity)
        self._y = np.zeros(capacity)
        self._s = np.zeros(capacity)
        self.n = 0

    def clear(self) -> None:
        self.n = 0

    def append(self, x: float, y: float) -> None:
        if self.n and abs(x - self._x[self.n - 1]) + abs(y - self._y[self.n - 1]) < 1e-9:
            return
        if self.n == self._x.size:
            self._x = np.concatenate([self._x, np.zeros(self._x.size)])
            self._y = np.concatenate([self._y, np.zeros(self._y.size)])
            self._s = np.concatenate([self._s, np.zeros(self._s.size)])
        i = self.n
        self._x[i], self._y[i] = x, y
        self._s[i] = 0.0 if i == 0 else self._s[i - 1] + float(np.hypot(x - self._x[i - 1], y - self._y[i - 1]))
        self.n += 1

    def seed_straight(self, pose: np.ndarray, length_m: float, spacing_m: float) -> None:
        """Start the track with a straight line of ``length_m`` [m] ending at ``pose``, points every
        ``spacing_m`` [m] (the truth behind the leader's start, as the localisers assume it)."""
        self.clear()
        n = max(int(np.ceil(length_m / spacing_m)), 1)
        for b in np.arange(n, 0, -1) * spacing_m:
            self.append(pose[0] - b * np.cos(pose[2]), pose[1] - b * np.sin(pose[2]))
        self.append(float(pose[0]), float(pose[1]))

    @property
    def xy(self) -> np.ndarray:
        return np.column_stack([self._x[: self.n], self._y[: self.n]])

    def errors(self, x: float, y: float, hint: int, d1_m: float, d2_m: float) -> tuple[float, float, float, int]:
        """``(signed lateral y [m], tracking error |y - d1| [m], gap error l - d2 [m], new hint)``."""
        n_seg = self.n - 1
        i0 = max(0, min(hint, n_seg - 1) - _WINDOW)
        i1 = min(n_seg, hint + _WINDOW + 1)
        i, t, _ = project_polyline(self._x, self._y, x, y, i0, i1)
        ax, ay = self._x[i], self._y[i]
        dx, dy = self._x[i + 1] - ax, self._y[i + 1] - ay
        ll = float(np.hypot(dx, dy))
        lateral = (-dy * (x - ax - t * dx) + dx * (y - ay - t * dy)) / max(ll, 1e-12)
        s = self._s[i] + t * (self._s[i + 1] - self._s[i])
        gap = self._s[self.n - 1] - s
        return float(lateral), float(abs(lateral - d1_m)), float(gap - d2_m), int(i)


def steady_state_mask(times_s: np.ndarray, change_times_s, exclude_s: float = STEADY_STATE_EXCLUDE_S) -> np.ndarray:
    """True where ``times_s`` is not within ``exclude_s`` after the start or a set-point change."""
    t = np.asarray(times_s, dtype=float)
    mask = t >= exclude_s
    for c in change_times_s:
        mask &= ~((t >= c) & (t < c + exclude_s))
    return mask


@dataclass(frozen=True)
class ErrorSummary:
    """Max and RMS of an error signal [m]."""

    max: float
    rms: float

    @classmethod
    def of(cls, values: np.ndarray) -> "ErrorSummary":
        v = np.abs(np.asarray(values, dtype=float))
        if v.size == 0:
            return cls(float("nan"), float("nan"))
        return cls(float(v.max()), float(np.sqrt(np.mean(v * v))))

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def summarize(times_s: np.ndarray, values: np.ndarray, change_times_s) -> dict[str, dict[str, float]]:
    """``{"overall": {max, rms}, "steady_state": {max, rms}}`` of an error signal."""
    mask = steady_state_mask(times_s, change_times_s)
    return {"overall": ErrorSummary.of(values).as_dict(),
            "steady_state": ErrorSummary.of(np.asarray(values)[mask]).as_dict()}
