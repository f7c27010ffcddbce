"""``platoon train`` and ``platoon evaluate`` (registered by :func:`platoon_cli.main.build_parser`).

Parsing imports nothing heavy; torch and stable-baselines3 are imported when a command runs, and
a missing ``train`` extra is reported in one line.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["register_cli"]

_MISSING = "needs the train extra: pip install -e '.[train]' (with torch==2.13.0 already installed)"


def _guard(run: Any) -> Any:
    def func(args: argparse.Namespace) -> int:
        try:
            import stable_baselines3  # noqa: F401
        except ImportError as exc:
            from platoon_env.cli_support import fail

            return fail(f"platoon {args.command}", f"{_MISSING} ({exc})")
        return run(args)

    return func


def _train(args: argparse.Namespace) -> int:
    from training.train import run_from_args

    return run_from_args(args, ["platoon", *getattr(args, "argv", sys.argv[1:])])


def _evaluate(args: argparse.Namespace) -> int:
    from training.evaluate import run_from_args

    return run_from_args(args)


def register_cli(subparsers: Any) -> None:
    import training.train as train_module
    from training.evaluate import add_evaluate_arguments
    from training.train import add_train_arguments

    p = subparsers.add_parser("train", help="train a policy shared by all followers (SB3 PPO or SAC)",
                              description=train_module.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_train_arguments(p)
    p.set_defaults(func=_guard(_train))
    import training.evaluate as evaluate_module

    p = subparsers.add_parser("evaluate", help="compare policies (baseline, random, saved models) on held-out "
                                               "episodes",
                              description=evaluate_module.__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    add_evaluate_arguments(p)
    p.set_defaults(func=_guard(_evaluate))
