"""Train a policy shared by all followers with stable-baselines3 (PPO or SAC).

``platoon train ...`` or ``python -m training.train ...`` (same options, see ``--help``). Writes,
in ``--out``: ``model.zip``, ``vecnormalize.pkl``, ``config.json`` (EnvConfig, algorithm,
hyper-parameters, residual scale, seeds, command line), ``train_summary.json`` (wall time,
throughput), TensorBoard logs in ``tb/``, checkpoints in ``checkpoints/`` and the periodic
evaluation on the validation seeds in ``eval/`` (``evaluations.npz``, ``best_model.zip``).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from training.config import (
    ALGOS,
    CONFIG_FILE,
    DEFAULT_RESIDUAL_SCALE,
    TRAIN_REWARD_OVERRIDES,
    TrainConfig,
    env_config_to_dict,
    save_json,
)
from training.seeds import TRAIN_SEEDS, validation_seeds

__all__ = ["train", "add_train_arguments", "config_from_args", "main"]


def _parse_hparam(text: str) -> tuple[str, Any]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def add_train_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--algo", choices=ALGOS, default="ppo", help="SB3 algorithm (default: ppo)")
    p.add_argument("--localization", choices=("ground_truth", "odometry", "slam"), default="ground_truth")
    p.add_argument("--timesteps", type=int, default=200_000,
                   help="follower steps in total (env steps x followers x env copies; default 200000)")
    p.add_argument("--out", required=True, help="run folder (created)")
    p.add_argument("--scenario", default="random", help="training scenario (default: random, 120 s episodes)")
    p.add_argument("--seed", type=int, default=0, help="seeds SB3, torch and the training episode seeds")
    p.add_argument("--residual", nargs="?", type=float, const=DEFAULT_RESIDUAL_SCALE, default=None,
                   metavar="SCALE", help="residual mode: a = clip(a_baseline + SCALE * a_policy) "
                                         f"(SCALE default {DEFAULT_RESIDUAL_SCALE})")
    p.add_argument("--n-envs", type=int, default=16,
                   help="worlds stepped together by the batched simulator (entries = worlds x followers; default 16)")
    p.add_argument("--max-cycles", type=int, default=None, help="cap episodes at this many steps")
    p.add_argument("--no-normalize", dest="normalize", action="store_false",
                   help="no VecNormalize (default: observations and rewards normalised)")
    p.add_argument("--eval-freq", type=int, default=100_000, help="timesteps between evaluations (0: none)")
    p.add_argument("--eval-episodes", type=int, default=4, help="validation episodes per evaluation")
    p.add_argument("--checkpoint-freq", type=int, default=200_000, help="timesteps between checkpoints (0: none)")
    p.add_argument("--torch-threads", type=int, default=1, help="torch CPU threads (default 1)")
    p.add_argument("--hparam", action="append", type=_parse_hparam, default=[], metavar="KEY=VALUE",
                   help="override an algorithm hyper-parameter (JSON value), e.g. --hparam n_steps=512")
    p.add_argument("--reward", action="append", type=_parse_hparam, default=None, metavar="KEY=VALUE",
                   help="override a RewardConfig field for training (default: collision_penalty=1000; "
                        "evaluation always uses the env's default reward)")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    return TrainConfig(out=args.out, algo=args.algo, timesteps=args.timesteps, localization=args.localization,
                       scenario=args.scenario, seed=args.seed, n_envs=args.n_envs,
                       max_cycles=args.max_cycles, residual_scale=args.residual, normalize=args.normalize,
                       eval_freq=args.eval_freq,
                       eval_episodes=args.eval_episodes, checkpoint_freq=args.checkpoint_freq,
                       torch_threads=args.torch_threads, progress=args.progress, hparams=dict(args.hparam),
                       reward={**TRAIN_REWARD_OVERRIDES, **dict(args.reward or [])})


def train(cfg: TrainConfig, command: Sequence[str] | None = None) -> dict[str, Any]:
    """Run one training; returns the summary written to ``train_summary.json``."""
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EvalCallback
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from training.callbacks import SaveVecNormalizeCallback, ThroughputCallback, TqdmCallback
    from training.vec_env import make_vec_env

    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.torch_threads)
    set_random_seed(cfg.seed)
    env_config = cfg.env_config()
    hparams = cfg.algo_hparams()

    venv = make_vec_env(env_config, cfg.n_envs, seed=cfg.seed, residual_scale=cfg.residual_scale)
    n_slots = venv.num_envs
    followers = n_slots // cfg.n_envs
    env = VecMonitor(venv)
    if cfg.normalize:
        # clip_reward 100 (SB3: 10) keeps the collision penalty whole after scaling
        env = VecNormalize(env, norm_obs=True, norm_reward=True, clip_reward=100.0, gamma=hparams.get("gamma", 0.99))

    record = {
        "train": {k: v for k, v in vars(cfg).items()},
        "env_config": env_config_to_dict(env_config),
        "algo_hparams": hparams,
        "slots": n_slots,
        "followers_per_env": followers,
        "seed_ranges": {"train": [TRAIN_SEEDS.start, TRAIN_SEEDS.stop],
                        "validation": validation_seeds(cfg.eval_episodes)},
        "command": list(command) if command is not None else sys.argv,
        "versions": _versions(),
    }
    save_json(out / CONFIG_FILE, record)

    algo_cls = {"ppo": PPO, "sac": SAC}[cfg.algo]
    model = algo_cls("MlpPolicy", env, seed=cfg.seed, device="cpu", verbose=0,
                     tensorboard_log=str(out / "tb"), **hparams)

    throughput = ThroughputCallback(followers)
    callbacks: list = [throughput]
    if cfg.progress:
        callbacks.append(TqdmCallback(cfg.timesteps, desc=f"{cfg.algo} {cfg.localization}"))
    if cfg.checkpoint_freq:
        callbacks.append(CheckpointCallback(max(cfg.checkpoint_freq // n_slots, 1), str(out / "checkpoints"),
                                            name_prefix="model", save_vecnormalize=cfg.normalize))
    eval_env = None
    if cfg.eval_freq:
        eval_venv = make_vec_env(env_config, 1, episode_seeds=validation_seeds(cfg.eval_episodes),
                                 residual_scale=cfg.residual_scale)
        eval_env = VecMonitor(eval_venv)
        if cfg.normalize:
            eval_env = VecNormalize(eval_env, training=False, norm_obs=True, norm_reward=False)
        on_best = SaveVecNormalizeCallback(out / "eval" / "vecnormalize.pkl") if cfg.normalize else None
        callbacks.append(EvalCallback(eval_env, callback_on_new_best=on_best,
                                      n_eval_episodes=cfg.eval_episodes * eval_venv.num_envs,
                                      eval_freq=max(cfg.eval_freq // n_slots, 1),
                                      best_model_save_path=str(out / "eval"), log_path=str(out / "eval"),
                                      deterministic=True, verbose=0))
    t0 = time.perf_counter()
    model.learn(total_timesteps=cfg.timesteps, callback=CallbackList(callbacks), tb_log_name=cfg.algo)
    wall = time.perf_counter() - t0
    model.save(out / "model.zip")
    if cfg.normalize:
        env.save(str(out / "vecnormalize.pkl"))
    summary = {
        "timesteps": int(model.num_timesteps),
        "wall_time_s": wall,
        "timesteps_per_s": throughput.timesteps_per_s,
        "env_steps_per_s": throughput.env_steps_per_s,
        "followers_per_env": followers,
        "n_envs": cfg.n_envs,
        "localization": cfg.localization,
        "includes_evaluation_time": bool(cfg.eval_freq),
    }
    save_json(out / "train_summary.json", summary)
    env.close()
    if eval_env is not None:
        eval_env.close()
    return summary


def _versions() -> dict[str, str]:
    import gymnasium
    import pettingzoo
    import stable_baselines3
    import torch

    from platoon_env import __version__

    return {"python": platform.python_version(), "platoon_env": __version__, "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__, "gymnasium": gymnasium.__version__,
            "pettingzoo": pettingzoo.__version__}


def run_from_args(args: argparse.Namespace, command: Sequence[str] | None = None) -> int:
    cfg = config_from_args(args)
    summary = train(cfg, command)
    print(f"saved {Path(cfg.out) / 'model.zip'}: {summary['timesteps']} timesteps in {summary['wall_time_s']:.0f} s "
          f"({summary['timesteps_per_s']:.0f} follower steps/s, {summary['env_steps_per_s']:.0f} env steps/s)")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    from platoon_env.cli_support import ArgumentParser

    parser = ArgumentParser(prog="python -m training.train", description=__doc__.splitlines()[0])
    add_train_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run_from_args(args, ["python", "-m", "training.train", *(sys.argv[1:] if argv is None else argv)])
    except (ValueError, FileNotFoundError, KeyError, ImportError) as exc:
        print(f"training.train: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
