"""Aggregate statistics of benchmark scores with stratified-bootstrap confidence intervals.

The protocol of Agarwal et al., *Deep RL at the Edge of the Statistical Precipice* (the ``rliable``
package) and of the MARL evaluation protocol built on it (``marl-eval``). A score matrix holds one
algorithm's scores, shape ``(runs, tasks)``: row ``i`` is one independent run (a training seed),
column ``j`` one task (here: an evaluation condition), each entry a run's score on a task (usually
its mean over the evaluation episodes).

Point estimates (the definitions of ``rliable.metrics``):

- **IQM** (interquartile mean): the 25 % trimmed mean of all ``runs x tasks`` scores pooled
  (:func:`scipy.stats.trim_mean`; of ``0, 1, ..., 99`` it is 49.5);
- **mean** / **median**: of the per-task means over runs;
- **optimality gap** at threshold ``gamma``: how far the scores fall short of ``gamma`` on average,
  ``gamma - mean(min(x, gamma))`` (lower is better: ``mean(max(x, gamma)) - gamma``);
- **probability of improvement** ``P(X > Y)``: per task the Mann-Whitney probability that a run of
  ``X`` scores better than a run of ``Y`` (ties count one half), averaged over tasks;
- **performance profile**: the fraction of all ``runs x tasks`` scores better than ``tau``, over a
  grid of ``tau``.

Confidence intervals come from the **stratified bootstrap**: runs are resampled with replacement
within each task (each task's column independently; for ``P(X > Y)`` the runs of ``X`` and ``Y``
independently too), by :func:`scipy.stats.bootstrap` with every task's column passed as its own
sample. Default: the percentile interval (as ``rliable``), ``"basic"`` and ``"bca"`` on request.

**Direction.** Every function that compares scores takes ``higher_is_better`` (returns: True;
tracking and gap errors, collisions: False). With ``higher_is_better=False`` "better" means lower:
``P(X better than Y) = P(X < Y)``, the profile is the fraction of scores *below* ``tau``, and the
optimality gap measures the excess over ``gamma``. IQM, mean and median do not depend on it.

**Ragged tasks.** The ``*_columns`` variants take one score array per task instead of a matrix,
so tasks may hold different numbers of runs (a benchmark cell whose figure is undefined for some
episodes); the stratified bootstrap resamples each task's runs within it as before.

**Determinism.** Every interval takes ``rng``, a :class:`numpy.random.Generator` or an integer
seed; the same seed gives the same interval. Functions over several algorithms give the ``k``-th
algorithm the ``k``-th child of ``rng.spawn`` (dict order), so an algorithm's interval does not
depend on which other algorithms are in the dict.

(``rliable`` itself is not used: its bootstrap draws the resampling indices from NumPy's global
random state, ``np.random.choice``, whatever ``random_state`` it is given. The point estimators
here equal ``rliable.metrics``'; ``tests/test_stats.py`` checks this when ``rliable`` is installed.)

Bad input raises ``ValueError`` naming the argument and the value: NaN or infinite scores, a
matrix that is not 2-D, fewer than 2 runs for an interval, algorithms on different tasks.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.stats

__all__ = ["Interval", "Profile", "STATISTICS", "METHODS", "check_scores", "check_columns", "iqm", "mean", "median",
           "optimality_gap", "probability_of_improvement", "interval_estimate", "interval_estimate_columns",
           "aggregate_estimates", "probability_of_improvement_ci", "probability_of_improvement_columns",
           "performance_profile", "performance_profile_columns", "performance_profiles", "tau_grid"]

STATISTICS = ("iqm", "mean", "median", "optimality_gap")
METHODS = ("percentile", "basic", "bca")
DEFAULT_RESAMPLES = 10_000  # rliable uses 50,000 for aggregates, 2,000 for profiles
MAX_RESAMPLES = 10_000_000
_BATCH_ELEMENTS = 20_000_000  # resampled values held in memory at once (booleans of the comparisons)


@dataclass(frozen=True)
class Interval:
    """A point estimate and its confidence interval ``[low, high]`` (``confidence``, e.g. 0.95)."""

    point: float
    low: float
    high: float
    confidence: float

    def as_dict(self) -> dict[str, float]:
        return {"point": self.point, "low": self.low, "high": self.high, "confidence": self.confidence}


@dataclass(frozen=True)
class Profile:
    """A performance profile: ``fraction[k]`` of the scores are better than ``taus[k]``, with the
    pointwise confidence band ``[low[k], high[k]]``."""

    taus: np.ndarray
    fraction: np.ndarray
    low: np.ndarray
    high: np.ndarray
    higher_is_better: bool
    confidence: float


# ---------------------------------------------------------------------- input checks
def check_scores(scores, name: str = "scores", min_runs: int = 1) -> np.ndarray:
    """``scores`` as a float64 array of shape ``(runs, tasks)``; ValueError naming ``name`` if it
    is not 2-D, is empty, holds a NaN or an infinity, or has fewer than ``min_runs`` runs."""
    try:
        x = np.asarray(scores, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array of shape (runs, tasks), got {scores!r}") from None
    if x.ndim != 2 or x.shape[1] == 0:
        raise ValueError(f"{name} must have shape (runs, tasks) with at least one task, got shape {x.shape}"
                         + (" (one task: pass scores.reshape(-1, 1))" if x.ndim == 1 else ""))
    bad = np.argwhere(~np.isfinite(x))
    if bad.size:
        i, j = bad[0]
        raise ValueError(f"{name} must be finite, got {x[i, j]} at run {i}, task {j} "
                         f"({len(bad)} non-finite value(s))")
    if x.shape[0] < min_runs:
        raise ValueError(f"{name} has {x.shape[0]} run(s); a bootstrap confidence interval needs at least "
                         f"{min_runs}, got shape {x.shape}")
    return x


def _check_same_tasks(arrays: Mapping[str, np.ndarray]) -> None:
    shapes = {name: a.shape[1] for name, a in arrays.items()}
    if len(set(shapes.values())) > 1:
        raise ValueError(f"every score matrix must have the same tasks (columns), got tasks {shapes}")


def _check_options(confidence: float, n_resamples: int, method: str) -> None:
    if isinstance(confidence, bool) or not isinstance(confidence, (int, float)) or not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if isinstance(n_resamples, bool) or not isinstance(n_resamples, (int, np.integer)) \
            or not 10 <= n_resamples <= MAX_RESAMPLES:
        raise ValueError(f"n_resamples must be an integer in [10, {MAX_RESAMPLES}], got {n_resamples!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")


def _generator(rng) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool) and rng >= 0:
        return np.random.default_rng(int(rng))
    raise ValueError(f"rng must be a numpy.random.Generator or a seed (integer >= 0), got {rng!r}")


def _sign(higher_is_better: bool) -> float:
    if not isinstance(higher_is_better, (bool, np.bool_)):
        raise ValueError(f"higher_is_better must be a bool, got {higher_is_better!r}")
    return 1.0 if higher_is_better else -1.0


# ---------------------------------------------------------------------- point estimates
def _iqm(*columns: np.ndarray, axis: int = -1) -> np.ndarray:
    return scipy.stats.trim_mean(np.concatenate(columns, axis=-1), 0.25, axis=-1)


def _mean_of_means(*columns: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean([c.mean(axis=-1) for c in columns], axis=0)


def _median_of_means(*columns: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.median([c.mean(axis=-1) for c in columns], axis=0)


def _gap_statistic(gamma: float, sign: float) -> Callable[..., np.ndarray]:
    def gap(*columns: np.ndarray, axis: int = -1) -> np.ndarray:
        pooled = sign * np.concatenate(columns, axis=-1)
        return sign * gamma - np.minimum(pooled, sign * gamma).mean(axis=-1)

    return gap


def iqm(scores) -> float:
    """Interquartile mean of all ``runs x tasks`` scores pooled (25 % trimmed from each end)."""
    x = check_scores(scores)
    return float(_iqm(*x.T))


def mean(scores) -> float:
    """Mean over tasks of the per-task mean over runs."""
    x = check_scores(scores)
    return float(_mean_of_means(*x.T))


def median(scores) -> float:
    """Median over tasks of the per-task mean over runs."""
    x = check_scores(scores)
    return float(_median_of_means(*x.T))


def optimality_gap(scores, gamma: float, higher_is_better: bool = True) -> float:
    """``gamma - mean(min(x, gamma))`` (higher is better) or ``mean(max(x, gamma)) - gamma``
    (lower is better): the mean shortfall from the target ``gamma`` (0: every score reaches it)."""
    x = check_scores(scores)
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not math.isfinite(gamma):
        raise ValueError(f"gamma must be a finite number, got {gamma!r}")
    return float(_gap_statistic(float(gamma), _sign(higher_is_better))(*x.T))


def _improvement(n_tasks: int) -> Callable[..., np.ndarray]:
    """``P(X > Y)`` from ``n_tasks`` columns of X followed by ``n_tasks`` columns of Y."""

    def statistic(*columns: np.ndarray, axis: int = -1) -> np.ndarray:
        per_task = []
        for m in range(n_tasks):
            x = columns[m][..., :, None]
            y = columns[n_tasks + m][..., None, :]
            per_task.append((x > y).mean(axis=(-2, -1)) + 0.5 * (x == y).mean(axis=(-2, -1)))
        return np.mean(per_task, axis=0)

    return statistic


def _pair(x, y, min_runs: int) -> tuple[np.ndarray, np.ndarray]:
    xs = check_scores(x, "scores_x", min_runs)
    ys = check_scores(y, "scores_y", min_runs)
    if xs.shape[1] != ys.shape[1]:
        raise ValueError(f"scores_x and scores_y must have the same tasks (columns), got shapes {xs.shape} "
                         f"and {ys.shape}")
    return xs, ys


def probability_of_improvement(scores_x, scores_y, higher_is_better: bool = True) -> float:
    """``P(X better than Y)``: per task the probability that a random run of ``X`` scores better
    than a random run of ``Y`` (ties count 1/2; the Mann-Whitney U over ``n_x n_y``), averaged over
    tasks. 0.5 for identical distributions, 1 when every run of X beats every run of Y."""
    xs, ys = _pair(scores_x, scores_y, 1)
    s = _sign(higher_is_better)
    return float(_improvement(xs.shape[1])(*(s * xs).T, *(s * ys).T))


# ---------------------------------------------------------------------- intervals
def _bootstrap(columns: Sequence[np.ndarray], statistic: Callable[..., np.ndarray], *, rng, n_resamples: int,
               confidence: float, method: str, per_resample: int) -> tuple[np.ndarray, np.ndarray]:
    """Percentile/basic/BCa interval of ``statistic`` over ``columns`` resampled independently
    (each column its own stratum). ``per_resample``: values the statistic holds per resample (to
    bound the memory of one batch)."""
    _check_options(confidence, n_resamples, method)
    batch = int(max(1, min(n_resamples, _BATCH_ELEMENTS // max(per_resample, 1))))
    result = scipy.stats.bootstrap(list(columns), statistic, n_resamples=int(n_resamples), batch=batch,
                                   vectorized=True, paired=False, axis=-1, confidence_level=confidence,
                                   method="BCa" if method == "bca" else method, rng=_generator(rng))
    return np.asarray(result.confidence_interval.low), np.asarray(result.confidence_interval.high)


def _statistic(name: str, gamma: float | None, higher_is_better: bool) -> Callable[..., np.ndarray]:
    if name == "iqm":
        return _iqm
    if name == "mean":
        return _mean_of_means
    if name == "median":
        return _median_of_means
    if name == "optimality_gap":
        if gamma is None or isinstance(gamma, bool) or not isinstance(gamma, (int, float)) \
                or not math.isfinite(gamma):
            raise ValueError(f"statistic 'optimality_gap' needs a finite gamma, got gamma={gamma!r}")
        return _gap_statistic(float(gamma), _sign(higher_is_better))
    raise ValueError(f"statistic must be one of {STATISTICS}, got {name!r}")


def interval_estimate(scores, statistic: str = "iqm", *, rng, higher_is_better: bool = True,
                      gamma: float | None = None, n_resamples: int = DEFAULT_RESAMPLES, confidence: float = 0.95,
                      method: str = "percentile") -> Interval:
    """``statistic`` (one of :data:`STATISTICS`) of one score matrix ``(runs, tasks)`` with its
    stratified-bootstrap interval. ``gamma``: the optimality gap's threshold."""
    x = check_scores(scores, min_runs=2)
    return interval_estimate_columns(list(x.T), statistic, rng=rng, higher_is_better=higher_is_better, gamma=gamma,
                                     n_resamples=n_resamples, confidence=confidence, method=method)


def check_columns(columns, name: str = "columns", min_runs: int = 1) -> list[np.ndarray]:
    """``columns`` (a sequence of per-task score arrays, tasks with different numbers of runs) as
    float64 1-D arrays; ValueError naming ``name`` if there is no task, a column is not 1-D, holds a
    NaN or an infinity, or has fewer than ``min_runs`` runs."""
    if isinstance(columns, np.ndarray) or not isinstance(columns, Sequence) or len(columns) == 0:
        raise ValueError(f"{name} must be a non-empty sequence of per-task 1-D score arrays, got {columns!r}")
    out = []
    for j, col in enumerate(columns):
        x = check_scores(np.asarray(col, dtype=np.float64).reshape(-1, 1) if np.ndim(col) == 1 else col,
                         f"{name}[{j}]", min_runs)
        if x.shape[1] != 1:
            raise ValueError(f"{name}[{j}] must be 1-D (one task's runs), got shape {np.shape(col)}")
        out.append(x[:, 0])
    return out


def interval_estimate_columns(columns, statistic: str = "iqm", *, rng, higher_is_better: bool = True,
                              gamma: float | None = None, n_resamples: int = DEFAULT_RESAMPLES,
                              confidence: float = 0.95, method: str = "percentile") -> Interval:
    """:func:`interval_estimate` of per-task columns that may hold different numbers of runs
    (:func:`check_columns`): each task's runs are resampled within it, the statistic pools them
    (IQM) or averages the task means (mean, median)."""
    cols = check_columns(columns, min_runs=2)
    fn = _statistic(statistic, gamma, higher_is_better)
    low, high = _bootstrap(cols, fn, rng=rng, n_resamples=n_resamples, confidence=confidence, method=method,
                           per_resample=sum(c.size for c in cols))
    return Interval(float(fn(*cols)), float(low), float(high), float(confidence))


def aggregate_estimates(score_dict: Mapping[str, object], statistics: Sequence[str] = ("iqm", "mean", "median"),
                        *, rng, higher_is_better: bool = True, gamma: float | None = None,
                        n_resamples: int = DEFAULT_RESAMPLES, confidence: float = 0.95,
                        method: str = "percentile") -> dict[str, dict[str, Interval]]:
    """``{algorithm: {statistic: Interval}}`` for every score matrix of ``score_dict`` (all on the
    same tasks); algorithm ``k`` draws from the ``k``-th child of ``rng``."""
    arrays = {name: check_scores(s, f"score_dict[{name!r}]", 2) for name, s in score_dict.items()}
    _check_same_tasks(arrays)
    children = _generator(rng).spawn(len(arrays))
    out: dict[str, dict[str, Interval]] = {}
    for (name, x), child in zip(arrays.items(), children):
        streams = child.spawn(len(statistics))
        out[name] = {stat: interval_estimate(x, stat, rng=g, higher_is_better=higher_is_better, gamma=gamma,
                                             n_resamples=n_resamples, confidence=confidence, method=method)
                     for stat, g in zip(statistics, streams)}
    return out


def probability_of_improvement_ci(scores_x, scores_y, *, rng, higher_is_better: bool = True,
                                  n_resamples: int = DEFAULT_RESAMPLES, confidence: float = 0.95,
                                  method: str = "percentile") -> Interval:
    """:func:`probability_of_improvement` with its interval: the runs of X and of Y are resampled
    independently, each within every task."""
    xs, ys = _pair(scores_x, scores_y, 2)
    return probability_of_improvement_columns(list(xs.T), list(ys.T), rng=rng, higher_is_better=higher_is_better,
                                              n_resamples=n_resamples, confidence=confidence, method=method)


def probability_of_improvement_columns(columns_x, columns_y, *, rng, higher_is_better: bool = True,
                                       n_resamples: int = DEFAULT_RESAMPLES, confidence: float = 0.95,
                                       method: str = "percentile") -> Interval:
    """:func:`probability_of_improvement_ci` of per-task columns (each task may hold different
    numbers of runs of X and of Y)."""
    xs = check_columns(columns_x, "columns_x", 2)
    ys = check_columns(columns_y, "columns_y", 2)
    if len(xs) != len(ys):
        raise ValueError(f"columns_x and columns_y must have the same tasks, got {len(xs)} and {len(ys)}")
    s = _sign(higher_is_better)
    fn = _improvement(len(xs))
    cols = [s * c for c in xs] + [s * c for c in ys]
    low, high = _bootstrap(cols, fn, rng=rng, n_resamples=n_resamples, confidence=confidence, method=method,
                           per_resample=sum(x.size * y.size for x, y in zip(xs, ys)))
    return Interval(float(fn(*cols)), float(low), float(high), float(confidence))


# ---------------------------------------------------------------------- performance profiles
def _check_taus(taus) -> np.ndarray:
    try:
        t = np.asarray(taus, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"taus must be a 1-D array of numbers, got {taus!r}") from None
    if t.ndim != 1 or t.size == 0 or not np.all(np.isfinite(t)):
        raise ValueError(f"taus must be a non-empty 1-D array of finite numbers, got {taus!r}")
    if np.any(np.diff(t) <= 0):
        raise ValueError(f"taus must be strictly increasing, got {taus!r}")
    return t


def tau_grid(score_dict: Mapping[str, object], n: int = 101) -> np.ndarray:
    """``n`` evenly spaced thresholds from the lowest to the highest score of all algorithms."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise ValueError(f"n must be an integer >= 2, got {n!r}")
    arrays = [check_scores(s, f"score_dict[{name!r}]") for name, s in score_dict.items()]
    if not arrays:
        raise ValueError("score_dict must hold at least one algorithm, got {}")
    lo = min(float(a.min()) for a in arrays)
    hi = max(float(a.max()) for a in arrays)
    if hi == lo:
        hi = lo + 1.0
    return np.linspace(lo, hi, int(n))


def performance_profile(scores, taus, *, rng, higher_is_better: bool = True, n_resamples: int = 2_000,
                        confidence: float = 0.95, method: str = "percentile") -> Profile:
    """The fraction of all ``runs x tasks`` scores better than each ``tau`` (``> tau`` when higher
    is better, ``< tau`` otherwise) with its pointwise stratified-bootstrap band. Monotone in
    ``tau``: non-increasing when higher is better, non-decreasing otherwise (the band too)."""
    x = check_scores(scores, min_runs=2)
    return performance_profile_columns(list(x.T), taus, rng=rng, higher_is_better=higher_is_better,
                                       n_resamples=n_resamples, confidence=confidence, method=method)


def performance_profile_columns(columns, taus, *, rng, higher_is_better: bool = True, n_resamples: int = 2_000,
                                confidence: float = 0.95, method: str = "percentile") -> Profile:
    """:func:`performance_profile` of per-task columns (tasks may hold different numbers of runs)."""
    cols = check_columns(columns, min_runs=2)
    t = _check_taus(taus)
    s = _sign(higher_is_better)
    signed_t = s * t

    def fraction(*columns: np.ndarray, axis: int = -1) -> np.ndarray:
        pooled = s * np.concatenate(columns, axis=-1)
        return np.moveaxis((pooled[..., None, :] > signed_t[:, None]).mean(axis=-1), -1, 0)

    low, high = _bootstrap(cols, fraction, rng=rng, n_resamples=n_resamples, confidence=confidence, method=method,
                           per_resample=sum(c.size for c in cols) * t.size)
    point = (s * np.concatenate(cols)[None, :] > signed_t[:, None]).mean(axis=-1)
    return Profile(t, point, low.reshape(t.shape), high.reshape(t.shape), bool(higher_is_better), float(confidence))


def performance_profiles(score_dict: Mapping[str, object], taus=None, *, rng, higher_is_better: bool = True,
                         n_resamples: int = 2_000, confidence: float = 0.95,
                         method: str = "percentile") -> dict[str, Profile]:
    """:func:`performance_profile` of every algorithm on the same thresholds (default
    :func:`tau_grid`); algorithm ``k`` draws from the ``k``-th child of ``rng``."""
    arrays = {name: check_scores(s, f"score_dict[{name!r}]", 2) for name, s in score_dict.items()}
    _check_same_tasks(arrays)
    t = tau_grid(arrays) if taus is None else taus
    children = _generator(rng).spawn(len(arrays))
    return {name: performance_profile(x, t, rng=g, higher_is_better=higher_is_better, n_resamples=n_resamples,
                                      confidence=confidence, method=method)
            for (name, x), g in zip(arrays.items(), children)}
