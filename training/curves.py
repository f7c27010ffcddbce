"""Learning curves over independent training seeds, with 95 % confidence bands.

Two curves per run folder of ``platoon train``:

- **training**: ``curve.csv`` (:class:`training.callbacks.CurveCallback`), the mean return of the
  latest (up to 100) training follower-episodes, every few rollouts;
- **validation**: ``eval/evaluations.npz`` (SB3's ``EvalCallback``), the mean return over the
  validation episodes at each evaluation (the same timesteps in every seed's run).

Over ``n`` seeds each curve is put on common timesteps (training: ``GRID_POINTS`` evenly spaced
timesteps inside every seed's range, each seed linearly interpolated; validation: the evaluation
timesteps all seeds have) and summarised per timestep by the mean over seeds and its 95 %
Student-t interval ``mean ± t(0.975, n - 1) s / sqrt(n)``. (With the few seeds a training study has,
a percentile bootstrap interval is too narrow: with 3 seeds it covers the mean far less often than
95 %.) One seed gives the curve without a band.

:func:`write_curves` writes ``curves.csv`` (columns :data:`CSV_COLUMNS` then one per seed) and
``curves.png``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import scipy.stats

from training.callbacks import read_curve

__all__ = ["Curve", "training_curve", "validation_curve", "write_curves", "CSV_COLUMNS", "GRID_POINTS"]

GRID_POINTS = 50
CSV_COLUMNS = ("curve", "timesteps", "mean", "low", "high", "n_seeds")


class Curve:
    """One curve over seeds: ``values[s, k]`` of seed ``seeds[s]`` at ``timesteps[k]``."""

    def __init__(self, name: str, timesteps: np.ndarray, values: np.ndarray, seeds: list[int]) -> None:
        self.name, self.timesteps, self.values, self.seeds = name, timesteps, values, seeds

    @property
    def mean(self) -> np.ndarray:
        return self.values.mean(axis=0)

    def band(self, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
        """The Student-t interval of the mean over seeds at every timestep (NaN with one seed)."""
        n = self.values.shape[0]
        if n < 2:
            nan = np.full(self.timesteps.shape, np.nan)
            return nan, nan
        half = scipy.stats.t.ppf(0.5 + confidence / 2, n - 1) * self.values.std(axis=0, ddof=1) / math.sqrt(n)
        return self.mean - half, self.mean + half


def training_curve(runs: Mapping[int, Path]) -> Curve | None:
    """The training curve of every seed's run folder with at least two rows (None if none has)."""
    data = {seed: read_curve(Path(folder) / "curve.csv") for seed, folder in runs.items()}
    data = {seed: rows for seed, rows in data.items() if rows.shape[0] >= 2}
    if not data:
        return None
    lo = max(rows[0, 0] for rows in data.values())
    hi = min(rows[-1, 0] for rows in data.values())
    if hi <= lo:
        return None
    grid = np.linspace(lo, hi, GRID_POINTS)
    values = np.array([np.interp(grid, rows[:, 0], rows[:, 1]) for rows in data.values()])
    return Curve("training", grid, values, list(data))


def validation_curve(runs: Mapping[int, Path]) -> Curve | None:
    """The validation curve at the evaluation timesteps every seed's run has (None if there are none)."""
    data = {}
    for seed, folder in runs.items():
        path = Path(folder) / "eval" / "evaluations.npz"
        if path.is_file():
            with np.load(path) as npz:
                data[seed] = dict(zip(npz["timesteps"].tolist(), npz["results"].mean(axis=1).tolist()))
    if not data:
        return None
    common = sorted(set.intersection(*(set(d) for d in data.values())))
    if not common:
        return None
    values = np.array([[d[t] for t in common] for d in data.values()])
    return Curve("validation", np.array(common, dtype=float), values, list(data))


def _csv(curves: list[Curve]) -> str:
    seeds = sorted({s for c in curves for s in c.seeds})
    lines = [",".join(CSV_COLUMNS + tuple(f"seed_{s}" for s in seeds))]
    for c in curves:
        low, high = c.band()
        for k, t in enumerate(c.timesteps):
            per_seed = {s: c.values[i, k] for i, s in enumerate(c.seeds)}
            cells = [c.name, f"{int(round(t))}", repr(float(c.mean[k])), repr(float(low[k])), repr(float(high[k])),
                     str(len(c.seeds))] + [repr(float(per_seed[s])) if s in per_seed else "" for s in seeds]
            lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def _plot(curves: list[Curve], path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6 * len(curves), 4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(curves), squeeze=False)[0]
    for ax, c in zip(axes, curves):
        for i, s in enumerate(c.seeds):
            ax.plot(c.timesteps, c.values[i], lw=0.7, alpha=0.4, label=f"seed {s}")
        low, high = c.band()
        ax.plot(c.timesteps, c.mean, color="k", lw=1.8, label=f"mean of {len(c.seeds)} seeds")
        if len(c.seeds) > 1:
            ax.fill_between(c.timesteps, low, high, color="k", alpha=0.15, label="95 % CI of the mean (Student t)")
        ax.set_xlabel("timesteps (follower steps)")
        ax.set_ylabel("mean return per follower-episode")
        ax.set_title(f"{c.name} return")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)


def write_curves(folder: Path, runs: Mapping[int, Path]) -> list[Path]:
    """``folder/curves.csv`` and ``folder/curves.png`` from the seed runs ``runs`` (seed -> run
    folder); returns the files written (none if no run has a curve yet)."""
    from platoon_env.util.files import atomic_path, atomic_write_text

    curves = [c for c in (training_curve(runs), validation_curve(runs)) if c is not None]
    if not curves:
        return []
    folder = Path(folder)
    atomic_write_text(folder / "curves.csv", _csv(curves))
    with atomic_path(folder / "curves.png") as tmp:
        _plot(curves, tmp)
    return [folder / "curves.csv", folder / "curves.png"]
