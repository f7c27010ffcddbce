"""Train a policy shared by all followers with stable-baselines3 (PPO or SAC).

:func:`train` is what ``platoon train`` runs (see ``platoon train --help``). It writes, in the run
folder: ``model.zip``, ``vecnormalize.pkl``, ``config.json`` (EnvConfig, algorithm,
hyper-parameters, residual scale, seeds, command line), ``train_summary.json`` (timesteps done and
requested, ``interrupted``, wall time, throughput), TensorBoard logs in ``tb/``, checkpoints in
``checkpoints/`` and the periodic evaluation on the validation seeds in ``eval/``
(``evaluations.npz``, ``best_model.zip``).

**Checks first.** Every option and hyper-parameter is validated (:class:`training.config.TrainConfig`)
before any env is built (ValueError naming it). Every model, statistics and JSON file is written
under a temporary name and renamed into place when complete.

**Stopping** (``should_stop()`` true, e.g. the first Ctrl-C of ``platoon train``, or a
``KeyboardInterrupt``) ends learning at the next step and keeps what is done: ``model.zip``,
``vecnormalize.pkl``, ``resume_state.pkl`` (episode-seed generators and the global RNG states SB3
draws from; SAC also ``replay_buffer.pkl``) and ``train_summary.json`` with ``"interrupted": true``
and the timesteps done. :func:`resume` continues that run with its own config.json up to its
requested timesteps (the world states of the episodes in progress are not saved: the resumed run
starts new episodes, the next ones of each world's seed stream; PPO's partial rollout at the
interruption, never trained on, is collected again, so the resumed run ends at the same timesteps
as an uninterrupted one); it refuses a folder that is not a run folder and a run that is complete.
"""

from __future__ import annotations

import dataclasses
import json
import pickle
import platform
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from training.config import (
    CONFIG_FILE,
    MAX_ROLLOUT_STEPS,
    TrainConfig,
    env_config_to_dict,
    save_json,
)
from training.seeds import TRAIN_SEEDS, validation_seeds

__all__ = ["train", "resume", "SUMMARY_FILE", "RESUME_FILE", "RUN_FILES", "EXPERIMENT_FILE", "CURVE_FILE"]

SUMMARY_FILE = "train_summary.json"
EXPERIMENT_FILE = "experiment.toml"
CURVE_FILE = "curve.csv"
RESUME_FILE = "resume_state.pkl"
REPLAY_FILE = "replay_buffer.pkl"
#: files of a run folder (an existing --out holding one of them may be replaced with --overwrite)
RUN_FILES = (CONFIG_FILE, SUMMARY_FILE, "model.zip")


# ---------------------------------------------------------------------- seeds that can be saved
def _train_seeds(seed: int, n_envs: int, state: list[dict] | None = None):
    """The per-world episode-seed generators of :func:`training.vec_env.make_vec_env`, optionally
    continued from a saved state (:func:`_seed_state`)."""
    from training.vec_env import TrainSeeds

    seeds = TrainSeeds(seed, n_envs)
    if state is not None:
        if len(state) != n_envs:
            raise ValueError(f"{RESUME_FILE}: {len(state)} seed generators for {n_envs} worlds")
        for rng, st in zip(seeds._rngs, state):
            rng.bit_generator.state = st
    return seeds


def _seed_state(seeds) -> list[dict]:
    return [rng.bit_generator.state for rng in seeds._rngs]


def _global_rng_state() -> dict[str, Any]:
    import random

    import numpy as np
    import torch

    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}


def _set_global_rng_state(state: dict[str, Any]) -> None:
    import random

    import numpy as np
    import torch

    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


# ---------------------------------------------------------------------- training
def train(cfg: TrainConfig, command: Sequence[str] | None = None, *,
          should_stop: Callable[[], bool] | None = None, on_saved: Callable[[], None] | None = None,
          experiment_text: str | None = None) -> dict[str, Any]:
    """Run one training into the folder ``cfg.out`` (created; ValueError if it exists and is not an
    empty folder); returns the summary written to ``train_summary.json``.

    ``should_stop()`` is polled every step (``platoon train``: the first Ctrl-C); when it is true, or
    on ``KeyboardInterrupt``, the model and the summary (``"interrupted": true``) are saved and
    returned; :func:`resume` continues such a run. ``on_saved()`` is called once every file of the
    run is in place. ``experiment_text``: the resolved experiment file the run comes from, kept as
    ``experiment.toml`` (default: the one :func:`training.experiment.experiment_of` gives for ``cfg``)."""
    out = Path(cfg.out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ValueError(f"--out {out}: exists and is not an empty folder")
    out.mkdir(parents=True, exist_ok=True)
    return _run(cfg, out, command=command, should_stop=should_stop, on_saved=on_saved,
                experiment_text=experiment_text)


def resume(run_dir: str | Path, *, progress: bool = True, torch_threads: int | None = None,
           command: Sequence[str] | None = None, should_stop: Callable[[], bool] | None = None,
           on_saved: Callable[[], None] | None = None) -> dict[str, Any]:
    """Continue the interrupted run in ``run_dir`` (see the module docstring); ValueError if it is
    not a run folder of ``platoon train`` or the run is complete."""
    run = Path(run_dir)
    if not run.is_dir():
        raise ValueError(f"--resume {run}: no such folder")
    missing = [name for name in (CONFIG_FILE, SUMMARY_FILE, "model.zip") if not (run / name).is_file()]
    if missing:
        raise ValueError(f"--resume {run}: not a run folder of `platoon train` (no {', '.join(missing)})")
    try:
        record = json.loads((run / CONFIG_FILE).read_text())
        summary = json.loads((run / SUMMARY_FILE).read_text())
        saved = dict(record["train"])
    except (json.JSONDecodeError, KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f"--resume {run}: unreadable {CONFIG_FILE} or {SUMMARY_FILE} ({exc})") from None
    done = int(summary.get("timesteps", 0))
    target = int(saved.get("timesteps", summary.get("target_timesteps", 0)))
    if not summary.get("interrupted", False) or done >= target:
        raise ValueError(f"--resume {run}: the run is complete ({done} of {target} timesteps); nothing to resume")
    changes: dict[str, Any] = {"out": str(run), "progress": progress}
    if torch_threads is not None:
        changes["torch_threads"] = torch_threads
    try:
        cfg = TrainConfig.from_record(record, str(run / CONFIG_FILE), **changes)
    except KeyError as exc:
        raise ValueError(f"--resume {run}: {CONFIG_FILE} has no {exc}") from None
    state = None
    if (run / RESUME_FILE).is_file():
        with (run / RESUME_FILE).open("rb") as fh:
            state = pickle.load(fh)
    return _run(cfg, run, command=command, resume={"summary": summary, "state": state, "record": record},
                should_stop=should_stop, on_saved=on_saved)


def _run(cfg: TrainConfig, out: Path, *, command: Sequence[str] | None, resume: dict[str, Any] | None = None,
         should_stop: Callable[[], bool] | None = None, on_saved: Callable[[], None] | None = None,
         experiment_text: str | None = None) -> dict[str, Any]:
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from platoon_env.util.files import atomic_write_text, deferred_interrupt
    from training.callbacks import (
        AtomicCheckpointCallback,
        AtomicEvalCallback,
        CurveCallback,
        StopOnRequestCallback,
        ThroughputCallback,
        TqdmCallback,
        save_model,
        save_vecnormalize,
    )
    from training.experiment import dump, experiment_of
    from training.vec_env import make_train_env, make_vec_env

    torch.set_num_threads(cfg.torch_threads)
    set_random_seed(cfg.seed)
    hparams = cfg.algo_hparams()
    state = (resume or {}).get("state")

    seeds = _train_seeds(cfg.seed, cfg.n_envs, state["episode_seeds"] if state else None)
    venv = make_train_env(cfg, seeds)
    n_slots = venv.num_envs
    followers = n_slots // cfg.n_envs
    if cfg.algo == "ppo" and hparams["n_steps"] * n_slots > MAX_ROLLOUT_STEPS:
        venv.close()
        raise ValueError(f"--hparam n_steps={hparams['n_steps']} x {n_slots} VecEnv entries = "
                       f"{hparams['n_steps'] * n_slots} rollout steps, more than {MAX_ROLLOUT_STEPS}")
    env = VecMonitor(venv)
    algo_cls = {"ppo": PPO, "sac": SAC}[cfg.algo]
    if resume is None:
        if cfg.normalize:
            # clip_reward 100 (SB3: 10) keeps the collision penalty whole after scaling
            env = VecNormalize(env, norm_obs=True, norm_reward=True, clip_reward=100.0,
                               gamma=hparams.get("gamma", 0.99))
        try:
            model = algo_cls("MlpPolicy", env, seed=cfg.seed, device="cpu", verbose=0,
                             tensorboard_log=str(out / "tb"), **hparams)
        except (ValueError, TypeError, AssertionError) as exc:
            env.close()
            text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ValueError(f"--hparam: {algo_cls.__name__} rejected the hyper-parameters {cfg.hparams}: "
                           f"{text}") from None
    else:
        if cfg.normalize:
            env = VecNormalize.load(str(out / "vecnormalize.pkl"), env)
            env.training, env.norm_reward = True, True
        model = algo_cls.load(out / "model.zip", env=env, device="cpu")
        model.tensorboard_log = str(out / "tb")
        if cfg.algo == "ppo":  # the partial rollout at the interruption was never trained on: collect it again
            rollout = model.n_steps * n_slots
            model.num_timesteps = (model.num_timesteps // rollout) * rollout
        if cfg.algo == "sac" and (out / REPLAY_FILE).is_file():
            model.load_replay_buffer(out / REPLAY_FILE)
        if state is not None:
            _set_global_rng_state(state["global"])

    if resume is None:
        record = {
            "train": cfg.record(),
            "env_config": env_config_to_dict(cfg.env),
            "mix": [{"name": m.name, "worlds": m.worlds, "env_config": env_config_to_dict(m.env)} for m in cfg.mix],
            "algo_hparams": hparams,
            "slots": n_slots,
            "followers_per_env": followers,
            "seed_ranges": {"train": [TRAIN_SEEDS.start, TRAIN_SEEDS.stop],
                            "validation": validation_seeds(cfg.eval_episodes)},
            "command": list(command) if command is not None else sys.argv,
            "versions": _versions(),
        }
        save_json(out / CONFIG_FILE, record)
        atomic_write_text(out / EXPERIMENT_FILE, experiment_text if experiment_text is not None
                          else dump(experiment_of(cfg)))

    throughput = ThroughputCallback(followers)
    callbacks: list = [StopOnRequestCallback(should_stop or (lambda: False)), throughput,
                       CurveCallback(out / CURVE_FILE, every=max(n_slots * 64, 1024), start=model.num_timesteps)]
    bar = None
    if cfg.progress:
        bar = TqdmCallback(cfg.timesteps, desc=f"{cfg.algo} {cfg.env.localization}", initial=model.num_timesteps)
        callbacks.append(bar)
    if cfg.checkpoint_freq:
        callbacks.append(AtomicCheckpointCallback(cfg.checkpoint_freq, out / "checkpoints",
                                                  save_vecnormalize=cfg.normalize))
    eval_env = None
    if cfg.eval_freq:
        eval_venv = make_vec_env(cfg.env, 1, episode_seeds=validation_seeds(cfg.eval_episodes),
                                 residual_scale=cfg.residual_scale, safety_shield=cfg.safety_shield)
        eval_env = VecMonitor(eval_venv)
        if cfg.normalize:
            eval_env = VecNormalize(eval_env, training=False, norm_obs=True, norm_reward=False)
        eval_cb = AtomicEvalCallback(eval_env, out / "eval", save_vecnormalize=cfg.normalize,
                                     n_eval_episodes=cfg.eval_episodes * eval_venv.num_envs,
                                     eval_freq=max(cfg.eval_freq // n_slots, 1), deterministic=True, verbose=0)
        if resume is not None:
            eval_cb.restore()
            eval_cb.n_calls = model.num_timesteps // n_slots  # keeps the evaluation schedule
        callbacks.append(eval_cb)

    start = int(model.num_timesteps)
    interrupted = False
    t0 = time.perf_counter()
    try:
        model.learn(total_timesteps=cfg.timesteps - start, callback=CallbackList(callbacks), tb_log_name=cfg.algo,
                    reset_num_timesteps=resume is None)
    except KeyboardInterrupt:
        interrupted = True
    interrupted = interrupted or model.num_timesteps < cfg.timesteps
    wall = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    throughput.update()

    done = int(model.num_timesteps)
    previous = (resume or {}).get("summary", {})
    segments = list(previous.get("segments", []))
    if resume is not None and not segments:
        segments.append({"start_timesteps": 0, "end_timesteps": int(previous.get("timesteps", start)),
                         "wall_time_s": previous.get("wall_time_s"), "interrupted": True})
    segments.append({"start_timesteps": start, "end_timesteps": done, "wall_time_s": wall,
                     "interrupted": interrupted})
    summary = {
        "timesteps": done,
        "target_timesteps": cfg.timesteps,
        "interrupted": interrupted,
        "wall_time_s": sum(seg["wall_time_s"] or 0.0 for seg in segments),
        "timesteps_per_s": throughput.timesteps_per_s,
        "env_steps_per_s": throughput.env_steps_per_s,
        "followers_per_env": followers,
        "n_envs": cfg.n_envs,
        "localization": cfg.env.localization,
        "safety_shield": cfg.safety_shield,
        "includes_evaluation_time": bool(cfg.eval_freq),
        "segments": segments,
    }
    if interrupted:
        summary["resume"] = f"platoon train --resume {out}"
    try:
        with deferred_interrupt():  # a Ctrl-C now waits until every file is in place
            save_model(model, out / "model.zip")
            if cfg.normalize:
                save_vecnormalize(env, out / "vecnormalize.pkl")
            if interrupted:
                _save_pickle(out / RESUME_FILE, {"episode_seeds": _seed_state(seeds), "global": _global_rng_state(),
                                                 "timesteps": done})
                if cfg.algo == "sac" and getattr(model, "replay_buffer", None) is not None:
                    from platoon_env.util.files import atomic_path

                    with atomic_path(out / REPLAY_FILE) as tmp:
                        model.save_replay_buffer(tmp)
            else:
                for name in (RESUME_FILE, REPLAY_FILE):
                    (out / name).unlink(missing_ok=True)
            save_json(out / SUMMARY_FILE, summary)
            if on_saved is not None:
                on_saved()  # e.g. the command's replaced run (if any) goes only now
    except KeyboardInterrupt:  # came while saving: everything is saved
        pass
    env.close()
    if eval_env is not None:
        eval_env.close()
    return summary


def _save_pickle(path: Path, data: Any) -> None:
    from platoon_env.util.files import atomic_path

    with atomic_path(path) as tmp, tmp.open("wb") as fh:
        pickle.dump(data, fh)


def _versions() -> dict[str, str]:
    import gymnasium
    import pettingzoo
    import stable_baselines3
    import torch

    from platoon_env import __version__

    return {"python": platform.python_version(), "platoon_env": __version__, "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__, "gymnasium": gymnasium.__version__,
            "pettingzoo": pettingzoo.__version__}
