"""``platoon evaluate``: compare policies on the same held-out episodes (see :mod:`training.evaluate`).

Every option is checked, every ``--policy`` loaded and ``--out`` checked before the first episode
(bad input: one line ``platoon evaluate: error: ...``, exit status 2). An existing non-empty
``--out`` is refused unless ``--overwrite`` (and then only if it holds an earlier evaluation); the
results are written into a staging folder beside ``--out`` and swapped in when all three files are
complete. Ctrl-C stops at once with ``platoon evaluate: interrupted: nothing written to DIR`` and
exit status 130; ``--out`` keeps what it held (partial tables of some policies are not kept: a
results table is only meaningful complete).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from platoon_cli.support import EXIT_STATUS_HELP, OutputDir, float_arg, int_arg, requires
from platoon_cli.train import TRAIN_EXTRA
from platoon_env.config import MAX_CYCLES
from training.config import DEFAULT_RESIDUAL_SCALE
from training.evaluate import MAX_EPISODES, MAX_SEED, OUTPUT_FILES, evaluate, markdown_report, parse_policy_specs
from training.seeds import TEST_SEED_START

__all__ = ["add_evaluate_arguments", "run_from_args", "register_cli", "PROG"]

PROG = "platoon evaluate"


def add_evaluate_arguments(p: argparse.ArgumentParser) -> None:
    p.epilog = EXIT_STATUS_HELP
    p.add_argument("--policy", action="append", required=True, metavar="baseline|random|PATH.zip",
                   help="a policy to evaluate (repeat; PATH.zip or a run folder of `platoon train`)")
    p.add_argument("--episodes", type=int_arg("--episodes", 0, MAX_EPISODES), default=20,
                   help="episodes of --scenario (default 20)")
    p.add_argument("--scenario", default="random", metavar="NAME",
                   help="the scenario of the --episodes (default: random; a registered one runs by name)")
    p.add_argument("--paper-episodes", type=int_arg("--paper-episodes", 0, MAX_EPISODES), default=1,
                   help="paper-scenario episodes, 722 s each (default 1)")
    p.add_argument("--out", required=True, help="output folder (results.md, results.json, errors.png); checked "
                                                "before the first episode, written only when complete")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing non-empty --out that holds an earlier evaluation")
    p.add_argument("--localization", choices=("ground_truth", "odometry", "slam"), default="ground_truth")
    p.add_argument("--residual", nargs="?", type=float_arg("--residual", 0.0, 2.0, min_open=True),
                   const=DEFAULT_RESIDUAL_SCALE, default=None,
                   metavar="SCALE", help="run learned policies in residual mode with this scale (default "
                   f"{DEFAULT_RESIDUAL_SCALE}); not needed for models of `platoon train`: their config.json says")
    p.add_argument("--max-cycles", type=int_arg("--max-cycles", 1, MAX_CYCLES), default=None,
                   help="cap every episode at this many steps")
    p.add_argument("--seed-start", type=int_arg("--seed-start", 0, MAX_SEED - MAX_EPISODES), default=TEST_SEED_START,
                   help=f"first episode seed (default {TEST_SEED_START}: the test seeds, disjoint from training)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no per-policy lines")


def run_from_args(args: argparse.Namespace) -> int:
    residual = args.residual
    specs = parse_policy_specs(args.policy)
    guard = OutputDir(args.out, overwrite=args.overwrite, signature=OUTPUT_FILES, command=PROG)
    with guard as folder:
        results = evaluate(specs, folder, episodes=args.episodes, paper_episodes=args.paper_episodes,
                           localization=args.localization, residual_scale=residual, max_cycles=args.max_cycles,
                           seed_start=args.seed_start, progress=not args.quiet, scenario=args.scenario)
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
