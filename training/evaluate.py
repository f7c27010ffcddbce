"""Compare policies on the same held-out episodes (what ``platoon evaluate`` runs).

Every policy plays the same episodes: ``--paper-episodes`` of the paper's experiment (722 s) and
``--episodes`` of ``scenario="random"`` (procedural map, route, speed and formation schedule, 120 s),
with the test seeds ``2_000_000 + k`` (disjoint from the training and validation seeds, see
:mod:`training.seeds`). Writes ``DIR/results.md`` (the comparison tables), ``DIR/results.json``
(the same plus every per-follower value) and ``DIR/errors.png`` (steady-state error distributions).

Each figure is a mean ± std over *follower-episodes* (every follower of every episode is one
sample), computed with :func:`platoon_env.analysis.episodes.follower_summary`.

Every argument is checked and every policy loaded before the first episode (ValueError naming it).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from platoon_env.analysis.metrics import STEADY_STATE_EXCLUDE_S
from platoon_env.config import MAX_CYCLES, EnvConfig, ObservationConfig
from platoon_env.util.files import atomic_path, atomic_write_text
from training.config import env_config_to_dict, save_json
from training.seeds import TEST_SEED_START

__all__ = ["PolicySpec", "parse_policy_specs", "evaluate", "markdown_report", "METRICS", "OUTPUT_FILES",
           "MAX_EPISODES", "MAX_SEED"]

#: files of an evaluation output (an existing --out holding one of them may be replaced with --overwrite)
OUTPUT_FILES = ("results.json", "results.md", "errors.png")
MAX_EPISODES = 100_000
MAX_SEED = 2**63 - 1

#: (key, label, unit) of the table columns; values come from follower_summary
METRICS: tuple[tuple[str, str, str], ...] = (
    ("track_rms", "tracking RMS", "m"),
    ("track_max", "tracking max", "m"),
    ("gap_rms", "gap RMS", "m"),
    ("gap_max", "gap max", "m"),
    ("track_rms_ss", "tracking RMS (steady)", "m"),
    ("track_max_ss", "tracking max (steady)", "m"),
    ("gap_rms_ss", "gap RMS (steady)", "m"),
    ("gap_max_ss", "gap max (steady)", "m"),
    ("return", "return", "-"),
)


@dataclass(frozen=True)
class PolicySpec:
    """``baseline``, ``random`` or a saved model (``PATH.zip`` or a run folder)."""

    name: str
    kind: str  # "baseline" | "random" | "learned"
    path: Path | None = None


def parse_policy_specs(specs: Sequence[str]) -> list[PolicySpec]:
    from training.policy import resolve_model_path

    out: list[PolicySpec] = []
    for s in specs:
        if s in ("baseline", "random"):
            spec = PolicySpec(s, s)
        else:
            path = resolve_model_path(s)
            label = path.parent.name if path.stem == "model" else path.stem
            if path.stem == "best_model" or path.parent.name == "checkpoints":
                label = f"{path.parent.parent.name}/{path.stem.removeprefix('model_')}"
            spec = PolicySpec(label or path.stem, "learned", path)
        names = {p.name for p in out}
        if spec.name in names:
            k = 2
            while f"{spec.name}#{k}" in names:
                k += 1
            spec = replace(spec, name=f"{spec.name}#{k}")
        out.append(spec)
    if not out:
        raise ValueError("give at least one --policy")
    return out


def _follower_row(summary: dict[str, Any]) -> dict[str, float]:
    t, g = summary["tracking_error_m"], summary["gap_error_m"]
    return {
        "track_rms": t["overall"]["rms"], "track_max": t["overall"]["max"],
        "gap_rms": g["overall"]["rms"], "gap_max": g["overall"]["max"],
        "track_rms_ss": t["steady_state"]["rms"], "track_max_ss": t["steady_state"]["max"],
        "gap_rms_ss": g["steady_state"]["rms"], "gap_max_ss": g["steady_state"]["max"],
        "return": summary["return"], "collided": float(summary["collided"]),
    }


def _mean_std(values: list[float]) -> dict[str, float]:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"mean": float("nan"), "std": float("nan"), "n": 0}
    return {"mean": float(v.mean()), "std": float(v.std()), "n": int(v.size)}


def evaluate(specs: Sequence[PolicySpec], out: str | Path, *, episodes: int = 20, paper_episodes: int = 1,
             localization: str = "ground_truth", residual_scale: float | None = None,
             max_cycles: int | None = None, seed_start: int = TEST_SEED_START,
             progress: bool = True, scenario: str = "random", task: str | None = None,
             safety_shield: bool = True) -> dict[str, Any]:
    """Run every policy on the same episodes (seeds ``seed_start + k``); write the comparison into the
    folder ``out`` (created; ValueError if it exists and is not an empty folder) and return it.
    ``task``: the import path of the env's task; ``safety_shield``: learned policies run behind
    the speed governor's shield (as they are trained; the baselines govern their speed themselves).

    Everything is checked first (ValueError naming the option), every policy loaded, before the
    first episode."""
    from training.policy import load_model

    for name, value, low, high in (("episodes", episodes, 0, MAX_EPISODES),
                                   ("paper_episodes", paper_episodes, 0, MAX_EPISODES),
                                   ("seed_start", seed_start, 0, MAX_SEED - MAX_EPISODES),
                                   ("max_cycles", max_cycles if max_cycles is not None else 1, 1, MAX_CYCLES)):
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            raise ValueError(f"--{name.replace('_', '-')} must be an integer >= {low} and <= {high}, got {value!r}")
    if episodes + paper_episodes == 0:
        raise ValueError("nothing to evaluate: --episodes and --paper-episodes are both 0")
    if residual_scale is not None and not 0 < residual_scale <= 2:
        raise ValueError(f"--residual scale must be in (0, 2], got {residual_scale!r}")
    # an unknown scenario or task fails here, before any work
    base = EnvConfig(scenario=scenario, localization=localization, max_cycles=max_cycles, task=task)
    folder = Path(out)
    if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
        raise ValueError(f"--out {folder}: exists and is not an empty folder")
    loaded = {s.name: load_model(s.path, residual_scale) for s in specs if s.kind == "learned"}
    folder.mkdir(parents=True, exist_ok=True)
    return _evaluate(specs, folder, loaded, base, episodes=episodes, paper_episodes=paper_episodes,
                     seed_start=seed_start, progress=progress, safety_shield=safety_shield)


def _evaluate(specs: Sequence[PolicySpec], out: Path, loaded: dict[str, Any], base: EnvConfig, *, episodes: int,
              paper_episodes: int, seed_start: int, progress: bool, safety_shield: bool) -> dict[str, Any]:
    from baselines import PaperController, RandomPolicy
    from platoon_env.analysis.episodes import follower_summary, run_episode
    from platoon_env.envs.parallel import PlatoonParallelEnv
    from training.policy import LearnedPolicy

    plan = [(sc, n) for sc, n in (("paper", paper_episodes), (base.scenario, episodes)) if n > 0]
    bar = None
    if progress:  # one bar over every episode of every policy (its ETA is the whole evaluation's)
        from tqdm import tqdm

        bar = tqdm(total=len(specs) * sum(n for _, n in plan), unit="episode", desc="evaluate", mininterval=1.0)
    results: dict[str, Any] = {"scenarios": {}, "policies": {}}
    samples: dict[str, dict[str, dict[str, list[np.ndarray]]]] = {}
    for scenario, n in plan:
        seeds = [seed_start + k for k in range(n)]
        res_sc: dict[str, Any] = {}
        samples[scenario] = {}
        for spec in specs:
            # the same env for every policy (default reward and physics); a model keeps its observation layout
            trained = loaded[spec.name].env_config if spec.kind == "learned" else None
            cfg = replace(base, scenario=scenario,
                          observation=trained.observation if trained is not None else ObservationConfig())
            env = PlatoonParallelEnv(config=cfg)
            if spec.kind == "baseline":
                policy: Any = PaperController.for_env(env)
            elif spec.kind == "random":
                policy = RandomPolicy(np.random.default_rng(seed_start))
            else:
                policy = LearnedPolicy(loaded[spec.name], env, safety_shield=safety_shield)
            rows: list[dict[str, Any]] = []
            track_ss: list[np.ndarray] = []
            gap_ss: list[np.ndarray] = []
            t0 = time.perf_counter()
            for seed in seeds:
                log = run_episode(env, policy, seed=seed)
                if bar is not None:
                    bar.update(1)
                for agent in log.agents:
                    inf, mask = log.infos[agent], log.steady_mask(agent)
                    summary = follower_summary(log, agent)
                    # a figure over no samples (an episode too short for a steady state) is null
                    rows.append({"seed": seed, "agent": agent, **_follower_row(summary),
                                 "steps": summary["steps"], "steady_samples": int(np.count_nonzero(mask))})
                    track_ss.append(inf["tracking_error_m"][mask])
                    gap_ss.append(np.abs(inf["gap_error_m"][mask]))
            env.close()
            wall = time.perf_counter() - t0
            agg = {key: _mean_std([r[key] for r in rows]) for key, *_ in METRICS}
            agg["collisions"] = int(sum(r["collided"] for r in rows))
            agg["episodes_with_collision"] = len({r["seed"] for r in rows if r["collided"]})
            agg["follower_episodes"] = len(rows)
            res_sc[spec.name] = {"summary": agg, "per_follower": rows, "wall_time_s": wall,
                                 "env_config": env_config_to_dict(cfg)}
            samples[scenario][spec.name] = {"track": track_ss, "gap": gap_ss}
            if bar is not None:
                bar.write(f"{scenario:>6} {spec.name:<24} {n} episodes in {wall:5.1f} s: steady RMS tracking "
                          f"{agg['track_rms_ss']['mean']:.4f} m, gap {agg['gap_rms_ss']['mean']:.4f} m, "
                          f"collisions {agg['collisions']}", file=sys.stderr)
        results["scenarios"][scenario] = {"seeds": seeds, "results": res_sc}
    if bar is not None:
        bar.close()
    for spec in specs:
        entry: dict[str, Any] = {"kind": spec.kind, "path": str(spec.path) if spec.path else None}
        if spec.kind == "learned":
            entry["residual_scale"] = loaded[spec.name].residual_scale
        entry["safety_shield"] = safety_shield if spec.kind == "learned" else None
        results["policies"][spec.name] = entry
    results["meta"] = {"localization": base.localization, "episodes": episodes, "paper_episodes": paper_episodes,
                       "seed_start": seed_start, "max_cycles": base.max_cycles, "task": base.task,
                       "steady_state_exclude_s": STEADY_STATE_EXCLUDE_S,
                       "statistic": "mean ± std over follower-episodes"}
    save_json(out / "results.json", results)
    atomic_write_text(out / "results.md", markdown_report(results))
    with atomic_path(out / "errors.png") as tmp:
        plot_errors(samples, tmp)
    return results


def _fmt(stat: dict[str, float], unit: str) -> str:
    if stat["mean"] is None or not np.isfinite(stat["mean"]):  # no samples (null in results.json)
        return "–"
    if unit == "m":  # the table shows millimetres
        return f"{1e3 * stat['mean']:.1f} ± {1e3 * stat['std']:.1f}"
    return f"{stat['mean']:.1f} ± {stat['std']:.1f}"


def markdown_report(results: dict[str, Any]) -> str:
    meta = results["meta"]
    lines = [f"Localisation `{meta['localization']}`; {meta['statistic']}; steady state leaves out "
             f"{meta['steady_state_exclude_s']:.0f} s after the start and after each set-point change; "
             f"errors in mm (results.json: metres); episode seeds from {meta['seed_start']}.", ""]
    shields = [f"`{name}` {'on' if p['safety_shield'] else 'off'}" for name, p in results["policies"].items()
               if p.get("safety_shield") is not None]
    if shields:
        lines += [f"Safety shield (the speed governor on the learned policy's actions): {', '.join(shields)}; the "
                  "baselines govern their speed themselves.", ""]
    for scenario, block in results["scenarios"].items():
        res = block["results"]
        n_ep = len(block["seeds"])
        lines.append(f"### Scenario `{scenario}` ({n_ep} episode{'s' if n_ep > 1 else ''}, seeds "
                     f"{block['seeds'][0]}–{block['seeds'][-1]})")
        lines.append("")
        header = ["policy"] + [label + (" [mm]" if unit == "m" else "") for _, label, unit in METRICS]
        header.append("collisions")
        lines.append("| " + " | ".join(header) + " |")
        lines.append("|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|")
        for name, r in res.items():
            s = r["summary"]
            cells = [name] + [_fmt(s[key], unit) for key, _, unit in METRICS]
            cells.append(f"{s['collisions']}/{s['follower_episodes']}")
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def plot_errors(samples: dict[str, dict[str, dict[str, list[np.ndarray]]]], path: Path) -> None:
    """Box plots of the steady-state tracking and |gap| errors, one box per policy, per scenario."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    scenarios = list(samples)
    fig = Figure(figsize=(11, 3.6 * len(scenarios)), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(scenarios), 2, squeeze=False)
    for row, scenario in enumerate(scenarios):
        for col, (key, title) in enumerate((("track", "tracking error"), ("gap", "|gap error|"))):
            ax = axes[row][col]
            names = list(samples[scenario])
            data = []
            for name in names:
                parts = samples[scenario][name][key]
                v = np.concatenate(parts) if parts else np.zeros(0)
                v = v[np.isfinite(v)]
                data.append(np.maximum(v, 1e-5) if v.size else np.array([np.nan]))
            ax.boxplot(data, tick_labels=names, whis=(5, 95), showfliers=False)
            ax.set_yscale("log")
            ax.set_ylabel(f"steady-state {title} [m]\n(values < 1e-5 m drawn at 1e-5)")
            ax.set_title(f"{scenario}: {title} (whiskers 5–95 %)")
            ax.grid(True, which="both", axis="y", alpha=0.3)
            for label in ax.get_xticklabels():
                label.set_rotation(15)
    fig.savefig(path, dpi=110)
