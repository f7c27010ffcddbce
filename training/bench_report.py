"""The benchmark's statistics and report: ``results.json``, ``statistics.json``, ``results.md``, ``plots/``.

**Scores.** A cell holds, per held-out episode, one value per follower (:mod:`training.bench_metrics`);
an episode's score is the mean of its followers' defined values. Per (condition, policy) the
figure is the interquartile mean (IQM) of the episode scores — the mean for the collision rate —
with its 95 % percentile-bootstrap interval over episodes (:mod:`training.stats`); an episode whose
figure is undefined (e.g. no steady state before a collision) is left out and the table says how
many were defined.

**Against the paper's controller.** ``P(X better than paper)``: the probability that an episode of
policy ``X`` scores better than an episode of the paper's controller on the same condition (the
Mann-Whitney statistic, ties one half), with its bootstrap interval; over several conditions the
mean of the per-condition probabilities, resampled within each condition (stratified bootstrap).
A policy *beats* the paper's controller on a condition when the whole interval lies above 1/2, is
*worse* when it lies below.

**Aggregates** over every condition: the IQM of all episode scores pooled, with the stratified
bootstrap (episodes resampled within each condition); performance profiles (the fraction of
episode scores better than a threshold, with pointwise bands).

**Determinism.** Every interval draws from a generator seeded by the names it is about (metric,
condition, policy), so a cell's figures do not depend on which other cells are in the benchmark,
and the same cells give the same files (only ``results.md`` shows times).
"""

from __future__ import annotations

import hashlib
import shlex
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from training.bench_metrics import METRICS, Metric

__all__ = ["ENV_NAME", "BASELINE", "results_of", "episode_scores", "statistics_of", "write_report",
           "TABLE_METRICS", "IMPROVEMENT_METRICS", "N_RESAMPLES"]

ENV_NAME = "platoon"
BASELINE = "paper"
N_RESAMPLES = 10_000
PROFILE_RESAMPLES = 2_000
TABLE_METRICS = ("track_rms_ss_m", "track_max_ss_m", "gap_rms_ss_m", "gap_max_ss_m", "track_rms_m", "gap_max_m",
                 "collision", "min_ttc_s", "string_gain", "pose_rms_m", "stopped_s")
IMPROVEMENT_METRICS = ("track_rms_ss_m", "gap_rms_ss_m", "track_max_m", "gap_max_m")
PROFILE_METRICS = ("track_rms_ss_m", "gap_rms_ss_m")
BAR_METRICS = ("track_rms_ss_m", "gap_rms_ss_m", "collision")
_BY_KEY = {m.key: m for m in METRICS}


def _seed(*names: str) -> int:
    """A generator seed from names (stable across runs and processes)."""
    return int.from_bytes(hashlib.sha256("|".join(names).encode()).digest()[:8], "little")


# ---------------------------------------------------------------------- data
def results_of(cells: Sequence[Mapping[str, Any]]):
    """The cells as :class:`training.results.BenchmarkResults` (task = condition, algorithm =
    policy, run = ``seed_<episode seed>``, one value per follower)."""
    from training.results import BenchmarkResults

    out = BenchmarkResults()
    for cell in cells:
        for k, seed in enumerate(cell["seeds"]):
            out.add(ENV_NAME, cell["condition"], cell["policy"], int(seed),
                    {key: values[k] for key, values in cell["metrics"].items()})
    return out


def episode_scores(cell: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """``{metric: scores (episodes,)}``: the mean over followers of the defined values (NaN if none)."""
    out = {}
    for key, rows in cell["metrics"].items():
        arr = np.array([[np.nan if v is None else v for v in row] for row in rows], dtype=float)
        with np.errstate(all="ignore"):
            defined = np.isfinite(arr).sum(axis=1)
            out[key] = np.where(defined > 0, np.nansum(arr, axis=1) / np.maximum(defined, 1), np.nan)
    return out


def _defined(x: np.ndarray) -> np.ndarray:
    return x[np.isfinite(x)]


# ---------------------------------------------------------------------- statistics
def _interval(columns: list[np.ndarray], metric: Metric, seed: int, n_resamples: int) -> dict[str, Any] | None:
    from training.stats import interval_estimate_columns

    n = int(sum(c.size for c in columns))
    if not columns or n == 0:
        return None
    if any(c.size < 2 for c in columns):
        point = float(np.mean(np.concatenate(columns)))
        return {"point": point, "low": None, "high": None, "n": n}
    iv = interval_estimate_columns(columns, metric.statistic, rng=seed, n_resamples=n_resamples)
    return {"point": iv.point, "low": iv.low, "high": iv.high, "n": n}


def _improvement(xs: list[np.ndarray], ys: list[np.ndarray], metric: Metric, seed: int,
                 n_resamples: int) -> dict[str, Any] | None:
    from training.stats import probability_of_improvement_columns

    pairs = [(x, y) for x, y in zip(xs, ys) if x.size >= 2 and y.size >= 2]
    if not pairs:
        return None
    iv = probability_of_improvement_columns([x for x, _ in pairs], [y for _, y in pairs], rng=seed,
                                            higher_is_better=metric.higher_is_better, n_resamples=n_resamples)
    return {"point": iv.point, "low": iv.low, "high": iv.high, "tasks": len(pairs)}


def statistics_of(plan, cells: Sequence[Mapping[str, Any]], n_resamples: int = N_RESAMPLES) -> dict[str, Any]:
    """Every figure of the report: per (condition, policy, metric) the interval and, against the
    paper's controller, the probability of improvement; per (policy, metric) the aggregates."""
    conditions = [c.name for c in plan.experiment.conditions if any(x["condition"] == c.name for x in cells)]
    policies = [p.name for p in plan.policies]
    scores = {(c["condition"], c["policy"]): episode_scores(c) for c in cells}
    per_cell: dict[str, Any] = {}
    for cond in conditions:
        for pol in policies:
            s = scores[(cond, pol)]
            entry = {m.key: _interval([_defined(s[m.key])], m, _seed(m.key, cond, pol), n_resamples)
                     for m in METRICS}
            if pol != BASELINE and BASELINE in policies:
                base = scores[(cond, BASELINE)]
                entry["improvement"] = {
                    key: _improvement([_defined(s[key])], [_defined(base[key])], _BY_KEY[key],
                                      _seed("improvement", key, cond, pol), n_resamples) for key in IMPROVEMENT_METRICS}
            per_cell.setdefault(cond, {})[pol] = entry
    overall: dict[str, Any] = {}
    for pol in policies:
        cols = {m.key: [_defined(scores[(c, pol)][m.key]) for c in conditions] for m in METRICS}
        entry = {m.key: _interval([c for c in cols[m.key] if c.size >= 2], m, _seed("overall", m.key, pol),
                                  n_resamples) for m in METRICS}
        if pol != BASELINE and BASELINE in policies:
            entry["improvement"] = {
                key: _improvement(cols[key], [_defined(scores[(c, BASELINE)][key]) for c in conditions],
                                  _BY_KEY[key], _seed("overall-improvement", key, pol), n_resamples)
                for key in IMPROVEMENT_METRICS}
        overall[pol] = entry
    return {"statistic": "IQM of episode scores (collision: mean), 95 % percentile bootstrap",
            "n_resamples": n_resamples, "baseline": BASELINE, "conditions": conditions, "policies": policies,
            "per_condition": per_cell, "overall": overall}


# ---------------------------------------------------------------------- markdown
def _num(value: float, metric: Metric) -> str:
    if metric.unit == "m":
        return f"{1e3 * value:.1f}"
    if metric.key == "collision":
        return f"{100 * value:.0f} %"
    return f"{value:.2f}" if abs(value) < 100 else f"{value:.0f}"


def _cell_text(stat: Mapping[str, Any] | None, metric: Metric, total: int) -> str:
    if stat is None:
        return "–"
    text = _num(stat["point"], metric)
    if stat["low"] is not None:
        text += f" [{_num(stat['low'], metric)}, {_num(stat['high'], metric)}]"
    if stat["n"] < total:
        text += f" (n={stat['n']})"
    return text


def _poi_text(stat: Mapping[str, Any] | None) -> str:
    if stat is None:
        return "–"
    mark = " **better**" if stat["low"] > 0.5 else (" *worse*" if stat["high"] < 0.5 else "")
    return f"{stat['point']:.2f} [{stat['low']:.2f}, {stat['high']:.2f}]{mark}"


def _label(metric: Metric) -> str:
    unit = " [mm]" if metric.unit == "m" else (f" [{metric.unit}]" if metric.unit not in ("-",) else "")
    return metric.label + unit


def _command(reproduce: Sequence[str] | None, *extra: str) -> str:
    if not reproduce:
        return "(command not recorded)"
    return "`" + shlex.join([*reproduce, *extra]) + "`"


def _table(rows: list[list[str]], header: list[str], numeric: bool = True) -> list[str]:
    align = ["---"] + (["---:"] if numeric else ["---"]) * (len(header) - 1)
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(align) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines + [""]


_SHORT = {"track_rms_ss_m": "tracking RMS ss", "gap_rms_ss_m": "gap RMS ss", "track_max_m": "tracking max",
          "gap_max_m": "gap max"}


def _verdict(per_policy: Mapping[str, Any]) -> str:
    """"better: ..., worse: ..." of one (condition, policy) against the paper's controller."""
    better = [_SHORT[k] for k, iv in (per_policy.get("improvement") or {}).items() if iv and iv["low"] > 0.5]
    worse = [_SHORT[k] for k, iv in (per_policy.get("improvement") or {}).items() if iv and iv["high"] < 0.5]
    parts = ([f"**better**: {', '.join(better)}"] if better else []) + ([f"*worse*: {', '.join(worse)}"] if worse else [])
    return "; ".join(parts) or "no clear difference"


def _verdict_table(stats: Mapping[str, Any]) -> list[str]:
    others = [p for p in stats["policies"] if p != BASELINE]
    rows = [[cond] + [_verdict(stats["per_condition"][cond][p]) for p in others] for cond in stats["conditions"]]
    counts = []
    for p in others:
        ivs = [iv for cond in stats["conditions"]
               for iv in (stats["per_condition"][cond][p].get("improvement") or {}).values() if iv]
        counts.append(f"{sum(iv['low'] > 0.5 for iv in ivs)} better, {sum(iv['high'] < 0.5 for iv in ivs)} worse "
                      f"of {len(ivs)}")
    rows.append(["(condition, metric) pairs"] + counts)
    return _table(rows, ["condition"] + others, numeric=False)


def markdown(plan, stats: Mapping[str, Any], cells: Sequence[Mapping[str, Any]], out: Path,
             reproduce: Sequence[str] | None, versions: Mapping[str, str]) -> str:
    seeds = list(plan.experiment.conditions[0].seeds)
    episodes = len(seeds)
    policies, conditions = stats["policies"], stats["conditions"]
    lines = [f"# Benchmark `{plan.experiment.name}`", "",
             f"{len(conditions)} conditions x {len(policies)} policies x {episodes} held-out episodes "
             f"(seeds {seeds[0]}–{seeds[-1]}, disjoint from training and validation). Code: "
             + ", ".join(f"{k} {v}" for k, v in versions.items()) + ".", "",
             "Reproduce every number of this page (into an empty folder it plays every cell again; on this "
             f"folder it re-reads them): {_command(reproduce, '--out', str(out))}", "",
             f"Figures: IQM of the episode scores (an episode's score is the mean over its followers; collisions: "
             f"the mean rate) with the 95 % percentile-bootstrap interval ({stats['n_resamples']} resamples) in "
             "brackets; errors in mm; lower is better except the time to collision; `n=` counts the episodes "
             "where the figure is defined when it is not all of them. `P(better than paper)`: the probability "
             "that an episode of the policy scores better than one of the paper's controller on the same condition "
             "(**better** / *worse*: the whole interval above / below 1/2). The intervals hold per comparison, with "
             "no correction for the many comparisons of this page: among dozens of them a few marks can come from "
             "chance alone.", "", "## Policies", ""]
    rows = [[p.name, p.kind, f"`{p.source}`", p.shield_text, (p.fingerprint[:12] if p.fingerprint else "")]
            for p in plan.policies]
    lines += _table(rows, ["policy", "kind", "source", "safety shield", "model sha256"], numeric=False)
    lines += ["## Leaderboard: every condition", "",
              f"Pooled over the {len(conditions)} conditions (stratified bootstrap: episodes resampled within each "
              f"condition). Reproduce: {_command(reproduce, '--out', str(out))}", ""]
    keys = ("track_rms_ss_m", "gap_rms_ss_m", "track_max_m", "gap_max_m", "collision", "min_ttc_s")
    header = ["policy"] + [_label(_BY_KEY[k]) for k in keys] + \
        [f"P(better than paper): {_BY_KEY[k].label}" for k in ("track_rms_ss_m", "gap_rms_ss_m")]
    rows = []
    for pol in policies:
        o = stats["overall"][pol]
        imp = o.get("improvement") or {}
        rows.append([pol] + [_cell_text(o[k], _BY_KEY[k], episodes * len(conditions)) for k in keys]
                    + [_poi_text(imp.get(k)) if pol != BASELINE else "–" for k in ("track_rms_ss_m", "gap_rms_ss_m")])
    lines += _table(rows, header)
    if BASELINE in policies and len(policies) > 1:
        lines += ["## Where does a policy beat the paper's controller?", "",
                  "Per condition, the metrics on which the whole 95 % interval of P(better than paper) lies above 1/2 "
                  f"(**better**) or below (*worse*), of {', '.join(_SHORT[k] for k in IMPROVEMENT_METRICS)} "
                  "(ss: steady state).", ""]
        lines += _verdict_table(stats)
    lines += ["## Per condition", ""]
    walls = {(c["condition"], c["policy"]): c.get("wall_time_s") for c in cells}
    for cond in conditions:
        lines += [f"### `{cond}`", "", f"Reproduce: {_command(reproduce, '--condition', cond, '--out', f'{out}-{cond}')}",
                  ""]
        errors, others = TABLE_METRICS[:6], TABLE_METRICS[6:]
        rows_a, rows_b = [], []
        for pol in policies:
            st = stats["per_condition"][cond][pol]
            imp = st.get("improvement") or {}
            wall = walls.get((cond, pol))
            rows_a.append([pol] + [_cell_text(st[k], _BY_KEY[k], episodes) for k in errors])
            rows_b.append([pol] + [_cell_text(st[k], _BY_KEY[k], episodes) for k in others]
                          + [_poi_text(imp.get(k)) if pol != BASELINE else "–" for k in IMPROVEMENT_METRICS]
                          + [f"{wall:.0f}" if wall is not None else "–"])
        lines += _table(rows_a, ["policy"] + [_label(_BY_KEY[k]) for k in errors])
        lines += _table(rows_b, ["policy"] + [_label(_BY_KEY[k]) for k in others]
                        + [f"P(better): {_BY_KEY[k].label}" for k in IMPROVEMENT_METRICS] + ["wall [s]"])
    lines += ["## Plots", "", "- performance profiles: `plots/profiles.png`",
              *[f"- {_BY_KEY[k].label} per condition: `plots/bars_{k}.png`" for k in BAR_METRICS]]
    if any(c.sweep for c in plan.experiment.conditions):
        lines.append("- error vs fault level: `plots/fault_levels.png`")
    lines += ["", "## Metrics", ""]
    lines += _table([[m.key, m.label, m.unit, "higher" if m.higher_is_better else "lower", m.meaning]
                     for m in METRICS], ["key", "metric", "unit", "better", "meaning"], numeric=False)
    return "\n".join(lines)


# ---------------------------------------------------------------------- plots
def _figure(width: float, height: float, rows: int = 1, cols: int = 1):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, cols, squeeze=False)


def _save(fig, path: Path) -> None:
    from platoon_env.util.files import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)


def _log_scale(ax, values: Sequence[float], axis: str) -> None:
    """A log ``axis`` when every plotted value is positive (matplotlib refuses one otherwise)."""
    finite = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if finite.size and np.all(finite > 0):
        (ax.set_xscale if axis == "x" else ax.set_yscale)("log")


def plot_profiles(plan, cells, path: Path) -> None:
    """Performance profiles of :data:`PROFILE_METRICS` over every condition (log thresholds)."""
    from training.stats import performance_profile_columns

    scores = {(c["condition"], c["policy"]): episode_scores(c) for c in cells}
    conditions = sorted({c["condition"] for c in cells})
    fig, axes = _figure(6 * len(PROFILE_METRICS), 4.2, 1, len(PROFILE_METRICS))
    for ax, key in zip(axes[0], PROFILE_METRICS):
        metric = _BY_KEY[key]
        pooled = np.concatenate([_defined(s[key]) for s in scores.values()])
        pooled = pooled[pooled > 0]
        if pooled.size == 0:
            continue
        taus = np.geomspace(pooled.min(), pooled.max() * 1.0001, 60)
        for p in plan.policies:
            cols = [_defined(scores[(c, p.name)][key]) for c in conditions]
            cols = [c for c in cols if c.size >= 2]
            if not cols:
                continue
            prof = performance_profile_columns(cols, taus, rng=_seed("profile", key, p.name),
                                               higher_is_better=metric.higher_is_better,
                                               n_resamples=PROFILE_RESAMPLES)
            ax.plot(1e3 * taus, prof.fraction, label=p.name)
            ax.fill_between(1e3 * taus, prof.low, prof.high, alpha=0.2)
        _log_scale(ax, 1e3 * taus, "x")
        ax.set_xlabel(f"{metric.label} threshold tau [mm]")
        ax.set_ylabel("fraction of episodes below tau")
        ax.set_title(f"performance profile: {metric.label} (95 % bands)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    _save(fig, path)


def plot_bars(stats, key: str, path: Path) -> None:
    """IQM (collisions: mean) per condition and policy with its interval."""
    metric = _BY_KEY[key]
    conditions, policies = stats["conditions"], stats["policies"]
    fig, axes = _figure(max(6.0, 0.55 * len(conditions) * len(policies) / 2 + 2), 4.5)
    ax = axes[0][0]
    width = 0.8 / max(len(policies), 1)
    scale = 1e3 if metric.unit == "m" else (100.0 if key == "collision" else 1.0)
    drawn: list[float] = []
    for j, pol in enumerate(policies):
        xs, ys, lo, hi = [], [], [], []
        for i, cond in enumerate(conditions):
            st = stats["per_condition"][cond][pol][key]
            if st is None:
                continue
            xs.append(i + (j - (len(policies) - 1) / 2) * width)
            ys.append(scale * st["point"])
            low = st["low"] if st["low"] is not None else st["point"]
            high = st["high"] if st["high"] is not None else st["point"]
            lo.append(scale * (st["point"] - low))
            hi.append(scale * (high - st["point"]))
        ax.bar(xs, ys, width=width, yerr=[lo, hi], capsize=2, label=pol)
        drawn.extend(ys)
    ax.set_xticks(range(len(conditions)), conditions, rotation=60, ha="right", fontsize=7)
    unit = "mm" if metric.unit == "m" else ("%" if key == "collision" else metric.unit)
    ax.set_ylabel(f"{metric.label} [{unit}]")
    if metric.unit == "m":
        _log_scale(ax, drawn, "y")
    ax.set_title(f"{metric.label} per condition ({'mean' if metric.statistic == 'mean' else 'IQM'}, 95 % CI)")
    ax.grid(True, axis="y", which="both", alpha=0.3)
    ax.legend(fontsize=7, ncols=min(len(policies), 4))
    _save(fig, path)


def plot_fault_levels(plan, stats, path: Path) -> bool:
    """Per sweep: steady tracking and gap RMS against the fault level, one line per policy."""
    sweeps: dict[str, list] = {}
    for c in plan.experiment.conditions:
        if c.sweep is not None and c.name in stats["per_condition"]:
            sweeps.setdefault(c.sweep, []).append(c)
    if not sweeps:
        return False
    keys = ("track_rms_ss_m", "gap_rms_ss_m")
    fig, axes = _figure(5.5 * len(keys), 3.6 * len(sweeps), len(sweeps), len(keys))
    for row, (sweep, conds) in enumerate(sweeps.items()):
        conds = sorted(conds, key=lambda c: c.level)
        for col, key in enumerate(keys):
            ax = axes[row][col]
            drawn: list[float] = []
            for pol in stats["policies"]:
                pts = [(c.level, stats["per_condition"][c.name][pol][key]) for c in conds]
                pts = [(x, st) for x, st in pts if st is not None]
                if not pts:
                    continue
                x = [p[0] for p in pts]
                y = [1e3 * p[1]["point"] for p in pts]
                lo = [1e3 * (p[1]["low"] if p[1]["low"] is not None else p[1]["point"]) for p in pts]
                hi = [1e3 * (p[1]["high"] if p[1]["high"] is not None else p[1]["point"]) for p in pts]
                ax.plot(x, y, marker="o", label=pol)
                ax.fill_between(x, lo, hi, alpha=0.2)
                drawn.extend(y + lo)
            ax.set_xlabel(f"{sweep} level")
            _log_scale(ax, drawn, "y")
            ax.set_ylabel(f"{_BY_KEY[key].label} [mm]")
            ax.set_title(f"{sweep}: {_BY_KEY[key].label} (IQM, 95 % CI)")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7)
    _save(fig, path)
    return True


# ---------------------------------------------------------------------- all files
def _versions() -> dict[str, str]:
    import subprocess

    from platoon_env import __version__

    out = {"platoon_env": __version__}
    root = Path(__file__).resolve().parents[1]
    try:
        sha = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                             timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        out["git"] = sha + ("+changes" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return out


def write_report(plan, cells: Sequence[Mapping[str, Any]], out: Path, reproduce: Sequence[str] | None,
                 n_resamples: int = N_RESAMPLES) -> dict[str, Any]:
    """Write ``results.json``, ``statistics.json``, ``results.md`` and ``plots/`` into ``out``."""
    from platoon_env.util.files import atomic_save_json, atomic_write_text

    out = Path(out)
    results_of(cells).write(out / "results.json")
    stats = statistics_of(plan, cells, n_resamples)
    atomic_save_json(out / "statistics.json", stats)
    (out / "plots").mkdir(exist_ok=True)
    plot_profiles(plan, cells, out / "plots" / "profiles.png")
    for key in BAR_METRICS:
        plot_bars(stats, key, out / "plots" / f"bars_{key}.png")
    plot_fault_levels(plan, stats, out / "plots" / "fault_levels.png")
    atomic_write_text(out / "results.md", markdown(plan, stats, cells, out, reproduce, _versions()) + "\n")
    return stats
