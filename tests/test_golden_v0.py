"""The batched core reproduces the episodes of the per-world simulator it replaced (platoon_v0).

``tests/golden/v0_*.npz`` were recorded by ``tests/golden/make_v0_traces.py`` with the v0 env:
seeded episodes (and one unseeded follow-up episode) with recorded actions. Replaying the same
seed and actions through today's env must give the same episode: positions, odometry, estimates
and float64 infos within 1e-9 (compiled kernels evaluate the spline and a few sums in a
different order than numpy/scipy did: agreement is to ~1e-15 in practice), float32 observations
within one unit in the last place, flags and rewards the same. The env runs in its v0
configuration (:meth:`EnvConfig.v0`: the realism added since, e.g. actuation noise, off).
"""

from pathlib import Path

import numpy as np
import pytest

import platoon_env
from platoon_env.config import EnvConfig

GOLDEN = Path(__file__).parent / "golden"
ATOL_M = 1e-9


def _cases():
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_v0_traces", GOLDEN / "make_v0_traces.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.cases(), mod.INFO_KEYS


CASES, INFO_KEYS = _cases()


def _check_step(ref, ep, t, obs, rew, term, trunc, infos, env, agents):
    live = ref[f"{ep}_live"][t]
    assert sorted(obs) == [a for a, on in zip(agents, live) if on], f"step {t}: live agents differ"
    for i, a in enumerate(agents):
        if not live[i]:
            continue
        np.testing.assert_allclose(obs[a], ref[f"{ep}_obs"][t, i], rtol=2e-7, atol=1e-6,
                                   err_msg=f"step {t} {a} observation")
        for k in INFO_KEYS:
            np.testing.assert_allclose(float(infos[a][k]), ref[f"{ep}_info_{k}"][t, i], rtol=0, atol=ATOL_M,
                                       err_msg=f"step {t} {a} info {k}")
        if rew is not None:
            assert rew[a] == pytest.approx(ref[f"{ep}_rew"][t, i], rel=1e-9, abs=1e-9), f"step {t} {a} reward"
            assert term[a] == ref[f"{ep}_term"][t, i] and trunc[a] == ref[f"{ep}_trunc"][t, i], f"step {t} {a} flags"
    np.testing.assert_allclose(env.world.poses, ref[f"{ep}_poses"][t], rtol=0, atol=ATOL_M, err_msg=f"step {t} poses")
    np.testing.assert_allclose(env.world.odometry, ref[f"{ep}_odom"][t], rtol=0, atol=ATOL_M, err_msg=f"step {t} odom")
    own = np.array([env.localizers[a].own_pose(env.world.odometry[i + 1], env.world.poses[i + 1])
                    for i, a in enumerate(agents)])
    np.testing.assert_allclose(own, ref[f"{ep}_own"][t], rtol=0, atol=ATOL_M, err_msg=f"step {t} own estimates")
    lead = np.array([env.localizers[a].leader_estimate for a in agents])
    np.testing.assert_allclose(lead, ref[f"{ep}_leader"][t], rtol=0, atol=ATOL_M, err_msg=f"step {t} leader estimates")
    assert [env.localizers[a].track.n for a in agents] == list(ref[f"{ep}_track_n"][t])


@pytest.mark.parametrize("name", list(CASES))
def test_replay_matches_v0(name):
    kwargs, seed, _steps, _mode = CASES[name]
    ref = np.load(GOLDEN / f"v0_{name}.npz")
    env = platoon_env.parallel_env(config=EnvConfig.v0(**kwargs))
    agents = env.possible_agents
    for ep_i in range(2):
        ep = f"ep{ep_i}"
        obs, infos = env.reset(seed=seed if ep_i == 0 else None)
        _check_step(ref, ep, 0, obs, None, None, None, infos, env, agents)
        acts = ref[f"{ep}_act"]
        for t in range(1, acts.shape[0]):
            a = {ag: acts[t, i] for i, ag in enumerate(agents) if ag in env.agents}
            obs, rew, term, trunc, infos = env.step(a)
            _check_step(ref, ep, t, obs, rew, term, trunc, infos, env, agents)
        np.testing.assert_allclose(env.world.last_scan.ranges_m, ref[f"{ep}_scan_ranges"], rtol=0, atol=ATOL_M)
        tracks = np.concatenate([env.localizers[a].track.poses for a in agents])
        np.testing.assert_allclose(tracks, ref[f"{ep}_final_tracks"], rtol=0, atol=ATOL_M)


def test_single_agent_view_matches_v0():
    from platoon_env.envs.single import PlatoonFollowerEnv

    ref = np.load(GOLDEN / "v0_single_residual.npz")
    env = PlatoonFollowerEnv(agent="follower_2", residual_scale=0.3, config=EnvConfig.v0(scenario="random"))
    obs, info = env.reset(seed=int(ref["seed"]))
    np.testing.assert_allclose(obs, ref["ep0_obs"][0], rtol=2e-7, atol=1e-6)
    for t, a in enumerate(ref["ep0_act"], start=1):
        obs, r, te, tr, info = env.step(a)
        np.testing.assert_allclose(obs, ref["ep0_obs"][t], rtol=2e-7, atol=1e-6, err_msg=f"step {t}")
        assert r == pytest.approx(ref["ep0_rew"][t - 1], rel=1e-9, abs=1e-9)
        assert (te, tr) == (ref["ep0_term"][t - 1], ref["ep0_trunc"][t - 1])
        np.testing.assert_allclose(env.parallel_env.world.poses, ref["ep0_poses"][t], rtol=0, atol=ATOL_M)
        for k in INFO_KEYS:
            np.testing.assert_allclose(float(info[k]), ref[f"ep0_info_{k}"][t], rtol=0, atol=ATOL_M)
