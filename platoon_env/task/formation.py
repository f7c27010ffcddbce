"""Formation schedules: the offset ``d1`` and gap ``d2`` of every follower over time (Table 1).

A schedule is a list of phases, each with a start time and per-follower targets. When a phase
begins, the set-point the followers are given does not jump: it moves towards the new targets at
a limited rate (``d1_rate_mps``, ``d2_rate_mps``), as a real platoon would be commanded, so that
nobody is asked to teleport sideways by a metre. A rate of ``inf`` gives plain steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from platoon_env.config._validate import ConfigError, non_negative

__all__ = ["FormationPhase", "FormationSchedule", "PAPER_TABLE_1", "paper_schedule", "column_schedule",
           "setpoints_kernel"]


@njit(cache=True)
def setpoints_kernel(starts, d1s, d2s, n_phases, d1_rate_mps, d2_rate_mps, t_s, out_d1, out_d2):
    """Rate-limited set-points at ``t_s`` of a schedule given as arrays — phase start times
    ``starts`` ``(P,)``, targets ``d1s``, ``d2s`` ``(P, F)``, the first ``n_phases`` used — written to
    ``out_d1``, ``out_d2`` ``(F,)``. Phase ``i`` moves the set-points from where phase ``i - 1`` left
    them towards its targets by at most ``rate * (min(t, end of phase) - start)``; an infinite
    rate is a step."""
    nf = out_d1.shape[0]
    for f in range(nf):
        out_d1[f] = d1s[0, f]
        out_d2[f] = d2s[0, f]
    for i in range(1, n_phases):
        start = starts[i]
        if t_s <= start:
            break
        end = starts[i + 1] if i + 1 < n_phases else math.inf
        dt = min(t_s, end) - start
        for f in range(nf):
            out_d1[f] = _ramp(out_d1[f], d1s[i, f], d1_rate_mps * dt)
            out_d2[f] = _ramp(out_d2[f], d2s[i, f], d2_rate_mps * dt)


@njit(cache=True, inline="always")
def _ramp(current, target, max_change):
    if math.isinf(max_change):
        return target
    return current + min(max(target - current, -max_change), max_change)


@dataclass(frozen=True)
class FormationPhase:
    """From ``start_s`` on, follower ``k`` is to keep offset ``d1_m[k]`` [m] (positive = left of
    the leader's track) and gap ``d2_m[k]`` [m] (arc length along the leader's track)."""

    start_s: float
    d1_m: tuple[float, ...]
    d2_m: tuple[float, ...]

    def __post_init__(self) -> None:
        non_negative("FormationPhase", "start_s", self.start_s)
        object.__setattr__(self, "d1_m", tuple(float(x) for x in self.d1_m))
        object.__setattr__(self, "d2_m", tuple(float(x) for x in self.d2_m))
        if len(self.d1_m) != len(self.d2_m) or not self.d1_m:
            raise ConfigError(f"FormationPhase.d1_m and d2_m need one entry per follower, got "
                              f"{self.d1_m!r} and {self.d2_m!r}")
        for k, d in enumerate(self.d1_m):
            if not math.isfinite(d):
                raise ConfigError(f"FormationPhase.d1_m[{k}] must be finite, got {d!r}")
        for k, d in enumerate(self.d2_m):
            if not math.isfinite(d) or d <= 0:
                raise ConfigError(f"FormationPhase.d2_m[{k}] must be a finite gap > 0, got {d!r}")


@dataclass(frozen=True)
class FormationSchedule:
    """Phases sorted by start time (the first starts at 0) and the set-point rate limits."""

    phases: tuple[FormationPhase, ...]
    d1_rate_mps: float = 0.1  # [m/s] how fast the offset set-point moves to a new value
    d2_rate_mps: float = 0.1  # [m/s] how fast the gap set-point moves to a new value
    _starts: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        phases = tuple(self.phases)
        if not phases:
            raise ConfigError("FormationSchedule.phases must not be empty")
        object.__setattr__(self, "phases", phases)
        if phases[0].start_s != 0.0:
            raise ConfigError(f"FormationSchedule.phases[0].start_s must be 0, got {phases[0].start_s!r}")
        n = len(phases[0].d1_m)
        for i, ph in enumerate(phases):
            if len(ph.d1_m) != n:
                raise ConfigError(f"FormationSchedule.phases[{i}] has {len(ph.d1_m)} followers, expected {n}")
            if i and ph.start_s <= phases[i - 1].start_s:
                raise ConfigError(f"FormationSchedule.phases[{i}].start_s must increase, got {ph.start_s!r}")
        for name in ("d1_rate_mps", "d2_rate_mps"):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, (int, float)) or not val > 0:
                raise ConfigError(f"FormationSchedule.{name} must be > 0 (inf for steps), got {val!r}")
        object.__setattr__(self, "_starts", np.array([p.start_s for p in phases]))

    @property
    def n_followers(self) -> int:
        return len(self.phases[0].d1_m)

    @property
    def change_times_s(self) -> tuple[float, ...]:
        """Start times of every phase after the first (the set-point changes)."""
        return tuple(p.start_s for p in self.phases[1:])

    def targets(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Table values ``(d1, d2)`` of the phase active at ``t_s`` (no ramp)."""
        i = int(np.searchsorted(self._starts, t_s, side="right") - 1)
        ph = self.phases[max(i, 0)]
        return np.array(ph.d1_m), np.array(ph.d2_m)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(starts (P,), d1 (P, F), d2 (P, F))`` float64: the phases as arrays (for the kernels)."""
        return (np.array([p.start_s for p in self.phases], dtype=np.float64),
                np.array([p.d1_m for p in self.phases], dtype=np.float64),
                np.array([p.d2_m for p in self.phases], dtype=np.float64))

    def setpoints(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Rate-limited set-points ``(d1, d2)`` [m] given to the followers at time ``t_s``
        (:func:`setpoints_kernel`)."""
        starts, d1s, d2s = self.arrays()
        d1 = np.empty(self.n_followers)
        d2 = np.empty(self.n_followers)
        setpoints_kernel(starts, d1s, d2s, len(self.phases), float(self.d1_rate_mps), float(self.d2_rate_mps),
                         float(t_s), d1, d2)
        return d1, d2

    def with_followers(self, n: int) -> "FormationSchedule":
        """The same schedule for ``n`` followers: extra followers continue the column behind the
        last one at that follower's spacing, with no offset."""
        if n == self.n_followers:
            return self
        phases = []
        for ph in self.phases:
            d1 = list(ph.d1_m[:n])
            d2 = list(ph.d2_m[:n])
            step = ph.d2_m[-1] - (ph.d2_m[-2] if len(ph.d2_m) > 1 else 0.0)
            step = step if step > 0.5 else 1.5
            while len(d2) < n:
                d2.append(d2[-1] + step)
                d1.append(0.0)
            phases.append(FormationPhase(ph.start_s, tuple(d1), tuple(d2)))
        return FormationSchedule(tuple(phases), self.d1_rate_mps, self.d2_rate_mps)


#: Table 1 of the paper: (start [s], (d1 follower 1, d1 follower 2), (d2 follower 1, d2 follower 2)).
PAPER_TABLE_1: tuple[tuple[float, tuple[float, float], tuple[float, float]], ...] = (
    (0.0, (0.0, 0.0), (1.5, 3.0)),
    (403.0, (0.0, 0.0), (2.0, 4.0)),
    (525.0, (0.0, 0.0), (1.5, 3.0)),
    (645.0, (1.0, -1.0), (1.5, 3.0)),
    (687.0, (1.0, -1.0), (2.0, 2.0)),
)
PAPER_DURATION_S = 722.0  # [s] end of Table 1


def paper_schedule(d1_rate_mps: float = 0.1, d2_rate_mps: float = 0.1) -> FormationSchedule:
    """Table 1 as a schedule (two followers)."""
    return FormationSchedule(tuple(FormationPhase(t, d1, d2) for t, d1, d2 in PAPER_TABLE_1),
                             d1_rate_mps, d2_rate_mps)


def column_schedule(n_followers: int, spacing_m: float = 1.5) -> FormationSchedule:
    """A single phase: followers in a column, ``spacing_m`` apart, no offset."""
    return FormationSchedule((FormationPhase(0.0, (0.0,) * n_followers,
                                             tuple(spacing_m * (k + 1) for k in range(n_followers))),))
