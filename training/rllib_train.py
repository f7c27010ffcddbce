"""Scale-out: PPO on Ray RLlib (new API stack), one policy shared by all followers.

The env goes through RLlib's PettingZoo wrapper (:class:`ParallelPettingZooEnv`, with the episode
end fixed, see :class:`PlatoonRLlibEnv`); every follower maps to the single RLModule ``"shared"``.
Locally::

    python -m training.rllib_train --iterations 20 --env-runners 1 --out runs/rllib

On a Ray cluster (``ray start --head`` on the head node, ``ray start --address=HEAD:6379`` on the
others), from any node::

    python -m training.rllib_train --address auto --env-runners 32 --iterations 500 --out runs/rllib

Needs the ``rllib`` extra (``pip install -e '.[rllib]'`` with ``torch==2.13.0`` installed first).
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["ENV_NAME", "POLICY_ID", "make_env", "build_config", "train", "main"]

ENV_NAME = "platoon_env_parallel"
POLICY_ID = "shared"


def make_env(env_config: dict[str, Any] | None = None) -> Any:
    """RLlib env creator: ``env_config`` holds :class:`~platoon_env.config.EnvConfig` fields
    (``scenario``, ``localization``, ``max_cycles``, ``n_followers``...)."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from platoon_env.envs.platoon import PlatoonParallelEnv

    class PlatoonRLlibEnv(ParallelPettingZooEnv):
        """``ParallelPettingZooEnv`` whose ``__all__`` flags follow ``env.agents``: the wrapper
        takes ``all(...)`` over the agents of one step, so a follower colliding on the step where
        the others are truncated would leave ``__all__`` False for both flags with no live agent."""

        def step(self, action_dict):
            obs, rew, term, trunc, info = self.par_env.step(action_dict)
            over = not self.par_env.agents
            term["__all__"] = over and all(term.values())
            trunc["__all__"] = over and not term["__all__"]
            return obs, rew, term, trunc, info

    cfg = dict(env_config or {})
    return PlatoonRLlibEnv(PlatoonParallelEnv(**cfg))


def build_config(env_config: dict[str, Any], *, env_runners: int = 0, envs_per_runner: int = 1,
                 train_batch_size: int = 4000, minibatch_size: int = 256, num_epochs: int = 10,
                 lr: float = 3e-4, gamma: float = 0.99, hidden: Sequence[int] = (64, 64), seed: int = 0) -> Any:
    """The PPO configuration (new API stack: RLModule + Learner, EnvRunner + ConnectorV2)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env

    register_env(ENV_NAME, make_env)
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config=env_config)
        .env_runners(num_env_runners=env_runners, num_envs_per_env_runner=envs_per_runner,
                     rollout_fragment_length="auto")
        .multi_agent(policies={POLICY_ID}, policy_mapping_fn=lambda agent_id, episode, **kw: POLICY_ID)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={POLICY_ID: RLModuleSpec()}),
                   model_config=DefaultModelConfig(fcnet_hiddens=list(hidden), fcnet_activation="tanh"))
        .training(train_batch_size_per_learner=train_batch_size, minibatch_size=minibatch_size,
                  num_epochs=num_epochs, lr=lr, gamma=gamma, lambda_=0.95)
        .learners(num_learners=0)
        .debugging(seed=seed)
    )


def _metric(result: dict[str, Any], *keys: str) -> Any:
    for key in keys:
        result = result.get(key, {}) if isinstance(result, dict) else {}
    return result if result != {} else None


def _total(value: Any) -> Any:
    return sum(value.values()) if isinstance(value, dict) else value


def train(env_config: dict[str, Any], iterations: int, *, out: str | Path | None = None,
          address: str | None = None, num_cpus: int | None = None, verbose: bool = True,
          **config_kwargs: Any) -> list[dict[str, Any]]:
    """``iterations`` of ``algo.train()``; returns one summary per iteration (and saves a
    checkpoint in ``out`` if given). ``address``: a running Ray cluster (``"auto"`` or
    ``"HOST:6379"``); ``None`` starts a local Ray with ``num_cpus``."""
    import ray

    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
        raise ValueError(f"--iterations must be an integer >= 1, got {iterations!r}")
    started = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address)
        else:
            ray.init(num_cpus=num_cpus, include_dashboard=False, configure_logging=False)
        started = True
    try:
        algo = build_config(env_config, **config_kwargs).build_algo()
        history = []
        for i in range(iterations):
            t0 = time.perf_counter()
            result = algo.train()
            row = {
                "iteration": i + 1,
                "env_steps": _metric(result, "env_runners", "num_env_steps_sampled_lifetime"),
                "agent_steps": _total(_metric(result, "env_runners", "num_agent_steps_sampled_lifetime")),
                "episode_return_mean": _metric(result, "env_runners", "episode_return_mean"),
                "wall_time_s": time.perf_counter() - t0,
            }
            history.append(row)
            if verbose:
                print(json.dumps(row, default=str), flush=True)
        if out is not None:
            out = Path(out).resolve()
            out.mkdir(parents=True, exist_ok=True)
            algo.save_to_path(str(out / "checkpoint"))
            (out / "history.json").write_text(json.dumps(history, indent=2, default=str) + "\n")
        algo.stop()
        return history
    finally:
        if started:
            ray.shutdown()


def main(argv: Sequence[str] | None = None) -> int:
    from platoon_env.cli_support import ArgumentParser

    p = ArgumentParser(prog="python -m training.rllib_train", description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=10, help="algo.train() calls (default 10)")
    p.add_argument("--scenario", default="random")
    p.add_argument("--localization", choices=("ground_truth", "odometry", "slam"), default="ground_truth")
    p.add_argument("--max-cycles", type=int, default=None, help="cap episodes at this many steps")
    p.add_argument("--env-runners", type=int, default=0, help="remote EnvRunner actors (0: sample locally)")
    p.add_argument("--envs-per-runner", type=int, default=1)
    p.add_argument("--train-batch-size", type=int, default=4000, help="agent steps per iteration")
    p.add_argument("--minibatch-size", type=int, default=256)
    p.add_argument("--num-epochs", type=int, default=10)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--address", default=None, help="Ray cluster address ('auto', 'HOST:6379'); default: local Ray")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray (default: all)")
    p.add_argument("--out", default=None, help="folder for the final checkpoint and history.json")
    args = p.parse_args(argv)
    env_config = {"scenario": args.scenario, "localization": args.localization, "max_cycles": args.max_cycles}
    try:
        from platoon_env.config import EnvConfig

        EnvConfig(**env_config)  # one-line errors for a bad scenario or max_cycles
        for name in ("env_runners", "envs_per_runner", "train_batch_size", "minibatch_size", "num_epochs"):
            low = 0 if name == "env_runners" else 1
            if getattr(args, name) < low:
                raise ValueError(f"--{name.replace('_', '-')} must be >= {low}, got {getattr(args, name)}")
        train(env_config, args.iterations, out=args.out, address=args.address, num_cpus=args.num_cpus,
              env_runners=args.env_runners, envs_per_runner=args.envs_per_runner,
              train_batch_size=args.train_batch_size, minibatch_size=args.minibatch_size,
              num_epochs=args.num_epochs, lr=args.lr, seed=args.seed)
    except ImportError as exc:
        print(f"training.rllib_train: error: needs the rllib extra (pip install -e '.[rllib]'): {exc}",
              file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError, KeyError) as exc:
        print(f"training.rllib_train: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
