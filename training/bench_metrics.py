"""The benchmark's metrics: one value per follower-episode (NaN where undefined).

The paper's figures of merit are the true tracking error (lateral distance from the leader's true
track minus the offset) and the true gap error (gap along that track minus the set-point), each
as RMS and maximum, over the whole episode and over its steady state (the first
``STEADY_STATE_EXCLUDE_S`` after the start and after every set-point change left out). Beside
them: collisions, the minimum time to collision, the string gain, the own-pose error (non-zero
with odometry and SLAM), the time a follower stood still while its leader drove, and the return
(the condition's reward).

An episode's score for a metric is the mean over its followers' defined values (how
:func:`training.results.score_matrices` reads a run of ``results.json``, where the per-follower
values are kept).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from platoon_env.analysis.metrics import STEADY_STATE_EXCLUDE_S, ErrorSummary, steady_state_mask

__all__ = ["Metric", "METRICS", "METRIC_KEYS", "follower_metrics", "STOP_SPEED_MPS", "LEADER_MOVING_MPS"]

STOP_SPEED_MPS = 0.02  # [m/s] a follower slower than this stands
LEADER_MOVING_MPS = 0.05  # [m/s] ... while the leader is faster than this: it stopped and waits


@dataclass(frozen=True)
class Metric:
    """One metric: ``key`` (in results.json), table ``label``, ``unit``, its direction, and the
    statistic that aggregates it (``"iqm"``, or ``"mean"`` for a 0/1 rate)."""

    key: str
    label: str
    unit: str
    higher_is_better: bool
    statistic: str
    meaning: str


_M = Metric
METRICS: tuple[Metric, ...] = (
    _M("track_rms_ss_m", "tracking RMS (steady)", "m", False, "iqm", "RMS of the true tracking error, steady state"),
    _M("track_max_ss_m", "tracking max (steady)", "m", False, "iqm", "maximum true tracking error, steady state"),
    _M("gap_rms_ss_m", "gap RMS (steady)", "m", False, "iqm", "RMS of the true gap error, steady state"),
    _M("gap_max_ss_m", "gap max (steady)", "m", False, "iqm", "maximum |true gap error|, steady state"),
    _M("track_rms_m", "tracking RMS", "m", False, "iqm", "RMS of the true tracking error, whole episode"),
    _M("track_max_m", "tracking max", "m", False, "iqm", "maximum true tracking error, whole episode"),
    _M("gap_rms_m", "gap RMS", "m", False, "iqm", "RMS of the true gap error, whole episode"),
    _M("gap_max_m", "gap max", "m", False, "iqm", "maximum |true gap error|, whole episode"),
    _M("collision", "collisions", "-", False, "mean", "1 if the follower hit a wall, a robot or a person"),
    _M("min_ttc_s", "min time to collision", "s", True, "iqm",
       "minimum over the episode of the forward clearance on the follower's own latest scan / its odometry "
       "speed (999 s when never closing in): what the follower perceives, so laser faults that hide an obstacle "
       "ahead raise it"),
    _M("string_gain", "string gain", "-", False, "iqm",
       "steady gap RMS of follower k over that of follower k - 1 (<= 1: the error does not grow down the "
       "platoon; follower 1: undefined)"),
    _M("pose_rms_m", "own-pose error RMS", "m", False, "iqm", "RMS of the own position estimate's error"),
    _M("stopped_s", "time stopped", "s", False, "iqm",
       f"time the follower stood (true speed < {STOP_SPEED_MPS} m/s) while its leader drove "
       f"(> {LEADER_MOVING_MPS} m/s)"),
    _M("return", "return", "-", True, "iqm", "sum of the condition's reward"),
)
METRIC_KEYS = tuple(m.key for m in METRICS)


def _errors(values: np.ndarray, steady: np.ndarray) -> tuple[float, float, float, float]:
    """RMS and max overall, RMS and max in the steady state, of |values| (finite ones)."""
    finite = np.isfinite(values)
    overall, ss = ErrorSummary.of(values[finite]), ErrorSummary.of(values[finite & steady])
    return overall.rms, overall.max, ss.rms, ss.max


def follower_metrics(arrays) -> dict[str, np.ndarray]:
    """``{metric key: values (E, F)}`` of a :class:`training.rollout.EpisodeArrays` (NaN: undefined)."""
    f = arrays.fields
    _, e_n, f_n = arrays.stepped.shape
    out = {key: np.full((e_n, f_n), np.nan) for key in METRIC_KEYS}
    dt = arrays.control_period_s
    for e in range(e_n):
        for k in range(f_n):
            mask = arrays.stepped[:, e, k]
            t = f["time_s"][mask, e, k]
            steady = steady_state_mask(t, arrays.change_times_s[e], STEADY_STATE_EXCLUDE_S)
            track = _errors(f["tracking_error_m"][mask, e, k], steady)
            gap = _errors(f["gap_error_m"][mask, e, k], steady)
            for j, name in enumerate(("rms_m", "max_m", "rms_ss_m", "max_ss_m")):
                out[f"track_{name}"][e, k] = track[j]
                out[f"gap_{name}"][e, k] = gap[j]
            out["collision"][e, k] = float(np.any(f["collided"][mask, e, k] != 0.0))
            ttc = f["time_to_collision_s"][mask, e, k]
            ttc = ttc[np.isfinite(ttc)]
            out["min_ttc_s"][e, k] = float(ttc.min()) if ttc.size else np.nan
            pose = f["pose_error_m"][mask, e, k]
            out["pose_rms_m"][e, k] = ErrorSummary.of(pose[np.isfinite(pose)]).rms
            standing = (np.abs(f["speed_mps"][mask, e, k]) < STOP_SPEED_MPS) & \
                (arrays.leader_speed_mps[mask, e] > LEADER_MOVING_MPS)
            out["stopped_s"][e, k] = float(np.count_nonzero(standing)) * dt if mask.any() else np.nan
            out["return"][e, k] = float(arrays.returns[e, k])
        gaps = out["gap_rms_ss_m"][e]
        for k in range(1, f_n):
            prev, this = gaps[k - 1], gaps[k]
            ok = np.isfinite(prev) and np.isfinite(this) and prev > 0.0
            out["string_gain"][e, k] = this / prev if ok else np.nan
    return out
