"""The Gymnasium single-agent view: registration, the env checkers, the scripted followers."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import platoon_env
import platoon_env.envs
from baselines import PaperController
from platoon_env.envs import FOLLOWER_ENV_ID, PlatoonFollowerEnv
from platoon_env.envs.parallel import PlatoonParallelEnv

# gymnasium's check_env warns whenever it is given a wrapped env; gym.make always wraps
# (OrderEnforcing, PassiveEnvChecker), so this one warning is expected on the made env.
_WRAPPED_WARNING = "is different from the unwrapped version"


def _make(**kwargs):
    return gym.make(FOLLOWER_ENV_ID, scenario="random", max_cycles=60, **kwargs)


def test_registered_and_spec():
    env = _make()
    assert env.spec is not None and env.spec.id == FOLLOWER_ENV_ID
    assert env.unwrapped.spec.id == FOLLOWER_ENV_ID
    assert isinstance(env.unwrapped, PlatoonFollowerEnv)
    par = PlatoonParallelEnv(scenario="random")
    assert env.observation_space == par.observation_space("follower_1")
    assert env.action_space == par.action_space("follower_1")
    env.close()


def test_module_prefix_form_makes_the_env():
    env = gym.make(f"platoon_env.envs:{FOLLOWER_ENV_ID}", scenario="random", max_cycles=5)
    assert env.unwrapped.agent == "follower_1"
    env.close()


def test_there_is_one_registration():
    """The package root registers through the same table as ``platoon_env.envs`` (no second copy)."""
    src = open(platoon_env.__file__).read()
    assert "gymnasium.register" not in src and "gym.register" not in src and "import platoon_env.envs" in src


def test_sim_import_does_not_import_gymnasium_and_package_registers_when_loaded():
    code = ("import sys, platoon_env.sim; assert 'gymnasium' not in sys.modules;"
            "import gymnasium, importlib; importlib.reload(sys.modules['platoon_env']);"
            f"assert {FOLLOWER_ENV_ID!r} in gymnasium.registry")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_gymnasium_check_env_passes_without_warnings():
    from gymnasium.utils.env_checker import check_env

    env = _make()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)  # the made env's core, with its spec
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    unexpected = [str(w.message) for w in caught if _WRAPPED_WARNING not in str(w.message)]
    assert unexpected == []
    env.close()


def test_sb3_check_env_passes_without_warnings():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env

    env = _make()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, warn=True)
    env.close()


def test_reset_is_seeded_and_render_mode_passes_through():
    env = _make(render_mode="rgb_array")
    assert env.unwrapped.parallel_env.render_mode == "rgb_array"
    o1, _ = env.reset(seed=3)
    for _ in range(5):
        env.step(np.array([0.3, 0.0], dtype=np.float32))
    o2, _ = env.reset(seed=3)
    np.testing.assert_array_equal(o1, o2)
    env.close()


def test_zero_residual_is_the_baseline_for_every_follower():
    seed, steps = 5, 40
    single = PlatoonFollowerEnv(agent="follower_2", residual_scale=0.3, scenario="random", max_cycles=steps)
    obs, _ = single.reset(seed=seed)
    par = PlatoonParallelEnv(scenario="random", max_cycles=steps)
    ctrl = PaperController.for_env(par)
    pobs, _ = par.reset(seed=seed)
    np.testing.assert_array_equal(obs, pobs["follower_2"])
    for _ in range(steps):
        obs, r, term, trunc, info = single.step(np.zeros(2, dtype=np.float32))
        pobs, prew, *_ = par.step(ctrl.act(pobs))
        np.testing.assert_array_equal(obs, pobs["follower_2"])
        assert r == prew["follower_2"]
        if term or trunc:
            break
    assert trunc and not term


def test_learner_collision_terminates():
    env = PlatoonFollowerEnv(agent="follower_2", scenario="random", max_cycles=300)
    env.reset(seed=0)
    for _ in range(300):
        _, r, term, trunc, info = env.step(np.array([1.0, 0.0], dtype=np.float32))  # rams follower_1
        if term or trunc:
            break
    assert term and info["collided"] and r < -50


def test_bad_arguments():
    with pytest.raises(ValueError, match="agent must be one of"):
        PlatoonFollowerEnv(agent="follower_9")
    with pytest.raises(ValueError, match="residual_scale"):
        PlatoonFollowerEnv(residual_scale=-1.0)
    env = PlatoonFollowerEnv(scenario="random", max_cycles=5)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, dtype=np.float32))


def test_a_rejected_action_changes_no_state():
    env = gym.make("platoon_env/PlatoonFollower-v2", max_cycles=50).unwrapped
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(2, np.float32))
    integrals = env.controller.integrals.copy()
    assert np.any(integrals != 0)  # the scripted follower has integrated its gap error
    steps = env.parallel_env.steps
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0], np.float32))
    assert env.parallel_env.steps == steps
    np.testing.assert_array_equal(env.controller.integrals, integrals)
    assert env.np_random is env.parallel_env.np_random
