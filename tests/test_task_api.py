"""The open task layer: a user's own file (examples/custom_reward.py, nothing in the package edited)
adds a reward term, an observation entry and a termination rule, and the same task object runs
unchanged on every API: PettingZoo parallel and AEC (their API tests pass), the Gymnasium
single-agent view (check_env passes) and make_vec, and the SB3 vector env with PPO."""

from __future__ import annotations

import importlib.util
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import platoon_env
from baselines import PaperController, ZeroPolicy
from platoon_env.config import ConfigError, EnvConfig
from platoon_env.envs import FOLLOWER_ENV_ID
from platoon_env.task import RECORD_FIELDS, Task, observation_term, reward_term
from platoon_env.task.record import INDEX, INFO_FIELDS

ROOT = Path(__file__).resolve().parents[1]
USER_FILE = ROOT / "examples" / "custom_reward.py"


def _load_user_file():
    spec = importlib.util.spec_from_file_location("custom_reward", USER_FILE)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["custom_reward"] = mod  # importable by name: the task pickles by reference
    spec.loader.exec_module(mod)
    return mod


USER = _load_user_file()
TASK = USER.task


def test_the_user_file_is_short_and_outside_the_package():
    assert len(USER_FILE.read_text().splitlines()) <= 40
    assert "platoon_env" not in USER_FILE.resolve().parent.name


def test_parallel_env_runs_the_task_and_reports_every_term():
    env = platoon_env.parallel_env(scenario="paper", task=TASK, max_cycles=60)
    default = platoon_env.parallel_env(scenario="paper", max_cycles=60)
    assert env.observation_space("follower_1").shape[0] == default.observation_space("follower_1").shape[0] + 1
    assert env.layout.index["leader_speed_estimate"] == env.layout.size - 1
    obs, infos = env.reset(seed=3)
    policy = PaperController.for_env(env)
    steps = 0
    while env.agents:
        actions = policy.act(obs)
        obs, rewards, terms, truncs, infos = env.step(actions)
        steps += 1
        for a, info in infos.items():
            rt = info["reward_terms"]
            assert set(rt) == {"alive", "tracking", "gap", "effort", "rate", "collision", "energy"}
            act = np.clip(np.asarray(actions[a], dtype=np.float64), -1, 1)
            assert rt["energy"] == pytest.approx(-0.1 * float(act @ act), rel=1e-12, abs=1e-15)
            assert rewards[a] == pytest.approx(sum(rt.values()), rel=1e-12, abs=1e-12)
            assert obs[a][-1] == pytest.approx(np.clip(env.core.record.leader_speed_mps[0, int(a[-1]) - 1], 0, 2),
                                               rel=1e-6)
    assert steps == 60 and infos["follower_1"]["ended_by"] == "episode_end"


def test_the_default_observation_is_unchanged_by_the_added_entry():
    env = platoon_env.parallel_env(scenario="random", task=TASK, max_cycles=30)
    ref = platoon_env.parallel_env(scenario="random", max_cycles=30)
    obs, _ = env.reset(seed=5)
    obs_ref, _ = ref.reset(seed=5)
    pol, pol_ref = PaperController.for_env(env), PaperController.for_env(ref)
    for _ in range(30):
        np.testing.assert_array_equal(obs["follower_2"][:-1], obs_ref["follower_2"])
        obs, r, *_ = env.step(pol.act(obs))
        obs_ref, r_ref, *_ = ref.step(pol_ref.act(obs_ref))


def test_the_user_termination_rule_ends_the_episode_and_says_so():
    env = platoon_env.parallel_env(scenario="corridor", task=TASK)
    obs, _ = env.reset(seed=0)
    policy = ZeroPolicy()  # the followers stand still: the gap error grows past 3 m
    ended = {}
    while env.agents:
        obs, _, terms, truncs, infos = env.step(policy.act(obs))
        for a in infos:
            if terms[a] or truncs[a]:
                ended[a] = (terms[a], truncs[a], infos[a]["ended_by"], infos[a]["gap_error_m"])
    assert set(ended) == {"follower_1", "follower_2"}
    for term, trunc, by, gap_error in ended.values():
        assert term and not trunc and by == "fell_behind" and gap_error > 3.0


def test_pettingzoo_api_tests_pass_with_the_task():
    from pettingzoo.test import api_test, parallel_api_test

    parallel_api_test(platoon_env.parallel_env(scenario="random", task=TASK, max_cycles=40), num_cycles=60)
    api_test(platoon_env.env(scenario="random", task=TASK, max_cycles=40), num_cycles=60)


def test_gymnasium_single_view_and_make_vec_run_the_task():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(FOLLOWER_ENV_ID, scenario="random", task=TASK, max_cycles=40)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    obs, info = env.reset(seed=1)
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert obs.shape == env.observation_space.shape and "energy" in info["reward_terms"]
    envs = gym.make_vec(FOLLOWER_ENV_ID, num_envs=4, vectorization_mode="vector_entry_point", scenario="random",
                        task=TASK, max_cycles=40)
    obs, infos = envs.reset(seed=0)
    assert obs.shape == (4, env.observation_space.shape[0])
    obs, r, term, trunc, infos = envs.step(envs.action_space.sample())
    assert infos["reward_terms"]["energy"].shape == (4,) and infos["reward_terms"]["_energy"].all()


def test_sb3_vector_env_of_64_worlds_trains_ppo_with_the_task():
    sb3 = pytest.importorskip("stable_baselines3")
    venv = platoon_env.vector_env(64, scenario="random", task=TASK, max_cycles=40)
    model = sb3.PPO("MlpPolicy", venv, n_steps=16, batch_size=256, n_epochs=1, device="cpu", seed=0)
    model.learn(2048)
    assert model.num_timesteps >= 2048
    obs = venv.reset()
    _, _, _, infos = venv.step(np.zeros((venv.num_envs, 2), dtype=np.float32))
    assert obs.shape == (128, venv.observation_space.shape[0]) and "energy" in infos[0]["reward_terms"]


def test_a_task_given_by_import_path_resolves():
    env = platoon_env.parallel_env(scenario="paper", task="custom_reward:task", max_cycles=5)
    assert env.task == TASK
    with pytest.raises(ConfigError, match="cannot import 'no_such_module:task'"):
        EnvConfig(task="no_such_module:task")
    with pytest.raises(ConfigError, match="must be an import path 'module:attr'"):
        EnvConfig(task="custom_reward")


def test_tasks_are_composable_and_checked():
    @reward_term("speed")
    def speed(rec):
        return rec.own_speed_mps

    t = Task.default().add(speed, weight=2.0).with_weights(tracking=3.0).without("effort")
    assert [r.name for r in t.rewards] == ["alive", "tracking", "gap", "rate", "collision", "speed"]
    assert t.rewards[-1].weight == 2.0 and t.rewards[1].weight == 3.0
    with pytest.raises(ConfigError, match="must keep the compiled rules"):
        Task.default().without("collision")
    with pytest.raises(ConfigError, match="names must be unique"):
        Task.default().add(speed, speed)
    with pytest.raises(ConfigError, match="unknown reward terms"):
        Task.default().with_weights(nope=1.0)

    @observation_term("twice", size=2, low=-1.0, high=1.0)
    def twice(rec):
        return np.stack([rec.own_speed_mps, rec.own_speed_mps], axis=-1)

    env = platoon_env.parallel_env(scenario="paper", task=t.add(twice).without("leader_age"), max_cycles=10)
    assert "leader_age" not in env.layout.index and env.layout.slices["twice"].stop == env.layout.size
    obs, infos = env.reset(seed=0)
    obs, rewards, *_ , infos = env.step({a: np.array([0.5, 0.0], np.float32) for a in env.agents})
    info = infos["follower_1"]
    assert "effort" not in info["reward_terms"]
    assert info["reward_terms"]["tracking"] == pytest.approx(-3.0 * min(info["tracking_error_m"], 2.0) ** 2)


def test_the_record_table_is_the_one_source_of_the_info_keys():
    assert len({f.name for f in RECORD_FIELDS}) == len(RECORD_FIELDS)
    env = platoon_env.parallel_env(scenario="paper", max_cycles=3)
    _, infos = env.reset(seed=0)
    assert set(infos["follower_1"]) == set(INFO_FIELDS) | {"reward_terms", "ended_by"}
    row = env.core.out.record[0, 0]
    for k in INFO_FIELDS:
        assert float(infos["follower_1"][k]) == row[INDEX[k]]
