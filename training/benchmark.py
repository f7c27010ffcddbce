"""The benchmark: every policy on every condition of an experiment, on the same held-out seeds.

A **cell** is one (condition, policy): the condition's episodes (one per seed, seeds disjoint from
training and validation: :mod:`training.seeds`) played by the policy in one batch
(:func:`training.rollout.run_episodes`), scored per follower-episode
(:mod:`training.bench_metrics`). A cell is saved as soon as it is done, as
``DIR/cells/<condition>/<policy>.json`` with its **key** (a SHA-256 of the env it ran, its seeds,
the policy and, for a model, the model files): a later run with the same ``DIR`` skips every cell
whose file has the key it would compute, so an interrupted benchmark continues where it stopped
and a benchmark grows cell by cell. A file with another key is refused (``overwrite`` replaces it).

When every cell is there, :func:`training.bench_report.write_report` writes ``results.json``
(marl-eval's format: environment ``"platoon"``, task = condition, algorithm = policy, run = held-out
episode ``seed_<episode seed>``, one value per follower), ``results.md`` and ``plots/``. The same
cells give the same ``results.json`` byte for byte (times live in ``benchmark.json``).

Cells run in this process (``jobs=1``), in ``jobs`` worker processes, or as Ray tasks
(``ray_address``: ``"local"`` starts a local Ray with ``jobs`` CPUs; anything else is
``ray.init(address=...)``, e.g. ``"auto"`` on a cluster node). Suites are experiment files:
``--suite quick`` is ``training/suites/quick.toml`` (:func:`suite_path`).
"""

from __future__ import annotations

import hashlib
import importlib
import json
import multiprocessing
import os
import re
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from platoon_env.config import EnvConfig

__all__ = ["Cell", "Plan", "plan_benchmark", "run_benchmark", "suite_path", "SUITES", "CELLS_DIR",
           "BENCHMARK_FILES", "learned_policies", "check_out"]

SUITES_DIR = Path(__file__).resolve().parent / "suites"
SUITES = ("quick", "full")
CELLS_DIR = "cells"
#: files of a benchmark folder (an existing non-empty DIR must hold one of them)
BENCHMARK_FILES = ("benchmark.json", "experiment.toml", CELLS_DIR, "results.json")
CELL_VERSION = 1  # bump when the metrics change: older cells then have another key
SLAM_COST = 4.0  # [-] a SLAM follower-step costs about this many ground-truth ones (for the ETA)
_POLL_S = 0.2


def suite_path(name: str) -> Path:
    """The experiment file of the suite ``name`` (``training/suites/<name>.toml``)."""
    if name not in SUITES:
        raise ValueError(f"--suite must be one of {SUITES}, got {name!r}")
    path = SUITES_DIR / f"{name}.toml"
    if not path.is_file():
        raise FileNotFoundError(f"--suite {name}: {path} is not installed (the suites live in training/suites/ of the "
                                "source tree); pass the suite's file with --config")
    return path


@dataclass(frozen=True)
class Cell:
    """One (condition, policy) of a benchmark: ``config`` is the env the policy is scored on."""

    condition: Any  # training.experiment.Condition
    policy: Any  # training.rollout.PolicySpec
    config: EnvConfig

    @property
    def key(self) -> str:
        from training.config import env_config_to_dict

        p = self.policy
        data = {"version": CELL_VERSION, "env": env_config_to_dict(self.config), "seeds": list(self.condition.seeds),
                "policy": {"kind": p.kind, "source": p.source if p.kind != "model" else None,
                           "model_sha256": p.fingerprint, "safety_shield": p.safety_shield}}
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()

    def path(self, out: Path) -> Path:
        safe = re.sub(r"[^A-Za-z0-9_.-]", "_", self.policy.name)
        if safe != self.policy.name:
            safe += "-" + hashlib.sha256(self.policy.name.encode()).hexdigest()[:8]
        return Path(out) / CELLS_DIR / self.condition.name / f"{safe}.json"

    @property
    def weight(self) -> float:
        """Relative cost (episodes x followers, SLAM weighted) for the progress bar's ETA."""
        from platoon_env.task.scenarios import get_scenario

        n = self.config.n_followers or get_scenario(self.config.scenario).n_followers
        return len(self.condition.seeds) * n * (SLAM_COST if self.config.localization == "slam" else 1.0)


@dataclass(frozen=True)
class Plan:
    """The experiment, its policies (in table order) and every cell (conditions x policies)."""

    experiment: Any
    policies: tuple
    cells: tuple[Cell, ...]


def learned_policies(runs: str | Path, shield: bool) -> list:
    """The models of ``--runs DIR``: one run folder of ``platoon train``, or a multi-seed folder
    (one policy ``learned.seed_<k>`` per seed with a model)."""
    from training.multiseed import is_seed_folder, seed_folder
    from training.rollout import resolve_policy

    folder = Path(runs)
    if (folder / "model.zip").is_file():
        return [resolve_policy(str(folder), shield, name="learned")]
    if is_seed_folder(folder):
        from training.experiment import load

        seeds = load(folder / "experiment.toml").train.seeds
        found = [resolve_policy(str(seed_folder(folder, s)), shield, name=f"learned.seed_{s}") for s in seeds
                 if (seed_folder(folder, s) / "model.zip").is_file()]
        if found:
            return found
    raise ValueError(f"--runs {folder}: no model (neither a run folder of `platoon train` nor a folder of seed runs "
                     "with a model.zip)")


def _policy_specs(condition, extra: Sequence[str], runs: str | Path | None) -> list:
    from training.policy import LEARNED, SHIPPED, shipped_policy_names
    from training.rollout import resolve_policy

    out = []
    for spec in list(condition.policies) + [p for p in extra if p not in condition.policies]:
        if spec == SHIPPED:
            out.extend(resolve_policy(name, condition.safety_shield) for name in shipped_policy_names())
        elif spec == LEARNED:
            if runs is None:
                raise ValueError(f"evaluation.conditions[{condition.name}].policies: 'learned' needs the runs of "
                                 "[train]: give --runs DIR (the --out of platoon train --config FILE)")
            out.extend(learned_policies(runs, condition.safety_shield))
        else:
            out.append(resolve_policy(spec, condition.safety_shield))
    return out


def _unique(specs: list) -> list:
    """Distinct labels: a repeated one gets ``#2``, ``#3``..."""
    from dataclasses import replace

    seen: dict[str, int] = {}
    out = []
    for s in specs:
        n = seen.get(s.name, 0) + 1
        seen[s.name] = n
        out.append(s if n == 1 else replace(s, name=f"{s.name}#{n}"))
    return out


def plan_benchmark(experiment, *, extra_policies: Sequence[str] = (), runs: str | Path | None = None,
                   only: Sequence[str] = ()) -> Plan:
    """Every cell of ``experiment`` (its conditions, or those named in ``only``) x its policies
    (plus ``extra_policies``); ValueError when the conditions differ in seeds or policies (the
    statistics compare policies over conditions on the same episodes)."""
    from training.rollout import policy_env

    conditions = list(experiment.conditions)
    if only:
        names = [c.name for c in conditions]
        unknown = [n for n in only if n not in names]
        if unknown:
            raise ValueError(f"--condition {unknown[0]}: no such condition; the conditions are {names}")
        conditions = [c for c in conditions if c.name in only]
    first = conditions[0]
    for c in conditions[1:]:
        if c.seeds != first.seeds:
            raise ValueError(f"evaluation.conditions[{c.name}].seeds differ from [{first.name}]'s: a benchmark plays "
                             "every condition on the same held-out episodes")
        if c.policies != first.policies or c.safety_shield != first.safety_shield:
            raise ValueError(f"evaluation.conditions[{c.name}]: its policies or safety_shield differ from "
                             f"[{first.name}]'s: a benchmark runs every policy on every condition")
    policies = tuple(_unique(_policy_specs(first, extra_policies, runs)))
    cells = tuple(Cell(c, p, policy_env(p, c.env)) for c in conditions for p in policies)
    return Plan(experiment, policies, cells)


# ---------------------------------------------------------------------- one cell
def run_cell(cell: Cell) -> dict[str, Any]:
    """Play and score one cell; its JSON content."""
    import numpy as np

    from training.bench_metrics import follower_metrics
    from training.rollout import run_episodes

    t0 = time.perf_counter()
    arrays = run_episodes(cell.policy, cell.config, cell.condition.seeds)
    metrics = follower_metrics(arrays)
    values = {key: [[None if not np.isfinite(x) else float(x) for x in row] for row in m.tolist()]
              for key, m in metrics.items()}
    return {"condition": cell.condition.name, "policy": cell.policy.name, "key": cell.key,
            "seeds": list(cell.condition.seeds), "agents": arrays.agents, "metrics": values,
            "safety_shield": cell.policy.shield_text, "wall_time_s": time.perf_counter() - t0}


def _save_cell(cell: Cell, out: Path, data: dict[str, Any]) -> None:
    from platoon_env.util.files import atomic_save_json

    path = cell.path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_save_json(path, data)


def load_cell(cell: Cell, out: Path) -> dict[str, Any] | None:
    """The saved content of ``cell`` in ``out`` if its key matches, None if it is not there;
    ValueError if a file with another key is."""
    path = cell.path(out)
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, OSError):
        return None  # a damaged cell (cannot happen with the atomic writes; recomputed)
    if data.get("key") != cell.key:
        raise ValueError(f"--out {out}: {path.relative_to(out)} holds results of another setup (the condition's env, "
                         "its seeds or the policy changed); pass --overwrite to recompute it, or use another --out")
    return data


def check_out(out: Path, plan: Plan, overwrite: bool) -> list[Cell]:
    """The cells still to run; ValueError (before any work) if ``out`` is a file, a folder that is
    not a benchmark's, or holds cells of another setup (unless ``overwrite``: they are recomputed)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not any((out / name).exists() for name in BENCHMARK_FILES):
        raise ValueError(f"--out {out} is not empty and does not look like a benchmark folder (none of "
                         f"{', '.join(BENCHMARK_FILES)}); choose another folder")
    todo = []
    for cell in plan.cells:
        try:
            if load_cell(cell, out) is None:
                todo.append(cell)
        except ValueError:
            if not overwrite:
                raise
            todo.append(cell)
    return todo


# ---------------------------------------------------------------------- running many cells
def _init_worker(imports: Sequence[str], threads: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    import numba
    import torch

    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    torch.set_num_threads(1)
    for module in imports:
        importlib.import_module(module)


def _ray_cell(cell: Cell, imports: Sequence[str]) -> dict[str, Any]:
    for module in imports:
        importlib.import_module(module)
    return run_cell(cell)


class _Inline:
    """Cells one after the other in this process."""

    def __init__(self) -> None:
        self.queue: list[Cell] = []

    def submit(self, cell: Cell) -> None:
        self.queue.append(cell)

    def busy(self) -> int:
        return len(self.queue)

    def done(self) -> list[tuple[Cell, dict[str, Any]]]:
        return [(cell, run_cell(cell)) for cell in [self.queue.pop(0)]] if self.queue else []

    def close(self, force: bool) -> None:
        self.queue.clear()


class _Pool:
    """Cells in ``jobs`` worker processes (spawned: no state shared with this one)."""

    def __init__(self, jobs: int, imports: Sequence[str]) -> None:
        ctx = multiprocessing.get_context("spawn")
        threads = max(1, (os.cpu_count() or 1) // jobs)
        self.pool = ctx.Pool(jobs, initializer=_init_worker, initargs=(list(imports), threads))
        self.pending: list[tuple[Cell, Any]] = []

    def submit(self, cell: Cell) -> None:
        self.pending.append((cell, self.pool.apply_async(run_cell, (cell,))))

    def busy(self) -> int:
        return len(self.pending)

    def done(self) -> list[tuple[Cell, dict[str, Any]]]:
        ready = [(c, r) for c, r in self.pending if r.ready()]
        self.pending = [(c, r) for c, r in self.pending if not r.ready()]
        if not ready:
            time.sleep(_POLL_S)
        return [(c, r.get()) for c, r in ready]

    def close(self, force: bool) -> None:
        if force:
            self.pool.terminate()
        else:
            self.pool.close()
        self.pool.join()


class _Ray:
    """Cells as Ray tasks (one CPU each)."""

    def __init__(self, address: str, jobs: int, imports: Sequence[str]) -> None:
        import ray

        self.ray = ray
        self.started = not ray.is_initialized()
        if self.started:
            if address == "local":
                ray.init(num_cpus=jobs, include_dashboard=False, configure_logging=False, log_to_driver=False)
            else:
                ray.init(address=address, configure_logging=False, log_to_driver=False)
        self.task = ray.remote(num_cpus=1)(_ray_cell)
        self.imports = list(imports)
        self.pending: dict[Any, Cell] = {}

    def submit(self, cell: Cell) -> None:
        self.pending[self.task.remote(cell, self.imports)] = cell

    def busy(self) -> int:
        return len(self.pending)

    def done(self) -> list[tuple[Cell, dict[str, Any]]]:
        ready, _ = self.ray.wait(list(self.pending), num_returns=1, timeout=_POLL_S)
        return [(self.pending.pop(ref), self.ray.get(ref)) for ref in ready]

    def close(self, force: bool) -> None:
        if force:
            for ref in self.pending:
                self.ray.cancel(ref, force=True)
        self.pending.clear()
        if self.started:
            self.ray.shutdown()


def _executor(jobs: int, ray_address: str | None, imports: Sequence[str]):
    if ray_address is not None:
        return _Ray(ray_address, jobs, imports)
    return _Pool(jobs, imports) if jobs > 1 else _Inline()


def _bar(cells: Sequence[Cell], total_cells: int, progress: bool):
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=sum(c.weight for c in cells), desc=f"benchmark {total_cells - len(cells)}/{total_cells} cells",
                mininterval=1.0, file=sys.stderr, bar_format="{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}]")


def run_cells(todo: Sequence[Cell], out: Path, *, jobs: int = 1, ray_address: str | None = None,
              imports: Sequence[str] = (), should_stop: Callable[[], bool] | None = None, progress: bool = True,
              total: int | None = None) -> int:
    """Run the cells ``todo`` (longest first), each saved in ``out`` when done; returns how many
    were done. ``should_stop()`` true: no further cell starts, the running ones finish."""
    stop = should_stop or (lambda: False)
    queue = sorted(todo, key=lambda c: -c.weight)
    total = len(todo) if total is None else total
    bar = _bar(queue, total, progress)
    executor = _executor(jobs, ray_address, imports)
    finished, slots = 0, max(jobs, 1)
    try:
        while queue or executor.busy():
            while queue and executor.busy() < slots and not stop():
                executor.submit(queue.pop(0))
            if stop():
                queue.clear()
            for cell, data in executor.done():
                _save_cell(cell, out, data)
                finished += 1
                if bar is not None:
                    bar.set_description_str(f"benchmark {total - len(todo) + finished}/{total} cells", refresh=False)
                    bar.update(cell.weight)
        executor.close(force=False)
    except BaseException:
        executor.close(force=True)
        raise
    finally:
        if bar is not None:
            bar.close()
    return finished


def run_benchmark(plan: Plan, out: Path, *, jobs: int = 1, ray_address: str | None = None,
                  imports: Sequence[str] = (), should_stop: Callable[[], bool] | None = None, progress: bool = True,
                  overwrite: bool = False, command: Sequence[str] | None = None) -> dict[str, Any]:
    """Run every cell of ``plan`` not already in ``out`` and, when all are there, write the report;
    returns ``{"done": cells run now, "skipped": cells found, "total": n, "complete": bool}``."""
    from platoon_env.util.files import atomic_save_json, atomic_write_text
    from training.bench_report import write_report
    from training.experiment import dump

    out = Path(out)
    todo = check_out(out, plan, overwrite)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "experiment.toml", dump(plan.experiment))
    t0 = time.perf_counter()
    done = run_cells(todo, out, jobs=jobs, ray_address=ray_address, imports=imports, should_stop=should_stop,
                     progress=progress, total=len(plan.cells))
    wall = time.perf_counter() - t0
    cells = [load_cell(c, out) for c in plan.cells]
    complete = all(c is not None for c in cells)
    summary = {"done": done, "skipped": len(plan.cells) - len(todo), "total": len(plan.cells), "complete": complete,
               "wall_time_s": wall}
    meta = {"name": plan.experiment.name, "command": list(command) if command is not None else None,
            "complete": complete, "wall_time_s_this_run": wall, "jobs": jobs, "ray": ray_address,
            "cells": [{"condition": c.condition.name, "policy": c.policy.name, "key": c.key,
                       "wall_time_s": (d or {}).get("wall_time_s")} for c, d in zip(plan.cells, cells)],
            "policies": {p.name: {"kind": p.kind, "source": p.source, "path": p.path, "shield": p.shield_text,
                                  "model_sha256": p.fingerprint or None} for p in plan.policies}}
    atomic_save_json(out / "benchmark.json", meta)
    if complete:
        write_report(plan, cells, out, command)
    return summary
