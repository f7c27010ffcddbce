"""The batched simulator and its vector envs: a world in a batch is that world alone, auto-reset
keeps the final observation, seeds, thread-count independence, errors naming world and agent."""

from __future__ import annotations

import copy
import gc
import pickle
import weakref

import gymnasium as gym
import numba
import numpy as np
import pytest

import platoon_env
from platoon_env.config import CommsSpec, EnvConfig
from platoon_env.core import INFO_FIELDS, BatchSim
from platoon_env.envs import FOLLOWER_ENV_ID
from platoon_env.envs.single import PlatoonFollowerEnv
from platoon_env.envs.vector import FollowerBatch, PlatoonFollowerVectorEnv


def _alone(config: EnvConfig, seed: int, actions: np.ndarray):
    """Obs / rewards / poses of one world stepped alone through the PettingZoo view."""
    env = platoon_env.parallel_env(config=config)
    obs, _ = env.reset(seed=seed)
    agents = env.possible_agents
    trace = [(np.stack([obs[a] for a in agents]), None, env.world.poses.copy())]
    for t in range(actions.shape[0]):
        if not env.agents:
            break
        obs, rew, term, trunc, infos = env.step({a: actions[t, k] for k, a in enumerate(agents) if a in env.agents})
        o = np.stack([obs.get(a, np.full(env.layout.size, np.nan, np.float32)) for a in agents])
        r = np.array([rew.get(a, np.nan) for a in agents])
        trace.append((o, r, env.world.poses.copy()))
    return trace


@pytest.mark.parametrize("config, steps", [
    (EnvConfig(scenario="random", max_cycles=150), 150),  # a different procedural map in every world
    (EnvConfig(scenario="paper", localization="odometry", comms=CommsSpec(0.3, 2)), 120),
    (EnvConfig(scenario="paper", localization="slam"), 45),
])
def test_a_world_in_a_batch_of_64_is_that_world_alone(config, steps):
    n = 64
    seeds = [1000 + 17 * e for e in range(n)]
    rng = np.random.default_rng(5)
    actions = rng.uniform(-0.2, 1.0, (steps, n, 2, 2)).clip(-1, 1)
    core = BatchSim(config, n)
    core.reset(seeds=seeds)
    batch = [(core.out.obs.copy(), None, core.poses.copy())]
    for t in range(steps):
        out = core.step(actions[t])
        obs = np.where(out.stepped[..., None], out.obs, np.nan).astype(np.float32)
        rew = np.where(out.stepped, out.reward, np.nan)
        batch.append((obs, rew, core.poses.copy()))
    for e in (0, 23, 63):
        alone = _alone(config, seeds[e], actions[:, e])
        for t, (o, r, p) in enumerate(alone):
            np.testing.assert_array_equal(o, batch[t][0][e], err_msg=f"world {e} step {t}")
            np.testing.assert_array_equal(p, batch[t][2][e], err_msg=f"world {e} step {t}")
            if r is not None:
                np.testing.assert_array_equal(r, batch[t][1][e], err_msg=f"world {e} step {t}")


def test_batch_is_deterministic_whatever_the_thread_count():
    config = EnvConfig(scenario="random", localization="odometry", max_cycles=200)
    runs = []
    threads = numba.get_num_threads()
    try:
        for k in (1, threads):
            numba.set_num_threads(k)
            core = BatchSim(config, 8)
            core.reset(seeds=list(range(8)))
            rng = np.random.default_rng(0)
            for _ in range(120):
                core.step(rng.uniform(-1, 1, (8, 2, 2)))
            runs.append((core.poses.copy(), core.out.obs.copy(), core.loc.track_n.copy()))
    finally:
        numba.set_num_threads(threads)
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)



def _stepped(config: EnvConfig, seed: int, steps: int = 80):
    core = BatchSim(config, 8)
    core.reset(seeds=[seed + e for e in range(8)])
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        core.step(rng.uniform(-1, 1, (8, 2, 2)))
    return core.poses.copy(), core.out.obs.copy()


def test_batches_stepped_from_several_threads_match_sequential_runs():
    # one thread at a time in a parallel region (_kernels._PARALLEL_REGION): the others run serial
    import concurrent.futures

    config = EnvConfig(scenario="random", localization="odometry", max_cycles=200)
    alone = [_stepped(config, s) for s in (0, 100, 200)]
    with concurrent.futures.ThreadPoolExecutor(3) as pool:
        together = list(pool.map(lambda s: _stepped(config, s), (0, 100, 200)))
    for a, b in zip(alone, together):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)


def test_threading_layer_is_passive_openmp_unless_the_user_chose_one():
    import os
    import subprocess
    import sys

    code = ("import os, numpy as np, numba, platoon_env; v = platoon_env.vector_env(num_envs=8, scenario='corridor'); "
            "v.seed(0); v.reset(); v.step(np.zeros((v.num_envs, 2), np.float32)); "
            "print(numba.threading_layer(), os.environ['OMP_WAIT_POLICY'])")
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_THREADING_LAYER", "OMP_WAIT_POLICY")}
    env["NUMBA_NUM_THREADS"] = "2"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split()[-2:] == ["omp", "PASSIVE"]
    out = subprocess.run([sys.executable, "-c", code],
                         env={**env, "NUMBA_THREADING_LAYER": "workqueue", "OMP_WAIT_POLICY": "ACTIVE"},
                         capture_output=True, text=True, check=True)
    assert out.stdout.split()[-2:] == ["workqueue", "ACTIVE"]


def test_a_child_forked_after_parallel_kernels_steps_serially_with_the_same_results():
    # GNU OpenMP is not fork-safe (numba terminates a forked child that enters a parallel region):
    # the child runs the serial builds
    import os
    import subprocess
    import sys

    code = """
import multiprocessing as mp, numpy as np, numba, platoon_env
from platoon_env.util import kernels as _kernels

def run(_=None):
    v = platoon_env.vector_env(num_envs=8, scenario='random', localization='odometry', max_cycles=60)
    v.seed(3); v.reset()
    rng = np.random.default_rng(0)
    for _ in range(40):
        obs, *_ = v.step(rng.uniform(-1, 1, (v.num_envs, 2)).astype(np.float32))
    return obs, _kernels.use_parallel(8)

parent, par = run()
with mp.get_context('fork').Pool(1) as pool:
    child, child_par = pool.apply(run)
print(numba.threading_layer(), par, child_par, np.array_equal(parent, child))
"""
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_THREADING_LAYER", "OMP_WAIT_POLICY")}
    env["NUMBA_NUM_THREADS"] = "2"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                         timeout=180)  # without the guard the pool hangs on its terminated child
    assert out.stdout.split()[-4:] == ["omp", "True", "False", "True"], out.stdout + out.stderr


# ---------------------------------------------------------------------- Gymnasium VectorEnv
def test_make_vec_gives_the_batched_vector_env_and_same_step_autoreset():
    env = gym.make_vec(FOLLOWER_ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", scenario="random",
                       agent="follower_2", residual_scale=0.3, max_cycles=40)
    assert isinstance(env, PlatoonFollowerVectorEnv) and env.num_envs == 3
    assert env.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    obs, infos = env.reset(seed=11)
    assert obs.shape == (3, *env.single_observation_space.shape) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    assert set(INFO_FIELDS) <= set(infos) and infos["tracking_error_m"].shape == (3,)
    assert infos["collided"].dtype == bool and infos["_collided"].all()
    # world 1 is the single-agent view with seed 12 (seed + index)
    single = PlatoonFollowerEnv(agent="follower_2", residual_scale=0.3, scenario="random", max_cycles=40)
    s_obs, _ = single.reset(seed=12)
    np.testing.assert_array_equal(obs[1], s_obs)
    rng = np.random.default_rng(0)
    steps = 0
    for _ in range(40):
        steps += 1
        a = rng.uniform(-1, 1, (3, 2)).astype(np.float32)
        obs, rew, term, trunc, infos = env.step(a)
        s_obs, s_rew, s_term, s_trunc, _ = single.step(a[1])
        assert rew[1] == s_rew and term[1] == s_term and trunc[1] == s_trunc
        if s_term or s_trunc:
            break
        np.testing.assert_array_equal(obs[1], s_obs)
    assert trunc.all() and steps == 40
    # the episode's last observation is kept; the returned one starts the next episode
    assert infos["_final_obs"].all() and infos["final_info"]["_time_s"].all()
    np.testing.assert_array_equal(infos["final_obs"][1], s_obs)
    assert infos["final_info"]["time_s"][1] == pytest.approx(4.0)
    assert infos["time_s"][1] == 0.0 and not np.array_equal(obs[1], s_obs)
    env.close()


def test_vector_env_rejects_bad_actions_naming_world_and_agent():
    env = PlatoonFollowerVectorEnv(num_envs=4, scenario="corridor", max_cycles=20)
    env.reset(seed=0)
    a = np.zeros((4, 2), np.float32)
    a[2, 1] = np.inf
    with pytest.raises(ValueError, match=r"world 2, agent 'follower_1' must be finite"):
        env.step(a)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((3, 2)))
    steps = env.batch.core.steps.copy()
    env.step(np.zeros((4, 2), np.float32))  # nothing moved on the rejected calls
    assert np.array_equal(env.batch.core.steps, steps + 1)
    with pytest.raises(ValueError, match="agent must be one of"):
        PlatoonFollowerVectorEnv(num_envs=2, agent="follower_9")
    with pytest.raises(ValueError, match="num_envs"):
        PlatoonFollowerVectorEnv(num_envs=0)


# ---------------------------------------------------------------------- SB3 VecEnv
def test_sb3_vec_env_entries_seeds_and_autoreset():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize

    venv = platoon_env.vector_env(num_envs=3, scenario="random", max_cycles=25)
    assert isinstance(venv, VecEnv) and venv.num_envs == 6 and venv.slots[3] == (1, "follower_2")
    venv.seed(40)
    obs = venv.reset()
    assert obs.shape == (6, venv.observation_space.shape[0]) and obs.dtype == np.float32
    assert [i["episode_seed"] for i in venv.reset_infos] == [40, 40, 41, 41, 42, 42]
    alone = platoon_env.parallel_env(scenario="random", max_cycles=25)
    a_obs, _ = alone.reset(seed=41)
    np.testing.assert_array_equal(obs[2], a_obs["follower_1"])
    for _ in range(25):
        obs, rew, dones, infos = venv.step(np.zeros((6, 2), np.float32))
        assert rew.dtype == np.float32 and dones.shape == (6,)
    assert dones.all() and all(i["TimeLimit.truncated"] and "terminal_observation" in i for i in infos)
    wrapped = VecNormalize(VecMonitor(venv))
    wrapped.reset()
    wrapped.step(np.zeros((6, 2), np.float32))
    bad = np.zeros((6, 2), np.float32)
    bad[5, 0] = np.nan
    with pytest.raises(ValueError, match=r"world 2, agent 'follower_2' must be finite"):
        venv.step(bad)


def test_sb3_vec_env_world_in_a_batch_is_alone_with_the_baseline_residual():
    pytest.importorskip("stable_baselines3")
    from baselines import PaperController

    venv = platoon_env.vector_env(num_envs=5, scenario="office", residual_scale=0.3, max_cycles=80)
    venv.seed(7)
    obs = venv.reset()
    par = platoon_env.parallel_env(scenario="office", max_cycles=80)
    ctrl = PaperController.for_env(par)
    pobs, _ = par.reset(seed=10)  # world 3
    for _ in range(80):
        np.testing.assert_array_equal(obs[6:8], np.stack([pobs["follower_1"], pobs["follower_2"]]))
        obs, *_ = venv.step(np.zeros((10, 2), np.float32))  # zero residual = the baseline
        pobs, *_ = par.step(ctrl.act(pobs))


# ---------------------------------------------------------------------- env objects
def test_unreset_copies_do_not_share_a_stream_and_envs_are_freed():
    env = platoon_env.parallel_env(localization="odometry", max_cycles=20)
    copies = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    runs = []
    for e in copies:
        e.reset()
        for _ in range(10):
            e.step({a: np.array([0.3, 0.0]) for a in e.agents})
        runs.append(e.world.odometry.copy())
    assert not np.array_equal(runs[0], runs[1])
    ref = weakref.ref(env)
    env.observation_space("follower_1")
    del env, copies
    gc.collect()
    assert ref() is None  # nothing (e.g. a cache on the spaces) keeps the env alive


def test_pickled_env_continues_the_same_episode():
    env = platoon_env.parallel_env(localization="slam", max_cycles=60)
    env.reset(seed=3)
    for _ in range(6):
        env.step({a: np.array([0.3, 0.0]) for a in env.agents})
    twin = pickle.loads(pickle.dumps(env))
    for _ in range(12):
        a = {ag: np.array([0.3, 0.1]) for ag in env.agents}
        o1, *_ = env.step(a)
        o2, *_ = twin.step(a)
        for k in o1:
            np.testing.assert_array_equal(o1[k], o2[k])
    np.testing.assert_array_equal(env.world.poses, twin.world.poses)


def test_follower_batch_validates_its_arguments():
    with pytest.raises(ValueError, match="residual_scale"):
        FollowerBatch(EnvConfig(), 2, residual_scale=-1.0)
    with pytest.raises(ValueError, match="episode_seeds"):
        FollowerBatch(EnvConfig(), 2, episode_seeds=[])
    with pytest.raises(ValueError, match="num_worlds"):
        BatchSim(EnvConfig(), 0)
    with pytest.raises(ValueError, match="seed"):
        BatchSim(EnvConfig(), 1).reset(seeds=[-3])
