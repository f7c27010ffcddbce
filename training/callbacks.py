"""SB3 callbacks of ``platoon train``: a tqdm progress bar (SB3's own needs ``rich``), checkpoints
and periodic evaluations written atomically (a temporary name renamed into place, so Ctrl-C never
leaves a half-written zip), a graceful stop on Ctrl-C, and a throughput meter."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

from platoon_env.util.files import atomic_path, atomic_write_text, temp_path

__all__ = ["TqdmCallback", "SaveVecNormalizeCallback", "ThroughputCallback", "StopOnRequestCallback",
           "AtomicCheckpointCallback", "AtomicEvalCallback", "CurveCallback", "read_curve", "CURVE_COLUMNS",
           "save_model", "save_vecnormalize"]

#: columns of the learning curve (``curve.csv``): timesteps, then the mean return and length of the
#: latest training episodes (SB3's ``ep_info_buffer``: up to 100 follower-episodes) and their number
CURVE_COLUMNS = ("timesteps", "return_mean", "length_mean", "episodes")


def save_model(model: Any, path: Path) -> Path:
    """``model.save`` to a temporary ``.zip`` renamed to ``path``."""
    with atomic_path(path) as tmp:
        model.save(tmp)
    return Path(path)


def save_vecnormalize(vec_normalize: Any, path: Path) -> Path:
    with atomic_path(path) as tmp:
        vec_normalize.save(str(tmp))
    return Path(path)


class TqdmCallback(BaseCallback):
    """Progress bar over the total timesteps of the run (``initial``: timesteps already done)."""

    def __init__(self, total: int, desc: str = "train", initial: int = 0) -> None:
        super().__init__()
        self.total = total
        self.desc = desc
        self.initial = initial
        self._bar = None

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        self._bar = tqdm(total=self.total, initial=self.initial, desc=self.desc, unit="step", mininterval=1.0,
                         dynamic_ncols=True)

    def _on_step(self) -> bool:
        if self._bar is not None:
            self._bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        self.close()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


class StopOnRequestCallback(BaseCallback):
    """Ends ``learn`` at the next step once ``should_stop()`` is true (``platoon train``: the first
    Ctrl-C)."""

    def __init__(self, should_stop: Callable[[], bool]) -> None:
        super().__init__()
        self.should_stop = should_stop

    def _on_step(self) -> bool:
        return not self.should_stop()


class SaveVecNormalizeCallback(BaseCallback):
    """Called by ``EvalCallback`` on a new best model: saves the training VecNormalize beside it."""

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.path = Path(path)

    def _on_step(self) -> bool:
        vec_normalize = self.model.get_vec_normalize_env()
        if vec_normalize is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            save_vecnormalize(vec_normalize, self.path)
        return True


class AtomicCheckpointCallback(BaseCallback):
    """Saves ``folder/model_<N>_steps.zip`` (+ ``model_vecnormalize_<N>_steps.pkl``) whenever the
    timesteps cross a multiple of ``every`` (so a resumed run keeps the schedule), each file written
    atomically. Names as SB3's ``CheckpointCallback`` (``training.policy`` finds the statistics)."""

    def __init__(self, every: int, folder: Path, save_vecnormalize: bool = False) -> None:
        super().__init__()
        self.every = int(every)
        self.folder = Path(folder)
        self.save_vecnormalize = save_vecnormalize
        self._done = 0

    def _on_training_start(self) -> None:
        self._done = self.num_timesteps // self.every

    def _on_step(self) -> bool:
        if self.num_timesteps // self.every > self._done:
            self._done = self.num_timesteps // self.every
            self.folder.mkdir(parents=True, exist_ok=True)
            save_model(self.model, self.folder / f"model_{self.num_timesteps}_steps.zip")
            vec_normalize = self.model.get_vec_normalize_env()
            if self.save_vecnormalize and vec_normalize is not None:
                save_vecnormalize(vec_normalize, self.folder / f"model_vecnormalize_{self.num_timesteps}_steps.pkl")
        return True


class AtomicEvalCallback(EvalCallback):
    """SB3's ``EvalCallback`` writing ``folder/evaluations.npz``, ``folder/best_model.zip`` and (with
    ``save_vecnormalize``) ``folder/vecnormalize.pkl`` atomically; :meth:`restore` continues the
    evaluations of an interrupted run (their history and best mean reward)."""

    def __init__(self, eval_env: Any, folder: Path, save_vecnormalize: bool = False, **kwargs: Any) -> None:
        super().__init__(eval_env, best_model_save_path=None, log_path=str(folder), **kwargs)
        self.folder = Path(folder)
        self.final_npz = self.folder / "evaluations.npz"
        self.save_vecnormalize = save_vecnormalize

    def restore(self) -> None:
        if not self.final_npz.is_file():
            return
        with np.load(self.final_npz) as data:
            self.evaluations_timesteps = [int(t) for t in data["timesteps"]]
            self.evaluations_results = [list(r) for r in data["results"]]
            self.evaluations_length = [list(r) for r in data["ep_lengths"]]
        if self.evaluations_results:
            self.best_mean_reward = float(max(np.mean(r) for r in self.evaluations_results))

    def _on_step(self) -> bool:
        best = self.best_mean_reward
        tmp = temp_path(self.final_npz)
        self.log_path = str(tmp)  # SB3 np.savez-es the evaluations here (the name ends in .npz: kept)
        try:
            cont = super()._on_step()
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        finally:
            self.log_path = str(self.final_npz)
        if tmp.exists():
            os.replace(tmp, self.final_npz)
        if self.best_mean_reward > best:
            self._save_best()
        return cont

    def _save_best(self) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        save_model(self.model, self.folder / "best_model.zip")
        vec_normalize = self.model.get_vec_normalize_env()
        if self.save_vecnormalize and vec_normalize is not None:
            save_vecnormalize(vec_normalize, self.folder / "vecnormalize.pkl")


class ThroughputCallback(BaseCallback):
    """Measures timesteps per second over the whole run (rollouts and updates) and logs
    ``time/env_steps_per_s`` (steps of the multi-agent env: timesteps / followers per copy)."""

    def __init__(self, followers_per_env: int) -> None:
        super().__init__()
        self.followers_per_env = followers_per_env
        self.t0 = 0.0
        self.steps0 = 0
        self.wall_s = 0.0
        self.timesteps = 0

    def _on_training_start(self) -> None:
        self.t0 = time.perf_counter()
        self.steps0 = self.num_timesteps

    def _on_rollout_end(self) -> None:
        self.update()
        if self.wall_s > 0:
            self.logger.record("time/env_steps_per_s", self.env_steps_per_s)

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self.update()

    def update(self) -> None:
        self.wall_s = time.perf_counter() - self.t0
        self.timesteps = self.num_timesteps - self.steps0

    @property
    def timesteps_per_s(self) -> float:
        return self.timesteps / self.wall_s if self.wall_s > 0 else float("nan")

    @property
    def env_steps_per_s(self) -> float:
        return self.timesteps_per_s / self.followers_per_env


def read_curve(path: Path) -> np.ndarray:
    """The rows of a ``curve.csv`` as an array ``(rows, len(CURVE_COLUMNS))`` (empty if none)."""
    path = Path(path)
    if not path.is_file():
        return np.zeros((0, len(CURVE_COLUMNS)))
    lines = path.read_text().splitlines()
    if not lines or tuple(lines[0].split(",")) != CURVE_COLUMNS:
        raise ValueError(f"{path}: not a learning curve (header {CURVE_COLUMNS})")
    rows = [[float(x) for x in line.split(",")] for line in lines[1:] if line.strip()]
    return np.array(rows).reshape(-1, len(CURVE_COLUMNS))


class CurveCallback(BaseCallback):
    """The learning curve: every ``every`` timesteps (checked at the end of each rollout) a row of
    :data:`CURVE_COLUMNS` is added to ``path`` (the file rewritten atomically). A resumed run
    (``start`` > 0) keeps the rows up to ``start`` and continues them."""

    def __init__(self, path: Path, every: int, start: int = 0) -> None:
        super().__init__()
        self.path = Path(path)
        self.every = int(every)
        self.rows = [r for r in read_curve(self.path).tolist() if r[0] <= start] if start else []
        self._last = int(self.rows[-1][0]) if self.rows else 0

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        if self.num_timesteps - self._last >= self.every:
            self._record()

    def _on_training_end(self) -> None:
        if self.num_timesteps > self._last:
            self._record()

    def _record(self) -> None:
        infos = list(self.model.ep_info_buffer or [])
        if not infos:
            return
        self._last = int(self.num_timesteps)
        self.rows.append([self._last, float(np.mean([i["r"] for i in infos])),
                          float(np.mean([i["l"] for i in infos])), len(infos)])
        body = "\n".join(",".join(f"{int(v)}" if k in (0, 3) else repr(float(v)) for k, v in enumerate(row))
                         for row in self.rows)
        atomic_write_text(self.path, ",".join(CURVE_COLUMNS) + "\n" + body + "\n")
