"""Independent training runs of one experiment, one per seed (``platoon train --seeds 0-4``).

The folder ``out`` holds ``experiment.toml`` (the resolved experiment, every seed) and one run
folder of :func:`training.train.train` per seed, ``out/seed_<k>`` (its own ``experiment.toml``
names only its seed), plus ``curves.csv`` / ``curves.png`` over the seeds
(:func:`training.curves.write_curves`) once the runs are done.

``jobs > 1`` trains that many seeds at a time, each in a worker process (started by ``spawn``,
importing the ``--import`` modules first; each worker's numba threads share the cores: cores //
jobs each). The first Ctrl-C asks every running run to stop at its next step and save (the
queued seeds are not started); :func:`resume_seeds` then continues every seed that is not
complete and starts those never started.
"""

from __future__ import annotations

import dataclasses
import importlib
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["train_seeds", "resume_seeds", "is_seed_folder", "seed_folder", "SEED_FOLDER_FILES"]

#: files of a multi-seed training folder (an existing --out holding one may be replaced with --overwrite)
SEED_FOLDER_FILES = ("experiment.toml", "curves.csv")
_POLL_S = 0.5
_EVENT: Any = None  # the stop request, in a worker process


def seed_folder(out: Path, seed: int) -> Path:
    return Path(out) / f"seed_{seed}"


def is_seed_folder(path: Path) -> bool:
    """Whether ``path`` is the folder of a multi-seed training (``experiment.toml`` and no run of its own)."""
    path = Path(path)
    return (path / "experiment.toml").is_file() and not (path / "config.json").is_file()


def _not_started(cfg) -> dict[str, Any]:
    return {"timesteps": 0, "target_timesteps": cfg.timesteps, "interrupted": True, "not_started": True}


def _task(job: tuple[str, Any, dict[str, Any]], should_stop: Callable[[], bool]) -> dict[str, Any]:
    """Run one seed: ``("train", TrainConfig, kw)`` or ``("resume", folder, kw)``."""
    from training.train import resume, train

    kind, target, kw = job
    if should_stop():
        return _not_started(target) if kind == "train" else {"interrupted": True, "not_started": True}
    if kind == "train":
        return train(target, kw["command"], should_stop=should_stop, experiment_text=kw["experiment_text"])
    return resume(target, progress=kw["progress"], torch_threads=kw["torch_threads"], command=kw["command"],
                  should_stop=should_stop)


def _worker_init(imports: Sequence[str], event: Any, threads: int) -> None:
    global _EVENT
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and tells the runs through `event`
    _EVENT = event
    import numba

    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    for module in imports:
        importlib.import_module(module)


def _worker_run(job: tuple[str, Any, dict[str, Any]]) -> dict[str, Any]:
    return _task(job, _EVENT.is_set)


def _run_jobs(jobs: dict[int, tuple], n_jobs: int, imports: Sequence[str], should_stop: Callable[[], bool],
              on_saved: Callable[[], None] | None) -> dict[int, dict[str, Any]]:
    """Every job (seed -> job), ``n_jobs`` at a time; ``on_saved`` once the first run has saved."""
    results: dict[int, dict[str, Any]] = {}
    if n_jobs <= 1 or len(jobs) <= 1:
        for seed, job in jobs.items():
            results[seed] = _task(job, should_stop)
            if on_saved is not None and not results[seed].get("not_started"):
                on_saved()
                on_saved = None
        return results
    ctx = multiprocessing.get_context("spawn")
    event = ctx.Event()
    threads = max(1, (os.cpu_count() or 1) // n_jobs)
    pool = ctx.Pool(min(n_jobs, len(jobs)), initializer=_worker_init, initargs=(list(imports), event, threads))
    try:
        pending = {seed: pool.apply_async(_worker_run, (job,)) for seed, job in jobs.items()}
        while pending:
            if should_stop():
                event.set()
            for seed in [s for s, r in pending.items() if r.ready()]:
                results[seed] = pending.pop(seed).get()
                _say_done(seed, results[seed])
                if on_saved is not None and not results[seed].get("not_started"):
                    on_saved()
                    on_saved = None
            time.sleep(_POLL_S)
        pool.close()
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.join()
    return results


def _say_done(seed: int, summary: dict[str, Any]) -> None:
    import sys

    if summary.get("not_started"):
        print(f"seed {seed}: not started", file=sys.stderr)
    else:
        state = "interrupted" if summary["interrupted"] else "done"
        print(f"seed {seed}: {state}, {summary['timesteps']} of {summary['target_timesteps']} timesteps in "
              f"{summary.get('wall_time_s', 0.0):.0f} s", file=sys.stderr)


def _finish(out: Path, seeds: Sequence[int], results: dict[int, dict[str, Any]]) -> dict[str, Any]:
    from training.curves import write_curves

    runs = {s: seed_folder(out, s) for s in seeds if (seed_folder(out, s) / "config.json").is_file()}
    written = write_curves(out, runs) if runs else []
    return {"runs": {s: results[s] for s in seeds}, "curves": [str(p) for p in written]}


def _seed_jobs(experiment, out: Path, seeds: Sequence[int], kw: dict[str, Any], progress: bool,
               torch_threads: int | None) -> dict[int, tuple]:
    from training.experiment import dump

    jobs = {}
    for seed in seeds:
        cfg = experiment.train_config(seed, str(seed_folder(out, seed)))
        cfg = dataclasses.replace(cfg, progress=progress, torch_threads=torch_threads or cfg.torch_threads)
        one = dataclasses.replace(experiment, train=dataclasses.replace(experiment.train, seeds=(seed,)))
        jobs[seed] = ("train", cfg, {**kw, "experiment_text": dump(one)})
    return jobs


def train_seeds(experiment, out: Path, *, jobs: int = 1, command: Sequence[str] | None = None,
                imports: Sequence[str] = (), should_stop: Callable[[], bool] | None = None, progress: bool = True,
                torch_threads: int | None = None, on_saved: Callable[[], None] | None = None) -> dict[str, Any]:
    """Train every seed of ``experiment.train.seeds`` into ``out/seed_<k>`` (``out`` created or
    empty); returns ``{"runs": {seed: summary}, "curves": [files]}``."""
    from platoon_env.util.files import atomic_write_text
    from training.experiment import dump

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "experiment.toml", dump(experiment))
    seeds = list(experiment.train.seeds)
    kw = {"command": command, "progress": progress and jobs <= 1, "torch_threads": torch_threads}
    plan = _seed_jobs(experiment, out, seeds, kw, progress and jobs <= 1, torch_threads)
    results = _run_jobs(plan, jobs, imports, should_stop or (lambda: False), on_saved)
    return _finish(out, seeds, results)


def resume_seeds(out: Path, *, jobs: int = 1, command: Sequence[str] | None = None, imports: Sequence[str] = (),
                 should_stop: Callable[[], bool] | None = None, progress: bool = True,
                 torch_threads: int | None = None) -> dict[str, Any]:
    """Continue the multi-seed training in ``out``: resume every interrupted seed run, train every
    seed never started; ValueError if every seed is complete."""
    import json

    from training.experiment import load

    out = Path(out)
    experiment = load(out / "experiment.toml")
    seeds = list(experiment.train.seeds)
    kw = {"command": command, "progress": progress and jobs <= 1, "torch_threads": torch_threads}
    fresh = _seed_jobs(experiment, out, seeds, kw, progress and jobs <= 1, torch_threads)
    plan: dict[int, tuple] = {}
    for seed in seeds:
        folder = seed_folder(out, seed)
        summary_path = folder / "train_summary.json"
        if summary_path.is_file():
            if json.loads(summary_path.read_text()).get("interrupted", False):
                plan[seed] = ("resume", folder, kw)
        elif not folder.exists() or not any(folder.iterdir()):
            plan[seed] = fresh[seed]
        else:
            raise ValueError(f"--resume {out}: {folder} is neither a run folder nor empty; remove it to train "
                             f"seed {seed} anew")
    if not plan:
        raise ValueError(f"--resume {out}: every seed ({', '.join(map(str, seeds))}) is complete; nothing to resume")
    results = _run_jobs(plan, jobs, imports, should_stop or (lambda: False), None)
    for seed in seeds:
        if seed not in results:
            results[seed] = json.loads((seed_folder(out, seed) / "train_summary.json").read_text())
    return _finish(out, seeds, results)
