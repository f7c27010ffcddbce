"""Scale-out: PPO on Ray RLlib (new API stack), one policy shared by all followers.

The env goes through RLlib's PettingZoo wrapper (:class:`ParallelPettingZooEnv`, with the episode
end fixed, see :class:`PlatoonRLlibEnv`); every follower maps to the single RLModule ``"shared"``.
Locally::

    platoon rllib --iterations 20 --env-runners 1 --out runs/rllib

On a Ray cluster (``ray start --head`` on the head node, ``ray start --address=HEAD:6379`` on the
others), from any node::

    platoon rllib --address auto --env-runners 32 --iterations 500 --out runs/rllib

Needs the ``rllib`` extra (``pip install -e '.[rllib]'`` with ``torch==2.13.0`` installed first).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["ENV_NAME", "POLICY_ID", "make_env", "build_config", "train"]

ENV_NAME = "platoon_env_parallel"
POLICY_ID = "shared"


def make_env(env_config: dict[str, Any] | None = None) -> Any:
    """RLlib env creator: ``env_config`` holds :class:`~platoon_env.config.EnvConfig` fields
    (``scenario``, ``localization``, ``max_cycles``, ``n_followers``...)."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from platoon_env.envs.parallel import PlatoonParallelEnv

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
