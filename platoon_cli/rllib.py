"""``platoon rllib``: PPO on Ray RLlib through PettingZoo, one shared policy (see :mod:`training.rllib_train`)."""

from __future__ import annotations

import argparse
from typing import Any

from platoon_cli.support import EXIT_STATUS_HELP, int_arg, requires

__all__ = ["register_cli"]

RLLIB_EXTRA = "needs the rllib extra: pip install -e '.[rllib]' (with torch==2.13.0 already installed)"


def _run(args: argparse.Namespace) -> int:
    from platoon_env.config import EnvConfig
    from training.rllib_train import train

    env_config = {"scenario": args.scenario, "localization": args.localization, "max_cycles": args.max_cycles}
    EnvConfig(**env_config)  # one-line errors for a bad scenario or max_cycles
    train(env_config, args.iterations, out=args.out, address=args.address, num_cpus=args.num_cpus,
          env_runners=args.env_runners, envs_per_runner=args.envs_per_runner,
          train_batch_size=args.train_batch_size, minibatch_size=args.minibatch_size,
          num_epochs=args.num_epochs, lr=args.lr, seed=args.seed)
    return 0


def register_cli(subparsers: Any) -> None:
    import training.rllib_train as module

    p = subparsers.add_parser("rllib", help="train PPO on Ray RLlib (one shared policy; local or a Ray cluster)",
                              description=module.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                              epilog=EXIT_STATUS_HELP)
    p.add_argument("--iterations", type=int_arg("--iterations", 1), default=10, help="algo.train() calls (default 10)")
    p.add_argument("--scenario", default="random")
    p.add_argument("--localization", choices=("ground_truth", "odometry", "slam"), default="ground_truth")
    p.add_argument("--max-cycles", type=int_arg("--max-cycles", 1), default=None,
                   help="cap episodes at this many steps")
    p.add_argument("--env-runners", type=int_arg("--env-runners", 0), default=0,
                   help="remote EnvRunner actors (0: sample locally)")
    p.add_argument("--envs-per-runner", type=int_arg("--envs-per-runner", 1), default=1)
    p.add_argument("--train-batch-size", type=int_arg("--train-batch-size", 1), default=4000,
                   help="agent steps per iteration")
    p.add_argument("--minibatch-size", type=int_arg("--minibatch-size", 1), default=256)
    p.add_argument("--num-epochs", type=int_arg("--num-epochs", 1), default=10)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--seed", type=int_arg("--seed", 0), default=0)
    p.add_argument("--address", default=None, help="Ray cluster address ('auto', 'HOST:6379'); default: local Ray")
    p.add_argument("--num-cpus", type=int_arg("--num-cpus", 1), default=None,
                   help="CPUs of the local Ray (default: all)")
    p.add_argument("--out", default=None, help="folder for the final checkpoint and history.json")
    p.set_defaults(func=requires("ray.rllib", RLLIB_EXTRA, _run))
