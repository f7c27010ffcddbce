"""``platoon train``: train a policy shared by all followers (SB3 PPO or SAC); see
:mod:`training.train` for what a run folder holds.

Every option and ``--hparam`` is validated (:class:`training.config.TrainConfig`) and ``--out``
checked (:class:`platoon_cli.support.OutputDir`) before any env is built: bad input is one line on
stderr and exit status 2, with nothing written. An existing non-empty ``--out`` is refused unless
``--overwrite``, which replaces an earlier run as a whole (moved aside, deleted once the new run has
saved a model, put back if it never does), so old checkpoints never sit beside a new
``config.json``.

**Ctrl-C** stops at the next step (a second Ctrl-C stops at once) and keeps what is done (the
model, its statistics, the resume state and ``train_summary.json`` with ``"interrupted": true``);
the command ends with one line ``platoon train: interrupted: ...`` and exit status 130.
``platoon train --resume DIR`` continues that run with its own config.json up to its requested
``--timesteps``; it refuses a folder that is not a run folder, a run that is complete, and any
option that would change the run (only ``--no-progress`` and ``--torch-threads`` may be given).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from platoon_cli.support import (
    EXIT_STATUS_HELP,
    CliError,
    GracefulInterrupt,
    Interrupted,
    OutputDir,
    int_arg,
    requires,
)
from training.config import (
    ALGOS,
    DEFAULT_RESIDUAL_SCALE,
    MAX_N_ENVS,
    MAX_TIMESTEPS,
    TRAIN_REWARD_OVERRIDES,
    TrainConfig,
)

__all__ = ["add_train_arguments", "config_from_args", "run_from_args", "register_cli", "PROG", "TRAIN_EXTRA"]

PROG = "platoon train"
TRAIN_EXTRA = "needs the train extra: pip install -e '.[train]' (with torch==2.13.0 already installed)"
NOTICE = "stopping at the next step, saving what is done (Ctrl-C again to stop at once)"
#: options --resume accepts (the others would change the run)
_RESUME_OPTIONS = ("progress", "torch_threads")
_DEFAULTS = {f.name: f.default for f in dataclasses.fields(TrainConfig)
             if f.default is not dataclasses.MISSING}


def _parse_hparam(text: str) -> tuple[str, Any]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def add_train_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``platoon train``. Their defaults are None ("not given", so that ``--resume``
    can refuse them); :func:`config_from_args` fills in TrainConfig's defaults."""
    d = _DEFAULTS
    p.epilog = EXIT_STATUS_HELP
    p.add_argument("--algo", choices=ALGOS, default=None, help=f"SB3 algorithm (default: {d['algo']})")
    p.add_argument("--localization", choices=("ground_truth", "odometry", "slam"), default=None,
                   help=f"(default: {d['localization']})")
    p.add_argument("--timesteps", type=int_arg("--timesteps", 1, MAX_TIMESTEPS), default=None,
                   help=f"follower steps in total (env steps x followers x env copies; default {d['timesteps']})")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="run folder (created; checked before any work; must not exist or be empty unless --overwrite)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing run in --out as a whole (its checkpoints, logs and evaluations go)")
    p.add_argument("--resume", default=None, metavar="DIR",
                   help="continue the interrupted run in DIR with its own config up to its --timesteps")
    p.add_argument("--scenario", default=None, help=f"training scenario (default: {d['scenario']}, 120 s episodes)")
    p.add_argument("--seed", type=int_arg("--seed", 0), default=None,
                   help="seeds SB3, torch and the training episode seeds (default 0)")
    p.add_argument("--residual", nargs="?", type=float, const=DEFAULT_RESIDUAL_SCALE, default=None,
                   metavar="SCALE", help="residual mode: a = clip(a_baseline + SCALE * a_policy) "
                                         f"(SCALE default {DEFAULT_RESIDUAL_SCALE}, in (0, 2])")
    p.add_argument("--n-envs", type=int_arg("--n-envs", 1, MAX_N_ENVS), default=None,
                   help=f"worlds stepped together by the batched simulator (entries = worlds x followers; "
                        f"default {d['n_envs']})")
    p.add_argument("--max-cycles", type=int_arg("--max-cycles", 1), default=None,
                   help="cap episodes at this many steps (<= EnvConfig's bound)")
    p.add_argument("--no-normalize", dest="normalize", action="store_false", default=None,
                   help="no VecNormalize (default: observations and rewards normalised)")
    p.add_argument("--eval-freq", type=int_arg("--eval-freq", 0, MAX_TIMESTEPS), default=None,
                   help=f"timesteps between evaluations (0: none; default {d['eval_freq']})")
    p.add_argument("--eval-episodes", type=int_arg("--eval-episodes", 1), default=None,
                   help=f"validation episodes per evaluation (default {d['eval_episodes']})")
    p.add_argument("--checkpoint-freq", type=int_arg("--checkpoint-freq", 0, MAX_TIMESTEPS), default=None,
                   help=f"timesteps between checkpoints (0: none; default {d['checkpoint_freq']})")
    p.add_argument("--torch-threads", type=int_arg("--torch-threads", 1), default=None,
                   help="torch CPU threads (default 1)")
    p.add_argument("--hparam", action="append", type=_parse_hparam, default=None, metavar="KEY=VALUE",
                   help="override an algorithm hyper-parameter (JSON value), e.g. --hparam n_steps=512; "
                        "checked by name, type and range before anything runs")
    p.add_argument("--reward", action="append", type=_parse_hparam, default=None, metavar="KEY=VALUE",
                   help="override a RewardConfig field for training (default: collision_penalty=1000; "
                        "evaluation always uses the env's default reward)")
    p.add_argument("--no-progress", dest="progress", action="store_false", default=None, help="no progress bar")


def _given(args: argparse.Namespace, name: str) -> Any:
    value = getattr(args, name, None)
    return _DEFAULTS.get(name) if value is None else value


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    if args.out is None:
        raise CliError("--out DIR is required (or --resume DIR)")
    return TrainConfig(out=args.out, algo=_given(args, "algo"), timesteps=_given(args, "timesteps"),
                       localization=_given(args, "localization"), scenario=_given(args, "scenario"),
                       seed=_given(args, "seed"), n_envs=_given(args, "n_envs"), max_cycles=args.max_cycles,
                       residual_scale=args.residual, normalize=_given(args, "normalize"),
                       eval_freq=_given(args, "eval_freq"), eval_episodes=_given(args, "eval_episodes"),
                       checkpoint_freq=_given(args, "checkpoint_freq"), torch_threads=_given(args, "torch_threads"),
                       progress=_given(args, "progress"), hparams=dict(args.hparam or []),
                       reward={**TRAIN_REWARD_OVERRIDES, **dict(args.reward or [])})


def run_from_args(args: argparse.Namespace, command: Sequence[str] | None = None) -> int:
    from training.train import RUN_FILES, SUMMARY_FILE, resume, train

    if args.resume is not None:
        given = [f"--{name.replace('_', '-')}" for name, value in vars(args).items()
                 if name in _DEFAULTS and name not in _RESUME_OPTIONS and name != "out" and value not in (None, [])]
        given += [opt for opt, value in (("--out", args.out), ("--overwrite", args.overwrite or None),
                                         ("--max-cycles", args.max_cycles), ("--residual", args.residual),
                                         ("--hparam", args.hparam), ("--reward", args.reward)) if value]
        if given:
            raise CliError(f"--resume continues a run with its own config.json; {', '.join(sorted(set(given)))} "
                           f"cannot be given with it (only --no-progress, --torch-threads)")
        out = Path(args.resume)
        with GracefulInterrupt(PROG, NOTICE) as stop:
            summary = resume(out, progress=_given(args, "progress"), torch_threads=args.torch_threads,
                             command=command, should_stop=lambda: stop.requested)
    else:
        cfg = config_from_args(args)
        out = Path(cfg.out)
        guard = OutputDir(out, overwrite=args.overwrite, signature=RUN_FILES, command=PROG, staged=False)
        with guard, GracefulInterrupt(PROG, NOTICE) as stop:
            summary = train(cfg, command, should_stop=lambda: stop.requested, on_saved=guard.commit)
    if summary["interrupted"]:
        raise Interrupted(f"saved {out / 'model.zip'} after {summary['timesteps']} of {summary['target_timesteps']} "
                          f"timesteps ({SUMMARY_FILE}: \"interrupted\": true); continue with: "
                          f"platoon train --resume {out}")
    print(f"saved {out / 'model.zip'}: {summary['timesteps']} timesteps in {summary['wall_time_s']:.0f} s "
          f"({summary['timesteps_per_s']:.0f} follower steps/s, {summary['env_steps_per_s']:.0f} env steps/s)")
    return 0


def register_cli(subparsers: Any) -> None:
    import training.train as train_module

    p = subparsers.add_parser("train", help="train a policy shared by all followers (SB3 PPO or SAC)",
                              description=f"{__doc__}\n{train_module.__doc__}",
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    add_train_arguments(p)
    p.set_defaults(func=requires("stable_baselines3", TRAIN_EXTRA,
                                 lambda args: run_from_args(args, ["platoon", *args.argv])))
