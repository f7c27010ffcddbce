"""SB3 callbacks of ``platoon train``: a tqdm progress bar (SB3's own needs ``rich``), saving the
VecNormalize statistics with each new best model, and a throughput meter."""

from __future__ import annotations

import time
from pathlib import Path

from stable_baselines3.common.callbacks import BaseCallback

__all__ = ["TqdmCallback", "SaveVecNormalizeCallback", "ThroughputCallback"]


class TqdmCallback(BaseCallback):
    """Progress bar over the total timesteps of ``learn``."""

    def __init__(self, total: int, desc: str = "train") -> None:
        super().__init__()
        self.total = total
        self.desc = desc
        self._bar = None

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        self._bar = tqdm(total=self.total, desc=self.desc, unit="step", mininterval=1.0, dynamic_ncols=True)

    def _on_step(self) -> bool:
        if self._bar is not None:
            self._bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


class SaveVecNormalizeCallback(BaseCallback):
    """Called by ``EvalCallback`` on a new best model: saves the training VecNormalize beside it."""

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.path = Path(path)

    def _on_step(self) -> bool:
        vec_normalize = self.model.get_vec_normalize_env()
        if vec_normalize is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            vec_normalize.save(str(self.path))
        return True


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
        self._update()
        if self.wall_s > 0:
            self.logger.record("time/env_steps_per_s", self.env_steps_per_s)

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self._update()

    def _update(self) -> None:
        self.wall_s = time.perf_counter() - self.t0
        self.timesteps = self.num_timesteps - self.steps0

    @property
    def timesteps_per_s(self) -> float:
        return self.timesteps / self.wall_s if self.wall_s > 0 else float("nan")

    @property
    def env_steps_per_s(self) -> float:
        return self.timesteps_per_s / self.followers_per_env
