"""``platoon train``: train a policy shared by all followers (SB3 PPO or SAC); see
:mod:`training.train` for what a run folder holds.

**One experiment file** (``--config FILE``, see :mod:`training.experiment`) says everything: the
whole env (faults, SLAM, platoon size, task...), the training options and seeds, the evaluation
conditions. ``--set KEY.PATH=VALUE`` changes a field of it (``--set env.comms.loss_probability=0.2``),
and the options below change the fields they name (``--scenario`` is ``env.scenario``,
``--timesteps`` is ``train.timesteps``...), applied in that order; without ``--config`` the file is
``[env] scenario = "random"`` with direct control (``--residual`` for the residual mode). The run
folder keeps the fully resolved file as ``experiment.toml``.

**Several seeds** (``--seeds 0-4`` or ``[train] seeds``) train independent runs, each in its own
folder ``--out/seed_<k>`` (``--jobs N``: N at a time, in worker processes), and write
``curves.csv`` / ``curves.png``: the learning curves over the seeds with 95 % confidence bands
(:mod:`training.curves`). One seed trains in ``--out`` itself.

Everything is validated before any env is built: bad input is one line on stderr and exit status
2, with nothing written. An existing non-empty ``--out`` is refused unless ``--overwrite``, which
replaces an earlier run as a whole (moved aside, deleted once the new run has saved a model, put
back if it never does), so old checkpoints never sit beside a new ``config.json``.

**Ctrl-C** stops at the next step (a second Ctrl-C stops at once) and keeps what is done (the
model, its statistics, the resume state and ``train_summary.json`` with ``"interrupted": true``);
the command ends with one line ``platoon train: interrupted: ...`` and exit status 130.
``platoon train --resume DIR`` continues that run with its own ``config.json`` (the whole env it
started with: faults and all) up to its requested ``--timesteps`` — or, for a folder of several
seeds, every seed that is not complete; it refuses a folder that is not a run folder, a run that is
complete, and any option that would change the run (only ``--no-progress``, ``--torch-threads``
and ``--jobs`` may be given).
"""

from __future__ import annotations

import argparse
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
from training.config import ALGOS, DEFAULT_RESIDUAL_SCALE, MAX_N_ENVS, MAX_TIMESTEPS

__all__ = ["add_train_arguments", "experiment_from_args", "run_from_args", "register_cli", "parse_key_value",
           "PROG", "TRAIN_EXTRA"]

PROG = "platoon train"
TRAIN_EXTRA = "needs the train extra: pip install -e '.[train]' (with torch==2.13.0 already installed)"
NOTICE = "stopping at the next step, saving what is done (Ctrl-C again to stop at once)"
#: the experiment without --config: procedural maps, direct control
DEFAULT_DOCUMENT: dict[str, Any] = {"name": "train", "env": {"scenario": "random"}, "train": {"residual": False}}
#: options that change the run (refused with --resume): (dest, option)
_RUN_OPTIONS = (("config", "--config"), ("set", "--set"), ("algo", "--algo"), ("localization", "--localization"),
                ("timesteps", "--timesteps"), ("out", "--out"), ("overwrite", "--overwrite"),
                ("scenario", "--scenario"), ("task", "--task"), ("seed", "--seed"), ("seeds", "--seeds"),
                ("residual", "--residual"), ("no_residual", "--no-residual"), ("n_envs", "--n-envs"),
                ("max_cycles", "--max-cycles"), ("normalize", "--no-normalize"), ("eval_freq", "--eval-freq"),
                ("eval_episodes", "--eval-episodes"), ("checkpoint_freq", "--checkpoint-freq"),
                ("hparam", "--hparam"), ("reward", "--reward"), ("shield", "--no-shield"))


def parse_key_value(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` with a JSON value (a plain string if it is not JSON)."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def add_experiment_arguments(p: argparse.ArgumentParser) -> None:
    """``--config FILE`` and ``--set KEY.PATH=VALUE`` (shared by train, evaluate and benchmark)."""
    p.add_argument("--config", default=None, metavar="FILE",
                   help="the experiment file (TOML: [env], [train], [evaluation]); see training.experiment")
    p.add_argument("--set", action="append", default=None, metavar="KEY.PATH=VALUE",
                   help="change a field of the experiment (repeat), e.g. --set env.comms.loss_probability=0.2, "
                        "--set train.timesteps=50000; checked like the file")


def add_train_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``platoon train``. Their defaults are None ("not given": the experiment's
    value stands, and ``--resume`` can refuse them)."""
    p.epilog = EXIT_STATUS_HELP
    add_experiment_arguments(p)
    p.add_argument("--algo", choices=ALGOS, default=None, help="SB3 algorithm (train.algorithm; default ppo)")
    p.add_argument("--localization", choices=("ground_truth", "odometry", "slam"), default=None,
                   help="env.localization (default: ground_truth)")
    p.add_argument("--timesteps", type=int_arg("--timesteps", 1, MAX_TIMESTEPS), default=None,
                   help="follower steps in total (env steps x followers x env copies; train.timesteps, default 200000)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="run folder (created; checked before any work; must not exist or be empty unless --overwrite)")
    p.add_argument("--overwrite", action="store_true", default=None,
                   help="replace an existing run in --out as a whole (its checkpoints, logs and evaluations go)")
    p.add_argument("--resume", default=None, metavar="DIR",
                   help="continue the interrupted run in DIR (or every unfinished seed of DIR) with its own config")
    p.add_argument("--scenario", default=None, metavar="NAME",
                   help="env.scenario: a registered scenario's name or 'module:attr' (default: random, 120 s episodes)")
    p.add_argument("--task", default=None, metavar="MODULE:ATTR",
                   help="env.task: the import path of a platoon_env.task.Task (observation, reward, termination)")
    p.add_argument("--seed", type=int_arg("--seed", 0), default=None,
                   help="one training seed (seeds SB3, torch and the training episode seeds; default 0)")
    p.add_argument("--seeds", default=None, metavar="SEEDS",
                   help="independent training seeds: a range 0-4 or a list 0,3,7 (train.seeds); each in --out/seed_<k>")
    p.add_argument("--jobs", type=int_arg("--jobs", 1, 256), default=None,
                   help="seeds trained at the same time, each in a worker process (default 1)")
    p.add_argument("--residual", nargs="?", type=float, const=DEFAULT_RESIDUAL_SCALE, default=None,
                   metavar="SCALE", help="residual mode: a = clip(a_baseline + SCALE * a_policy) "
                                         f"(SCALE default {DEFAULT_RESIDUAL_SCALE}, in (0, 2])")
    p.add_argument("--no-residual", action="store_true", default=None,
                   help="direct control (train.residual = false), whatever the experiment file says")
    p.add_argument("--no-shield", dest="shield", action="store_false", default=None,
                   help="train without the speed governor's safety shield (train.safety_shield = false; "
                        "default: shielded)")
    p.add_argument("--n-envs", type=int_arg("--n-envs", 1, MAX_N_ENVS), default=None,
                   help="worlds stepped together by the batched simulator (entries = worlds x followers; default 8)")
    p.add_argument("--max-cycles", type=int_arg("--max-cycles", 1), default=None,
                   help="cap episodes at this many steps (env.max_cycles)")
    p.add_argument("--no-normalize", dest="normalize", action="store_false", default=None,
                   help="no VecNormalize (default: observations and rewards normalised)")
    p.add_argument("--eval-freq", type=int_arg("--eval-freq", 0, MAX_TIMESTEPS), default=None,
                   help="timesteps between evaluations on the validation seeds (0: none; default 100000)")
    p.add_argument("--eval-episodes", type=int_arg("--eval-episodes", 1), default=None,
                   help="validation episodes per evaluation (default 4)")
    p.add_argument("--checkpoint-freq", type=int_arg("--checkpoint-freq", 0, MAX_TIMESTEPS), default=None,
                   help="timesteps between checkpoints (0: none; default 200000)")
    p.add_argument("--torch-threads", type=int_arg("--torch-threads", 1), default=None,
                   help="torch CPU threads (default 1)")
    p.add_argument("--hparam", action="append", type=parse_key_value, default=None, metavar="KEY=VALUE",
                   help="override an algorithm hyper-parameter (JSON value; train.hparams.KEY), e.g. "
                        "--hparam n_steps=512; checked by name, type and range before anything runs")
    p.add_argument("--reward", action="append", type=parse_key_value, default=None, metavar="KEY=VALUE",
                   help="change a RewardConfig field of the training env (env.reward.KEY), e.g. "
                        "--reward gap_weight_per_m2=40")
    p.add_argument("--no-progress", dest="progress", action="store_false", default=None, help="no progress bar")


def _option_values(args: argparse.Namespace) -> dict[str, Any]:
    """The experiment fields the options set: key path -> value."""
    out: dict[str, Any] = {}
    for dest, key in (("algo", "train.algorithm"), ("timesteps", "train.timesteps"), ("n_envs", "train.n_envs"),
                      ("eval_freq", "train.eval_freq"), ("eval_episodes", "train.eval_episodes"),
                      ("checkpoint_freq", "train.checkpoint_freq"), ("normalize", "train.normalize"),
                      ("shield", "train.safety_shield"), ("scenario", "env.scenario"),
                      ("localization", "env.localization"), ("max_cycles", "env.max_cycles"), ("task", "env.task")):
        if getattr(args, dest, None) is not None:
            out[key] = getattr(args, dest)
    if args.seed is not None and args.seeds is not None:
        raise CliError("give --seed or --seeds, not both")
    if args.seed is not None:
        out["train.seeds"] = [args.seed]
    if args.seeds is not None:
        out["train.seeds"] = [int(x) for x in args.seeds.split(",")] if "," in args.seeds else args.seeds
    if args.residual is not None and args.no_residual:
        raise CliError("give --residual or --no-residual, not both")
    if args.residual is not None:
        out.update({"train.residual": True, "train.residual_scale": args.residual})
    if args.no_residual:
        out["train.residual"] = False
    for key, value in args.hparam or []:
        out[f"train.hparams.{key}"] = value
    for key, value in args.reward or []:
        out[f"env.reward.{key}"] = value
    return out


def experiment_from_args(args: argparse.Namespace, values: dict[str, Any] | None = None):
    """The resolved experiment: ``--config`` (or :data:`DEFAULT_DOCUMENT`), then ``--set``, then
    ``values`` (key path -> value; default: those of the train options) (ExperimentError naming the
    file or "command line", the key path and the value)."""
    from training.experiment import apply_overrides, read_document, resolve, set_values

    source = args.config or "command line"
    doc = read_document(args.config) if args.config else dict(DEFAULT_DOCUMENT)
    doc = apply_overrides(doc, args.set or (), source)
    resolve(doc, source)  # the file and --set on their own first: an error names the file
    if values is None:
        values = _option_values(args)
    if not values:
        return resolve(doc, source)
    return resolve(set_values(doc, values, "command line"), "command line")


def _run_options_given(args: argparse.Namespace) -> list[str]:
    return [option for dest, option in _RUN_OPTIONS if getattr(args, dest, None) not in (None, [], False)]


def run_from_args(args: argparse.Namespace, command: Sequence[str] | None = None) -> int:
    if args.resume is not None:
        given = _run_options_given(args)
        if given:
            raise CliError(f"--resume continues a run with its own config.json; {', '.join(sorted(set(given)))} "
                           f"cannot be given with it (only --no-progress, --torch-threads, --jobs)")
        return _resume(args, command)
    if args.out is None:
        raise CliError("--out DIR is required (or --resume DIR)")
    experiment = experiment_from_args(args)
    if len(experiment.train.seeds) > 1:
        return _train_seeds(args, experiment, command)
    return _train_one(args, experiment, command)


def _runtime(cfg, args: argparse.Namespace):
    import dataclasses

    return dataclasses.replace(cfg, progress=args.progress is not False,
                               torch_threads=args.torch_threads or cfg.torch_threads)


def _train_one(args: argparse.Namespace, experiment, command: Sequence[str] | None) -> int:
    from training.experiment import dump
    from training.train import RUN_FILES, train

    cfg = _runtime(experiment.train_config(experiment.train.seeds[0], args.out), args)
    out = Path(cfg.out)
    guard = OutputDir(out, overwrite=bool(args.overwrite), signature=RUN_FILES, command=PROG, staged=False)
    with guard, GracefulInterrupt(PROG, NOTICE) as stop:
        summary = train(cfg, command, should_stop=lambda: stop.requested, on_saved=guard.commit,
                        experiment_text=dump(experiment))
    return _report(out, summary)


def _report(out: Path, summary: dict[str, Any]) -> int:
    from training.train import SUMMARY_FILE

    if summary["interrupted"]:
        raise Interrupted(f"saved {out / 'model.zip'} after {summary['timesteps']} of {summary['target_timesteps']} "
                          f"timesteps ({SUMMARY_FILE}: \"interrupted\": true); continue with: "
                          f"platoon train --resume {out}")
    print(f"saved {out / 'model.zip'}: {summary['timesteps']} timesteps in {summary['wall_time_s']:.0f} s "
          f"({summary['timesteps_per_s']:.0f} follower steps/s, {summary['env_steps_per_s']:.0f} env steps/s)")
    return 0


def _train_seeds(args: argparse.Namespace, experiment, command: Sequence[str] | None) -> int:
    from training.multiseed import SEED_FOLDER_FILES, train_seeds

    out = Path(args.out)
    guard = OutputDir(out, overwrite=bool(args.overwrite), signature=SEED_FOLDER_FILES, command=PROG, staged=False)
    with guard, GracefulInterrupt(PROG, NOTICE) as stop:
        result = train_seeds(experiment, out, jobs=args.jobs or 1, command=command, imports=args.imports,
                             should_stop=lambda: stop.requested, progress=args.progress is not False,
                             torch_threads=args.torch_threads, on_saved=guard.commit)
    return _report_seeds(out, result)


def _report_seeds(out: Path, result: dict[str, Any]) -> int:
    done = [s for s, summary in result["runs"].items() if not summary["interrupted"]]
    if len(done) < len(result["runs"]):
        raise Interrupted(f"kept {len(done)} complete of {len(result['runs'])} seed runs in {out}; continue with: "
                          f"platoon train --resume {out}")
    print(f"trained {len(done)} seeds into {out}/seed_<k>; learning curves: {out / 'curves.png'}, curves.csv")
    return 0


def _resume(args: argparse.Namespace, command: Sequence[str] | None) -> int:
    from training.multiseed import is_seed_folder, resume_seeds
    from training.train import resume

    out = Path(args.resume)
    if is_seed_folder(out):
        with GracefulInterrupt(PROG, NOTICE) as stop:
            result = resume_seeds(out, jobs=args.jobs or 1, command=command, imports=args.imports,
                                  should_stop=lambda: stop.requested, progress=args.progress is not False,
                                  torch_threads=args.torch_threads)
        return _report_seeds(out, result)
    with GracefulInterrupt(PROG, NOTICE) as stop:
        summary = resume(out, progress=args.progress is not False, torch_threads=args.torch_threads,
                         command=command, should_stop=lambda: stop.requested)
    return _report(out, summary)


def register_cli(subparsers: Any) -> None:
    import training.train as train_module

    p = subparsers.add_parser("train", help="train a policy shared by all followers (SB3 PPO or SAC)",
                              description=f"{__doc__}\n{train_module.__doc__}",
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    add_train_arguments(p)
    p.set_defaults(func=requires("stable_baselines3", TRAIN_EXTRA,
                                 lambda args: run_from_args(args, ["platoon", *args.argv])))
