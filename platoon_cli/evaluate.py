"""``platoon evaluate``: compare policies on the same held-out episodes.

**With an experiment file** (``--config FILE``, optionally ``--set KEY.PATH=VALUE``): every policy
of the file's ``[evaluation]`` on every one of its conditions — the env of ``[env]`` with each
condition's faults — exactly as ``platoon benchmark --config FILE`` runs them (resumable cells,
``results.json`` in marl-eval's format, ``results.md`` with confidence intervals); the policy
``learned`` is the models of ``--runs DIR`` (the ``--out`` of ``platoon train --config FILE``);
``--scenario``, ``--localization``, ``--max-cycles`` and ``--task`` change ``[env]`` (every condition
inherits them) and ``--episodes`` the episodes per condition.

**Without** (see :mod:`training.evaluate`): the ``--policy`` list on ``--episodes`` of
``--scenario`` and ``--paper-episodes`` of the paper's run. Every option is checked, every
``--policy`` loaded and ``--out`` checked before the first episode (bad input: one line
``platoon evaluate: error: ...``, exit status 2). An existing non-empty ``--out`` is refused unless
``--overwrite`` (and then only if it holds an earlier evaluation); the results are written into a
staging folder beside ``--out`` and swapped in when all three files are complete. Ctrl-C stops at
once with ``platoon evaluate: interrupted: nothing written to DIR`` and exit status 130; ``--out``
keeps what it held (partial tables of some policies are not kept: a results table is only
meaningful complete).

Learned policies run behind the speed governor's safety shield (as they are trained) unless
``--no-shield``; the report says per policy whether it was on.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from platoon_cli.support import EXIT_STATUS_HELP, CliError, OutputDir, float_arg, int_arg, requires
from platoon_cli.train import TRAIN_EXTRA, add_experiment_arguments
from platoon_env.config import MAX_CYCLES
from training.config import DEFAULT_RESIDUAL_SCALE
from training.evaluate import MAX_EPISODES, MAX_SEED, OUTPUT_FILES, evaluate, markdown_report, parse_policy_specs
from training.seeds import TEST_SEED_START

__all__ = ["add_evaluate_arguments", "run_from_args", "register_cli", "PROG"]

PROG = "platoon evaluate"
#: options of the evaluation without --config: (dest, option, default)
_LEGACY = (("paper_episodes", "--paper-episodes", 1), ("seed_start", "--seed-start", TEST_SEED_START),
           ("residual", "--residual", None))


def add_evaluate_arguments(p: argparse.ArgumentParser) -> None:
    p.epilog = EXIT_STATUS_HELP
    add_experiment_arguments(p)
    p.add_argument("--policy", action="append", default=None, metavar="baseline|random|PATH.zip",
                   help="a policy to evaluate (repeat; PATH.zip, a run folder of `platoon train` or a shipped "
                        "policy's name; with --config also paper, pure_pursuit, module:attr: added to the file's)")
    p.add_argument("--runs", default=None, metavar="DIR",
                   help="with --config: the models of the policy 'learned' (the --out of platoon train --config FILE)")
    p.add_argument("--condition", action="append", default=None, metavar="NAME",
                   help="with --config: only this condition (repeat)")
    p.add_argument("--episodes", type=int_arg("--episodes", 0, MAX_EPISODES), default=None,
                   help="episodes of --scenario (default 20); with --config: per condition")
    p.add_argument("--scenario", default=None, metavar="NAME",
                   help="the scenario of the --episodes (default: random; a registered one runs by name)")
    p.add_argument("--task", default=None, metavar="MODULE:ATTR",
                   help="the env's task: the import path of a platoon_env.task.Task")
    p.add_argument("--paper-episodes", type=int_arg("--paper-episodes", 0, MAX_EPISODES), default=None,
                   help="paper-scenario episodes, 722 s each (default 1)")
    p.add_argument("--out", required=True, help="output folder (results.md, results.json, ...); checked "
                                                "before the first episode")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing non-empty --out that holds an earlier evaluation")
    p.add_argument("--localization", choices=("ground_truth", "odometry", "slam"), default=None)
    p.add_argument("--residual", nargs="?", type=float_arg("--residual", 0.0, 2.0, min_open=True),
                   const=DEFAULT_RESIDUAL_SCALE, default=None,
                   metavar="SCALE", help="run learned policies in residual mode with this scale (default "
                   f"{DEFAULT_RESIDUAL_SCALE}); not needed for models of `platoon train`: their config.json says")
    p.add_argument("--no-shield", dest="shield", action="store_false", default=True,
                   help="run learned policies without the speed governor's safety shield")
    p.add_argument("--max-cycles", type=int_arg("--max-cycles", 1, MAX_CYCLES), default=None,
                   help="cap every episode at this many steps")
    p.add_argument("--seed-start", type=int_arg("--seed-start", 0, MAX_SEED - MAX_EPISODES), default=None,
                   help=f"first episode seed (default {TEST_SEED_START}: the test seeds, disjoint from training)")
    p.add_argument("--jobs", type=int_arg("--jobs", 1, 1024), default=1,
                   help="with --config: cells at the same time, each in a worker process")
    p.add_argument("--ray", default=None, metavar="ADDRESS", help="with --config: run the cells as Ray tasks")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no per-policy lines")


def _with_config(args: argparse.Namespace) -> int:
    from platoon_cli.benchmark import run_plan
    from platoon_cli.train import experiment_from_args

    given = [option for dest, option, _ in _LEGACY if getattr(args, dest) is not None]
    if given:
        raise CliError(f"{', '.join(given)} cannot be given with --config (the experiment file says what to run)")
    values = {key: getattr(args, dest) for dest, key in (("scenario", "env.scenario"), ("task", "env.task"),
                                                         ("localization", "env.localization"),
                                                         ("max_cycles", "env.max_cycles"),
                                                         ("episodes", "evaluation.episodes"))
              if getattr(args, dest) is not None}
    args.progress = not args.quiet
    source = ["--config", args.config]
    for dest, option in (("scenario", "--scenario"), ("task", "--task"), ("localization", "--localization"),
                         ("max_cycles", "--max-cycles"), ("episodes", "--episodes")):
        if getattr(args, dest) is not None:
            source += [option, str(getattr(args, dest))]
    return run_plan(args, experiment_from_args(args, values), PROG, source)


def run_from_args(args: argparse.Namespace) -> int:
    if args.config is not None:
        return _with_config(args)
    if not args.policy:
        raise CliError("give at least one --policy (or --config FILE)")
    for dest, option in (("set", "--set"), ("runs", "--runs"), ("condition", "--condition"), ("ray", "--ray")):
        if getattr(args, dest):
            raise CliError(f"{option} needs --config FILE")
    specs = parse_policy_specs(args.policy)
    guard = OutputDir(args.out, overwrite=args.overwrite, signature=OUTPUT_FILES, command=PROG)
    with guard as folder:
        results = evaluate(specs, folder, episodes=20 if args.episodes is None else args.episodes,
                           paper_episodes=1 if args.paper_episodes is None else args.paper_episodes,
                           localization=args.localization or "ground_truth", residual_scale=args.residual,
                           max_cycles=args.max_cycles,
                           seed_start=TEST_SEED_START if args.seed_start is None else args.seed_start,
                           progress=not args.quiet, scenario=args.scenario or "random", task=args.task,
                           safety_shield=args.shield)
    print(markdown_report(results))
    print(f"wrote {Path(args.out) / 'results.md'}, results.json, errors.png")
    return 0


def register_cli(subparsers: Any) -> None:
    import training.evaluate as evaluate_module

    p = subparsers.add_parser("evaluate", help="compare policies (baseline, random, saved models) on held-out episodes",
                              description=f"{__doc__}\n{evaluate_module.__doc__}",
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    add_evaluate_arguments(p)
    p.set_defaults(func=requires("stable_baselines3", TRAIN_EXTRA, run_from_args))
