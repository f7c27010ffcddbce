"""Episode summaries of the true errors (see :mod:`platoon_env.core.truth` for their definitions).

Steady state leaves out ``exclude_s`` (20 s, as in the issue's acceptance criteria) after every
set-point change and after the start.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["ErrorSummary", "summarize", "steady_state_mask", "STEADY_STATE_EXCLUDE_S"]

STEADY_STATE_EXCLUDE_S = 20.0  # [s] left out after each set-point change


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
