"""PettingZoo API conformance, spaces, types, determinism and input validation of the env."""

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test

import platoon_env
from baselines import PaperController
from platoon_env.config import ConfigError, EnvConfig, LaserSpec, RobotSpec


@pytest.mark.parametrize("localization", ["ground_truth", "odometry"])
def test_parallel_api(localization):
    env = platoon_env.parallel_env(scenario="paper", localization=localization)
    parallel_api_test(env, num_cycles=1000)


def test_aec_api():
    env = platoon_env.env(scenario="corridor", max_cycles=300)
    api_test(env, num_cycles=300, verbose_progress=False)


def test_observations_rewards_and_flags_have_the_documented_types():
    env = platoon_env.parallel_env(scenario="paper", max_cycles=200)
    obs, infos = env.reset(seed=3)
    assert env.possible_agents == ["follower_1", "follower_2"]
    policy = PaperController.for_env(env)
    steps = 0
    while env.agents:
        for agent, o in obs.items():
            space = env.observation_space(agent)
            assert o.dtype == space.dtype == np.float32
            assert space.contains(o) and np.all(np.isfinite(o))
        obs, rew, term, trunc, infos = env.step(policy.act(obs))
        steps += 1
        for agent in rew:
            assert type(rew[agent]) is float
            assert type(term[agent]) is bool and type(trunc[agent]) is bool
            for key in ("tracking_error_m", "gap_error_m", "pose_error_m"):
                assert isinstance(infos[agent][key], float) and np.isfinite(infos[agent][key])
            assert infos[agent]["pose_error_m"] == 0.0  # ground truth
    assert steps == 200
    space = env.action_space("follower_1")
    assert space.dtype == np.float32 and np.all(space.low == -1) and np.all(space.high == 1)


def test_observation_table_in_layout():
    env = platoon_env.parallel_env(observation=platoon_env.config.ObservationConfig(include_scan=True))
    obs, _ = env.reset(seed=0)
    lay = env.layout
    assert lay.size == 12 + 10 + 54 == env.observation_space("follower_1").shape[0]
    o = obs["follower_1"]
    assert lay.get(o, "gap_setpoint") == pytest.approx(1.5)
    assert lay.get(obs["follower_2"], "gap_setpoint") == pytest.approx(3.0)
    assert np.all((o[lay.scan_slice] >= 0) & (o[lay.scan_slice] <= 1))


def _rollout(seed, n_steps, localization="odometry"):
    env = platoon_env.parallel_env(scenario="paper", localization=localization,
                                   laser=LaserSpec(range_noise_std_m=0.02))
    obs, infos = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    policy = PaperController.for_env(env)
    trace = [(obs, infos)]
    for _ in range(n_steps):
        acts = {a: np.clip(policy.act_one(a, obs[a]) + rng.normal(0, 0.05, 2), -1, 1) for a in env.agents}
        obs, rew, term, trunc, infos = env.step(acts)
        trace.append((obs, rew, term, trunc, infos))
    return trace, env


def _assert_identical(a, b):
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            _assert_identical(a[k], b[k])
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            _assert_identical(x, y)
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
    elif isinstance(a, float) and np.isnan(a):
        assert np.isnan(b)
    else:
        assert a == b and type(a) is type(b)


def test_same_seed_same_actions_identical_episode_bit_for_bit():
    t1, env1 = _rollout(seed=7, n_steps=500)
    t2, env2 = _rollout(seed=7, n_steps=500)
    _assert_identical(t1, t2)
    np.testing.assert_array_equal(env1.world.poses, env2.world.poses)
    # and a different seed gives a different episode (noise is really seeded)
    t3, _ = _rollout(seed=8, n_steps=20)
    assert t3[-1][0]["follower_1"].tobytes() != t1[20][0]["follower_1"].tobytes()


def test_reset_without_seed_continues_the_stream():
    env = platoon_env.parallel_env(localization="odometry", max_cycles=30)
    env.reset(seed=1)
    for _ in range(30):
        env.step({a: np.array([0.3, 0.0]) for a in env.agents})
    first = env.world.odometry.copy()
    env.reset()
    for _ in range(30):
        env.step({a: np.array([0.3, 0.0]) for a in env.agents})
    assert not np.array_equal(first, env.world.odometry)


def test_true_world_is_inspectable():
    env = platoon_env.parallel_env()
    env.reset(seed=0)
    w = env.world
    assert w.poses.shape == (3, 3)
    assert w.last_scan.ranges_m.shape == (3, 1081) and w.beam_angles_rad.shape == (1081,)
    assert w.beam_angles_rad[0] == pytest.approx(-3 * np.pi / 4)
    assert w.beam_angles_rad[-1] == pytest.approx(3 * np.pi / 4)
    # follower 2 is lined up behind follower 1: the robot in front is in its scan
    assert np.any(w.last_scan.hit_robot[2] == 1)


# ------------------------------------------------------------------ bad input
def test_non_finite_action_is_rejected_without_corrupting_state():
    env = platoon_env.parallel_env()
    env.reset(seed=0)
    before = env.world.poses.copy()
    with pytest.raises(ValueError, match="follower_1.*finite"):
        env.step({"follower_1": np.array([np.nan, 0.0]), "follower_2": np.zeros(2)})
    np.testing.assert_array_equal(env.world.poses, before)
    assert env.steps == 0
    env.step({"follower_1": np.zeros(2), "follower_2": np.zeros(2)})  # still usable


def test_unknown_agent_and_bad_shapes():
    env = platoon_env.parallel_env()
    env.reset(seed=0)
    with pytest.raises(KeyError, match="follower_9"):
        env.step({"follower_1": np.zeros(2), "follower_2": np.zeros(2), "follower_9": np.zeros(2)})
    with pytest.raises(KeyError, match="follower_2"):
        env.step({"follower_1": np.zeros(2)})
    with pytest.raises(ValueError, match="shape"):
        env.step({"follower_1": np.zeros(3), "follower_2": np.zeros(2)})
    with pytest.raises(KeyError, match="leader"):
        env.observation_space("leader")


@pytest.mark.parametrize("kwargs, field", [
    ({"localization": "gps"}, "localization"),
    ({"scenario": "moon"}, "scenario"),
    ({"control_period_s": -0.1}, "control_period_s"),
    ({"scan_period_s": 0.25}, "scan_period_s"),
    ({"n_followers": 0}, "n_followers"),
    ({"max_cycles": 0}, "max_cycles"),
    ({"robot": "big"}, "robot"),
])
def test_invalid_config_values_name_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        platoon_env.parallel_env(**kwargs)


def test_invalid_nested_specs_name_the_field():
    with pytest.raises(ConfigError, match="RobotSpec.radius_m.*-1"):
        RobotSpec(radius_m=-1)
    with pytest.raises(ConfigError, match="LaserSpec.n_beams"):
        LaserSpec(n_beams=1)
    with pytest.raises(ConfigError, match="LaserSpec.max_range_m.*nan"):
        LaserSpec(max_range_m=float("nan"))
    with pytest.raises(TypeError, match="typo_field"):
        EnvConfig(typo_field=1)
    with pytest.raises(ValueError, match="render_mode"):
        platoon_env.parallel_env(render_mode="ascii")


def test_a_follower_running_into_the_leader_ends_the_episode():
    """Both robots of the contact stop; the follower is terminated with the penalty, and since the
    leader cannot go on, every other follower is truncated on the same step."""
    env = platoon_env.parallel_env(scenario="paper")
    env.reset(seed=0)
    ram = {"follower_1": np.array([1.0, 0.0], np.float32), "follower_2": np.zeros(2, np.float32)}
    for _ in range(200):
        _, rewards, terms, truncs, _ = env.step(ram)
        if terms["follower_1"]:
            break
    assert terms["follower_1"] and rewards["follower_1"] <= -1000.0
    assert env.world.collided[0] and env.world.collided[1]
    assert truncs["follower_2"] and not terms["follower_2"]
    assert env.agents == []


def test_observation_bounds_scale_with_the_configuration():
    from platoon_env.config import ObservationConfig

    base = platoon_env.parallel_env(scenario="paper").observation_space("follower_1")
    assert base.high[0] == 1.0 and base.high[4] == 10.0  # the paper's robot and formation
    fast = platoon_env.parallel_env(scenario="paper", robot=RobotSpec(max_speed_mps=1.2, max_wheel_speed_mps=1.5))
    assert fast.observation_space("follower_1").high[0] == pytest.approx(2.4)
    many = platoon_env.parallel_env(scenario="paper", n_followers=8)
    env_obs, infos = many.reset(seed=0)
    space = many.observation_space("follower_8")
    assert space.high[4] >= infos["follower_8"]["d2_m"] and space.contains(env_obs["follower_8"])
    with pytest.raises(ConfigError, match="scan_sectors"):
        EnvConfig(observation=ObservationConfig(include_scan=True, scan_sectors=5000))
