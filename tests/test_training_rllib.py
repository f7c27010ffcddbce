"""RLlib scale-out smoke test: one PPO iteration through ParallelPettingZooEnv, one shared policy."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("ray.rllib")

from training.rllib_train import POLICY_ID, build_config, make_env, train  # noqa: E402


def test_wrapper_episode_end_follows_the_live_agents():
    env = make_env({"scenario": "random", "n_followers": 3, "max_cycles": 300})
    env.reset(seed=0)
    actions = {"follower_1": np.zeros(2, np.float32), "follower_2": np.zeros(2, np.float32),
               "follower_3": np.array([1.0, 0.0], np.float32)}  # follower_3 rams follower_2
    for _ in range(300):
        actions = {a: actions[a] for a in env.par_env.agents}
        _, _, term, trunc, _ = env.step(actions)
        if term.get("follower_3"):
            assert not term["__all__"] and not trunc["__all__"]  # follower_1 still drives
            assert env.par_env.agents == ["follower_1"]
            break
        assert not term["__all__"] and not trunc["__all__"]
    else:
        pytest.fail("no collision")


def test_config_shares_one_policy():
    cfg = build_config({"scenario": "random", "max_cycles": 20}, env_runners=1)
    assert cfg.policies.keys() == {POLICY_ID}
    assert cfg.policy_mapping_fn("follower_2", None) == POLICY_ID
    assert cfg.num_env_runners == 1


def test_one_training_iteration(tmp_path):
    history = train({"scenario": "random", "max_cycles": 32}, 1, out=tmp_path, num_cpus=2, verbose=False,
                    env_runners=0, train_batch_size=128, minibatch_size=64, num_epochs=1)
    assert len(history) == 1 and history[0]["env_steps"] >= 128
    assert (tmp_path / "checkpoint").is_dir() and (tmp_path / "history.json").is_file()
