"""Heterogeneous platoons: a robot spec and a laser spec per robot, and up to 16 followers."""

from __future__ import annotations

import numpy as np
import pytest

import platoon_env
from baselines import PaperController
from platoon_env.config import MAX_FOLLOWERS, ConfigError, EnvConfig, LaserSpec, RobotSpec

SMALL = RobotSpec()
LARGE = RobotSpec(radius_m=0.35, track_width_m=0.5, max_speed_mps=0.4, max_yaw_rate_radps=1.2,
                  max_wheel_speed_mps=0.5)
SHORT = LaserSpec(n_beams=721, max_range_m=20.0, mount_x_m=0.2)


def _run(env, steps):
    obs, _ = env.reset(seed=0)
    policy = PaperController.for_env(env)
    speeds = []
    infos = {}
    for _ in range(steps):
        if not env.agents:
            break
        obs, _, _, _, infos = env.step(policy.act(obs))
        speeds.append(env.world.velocities[:, 0].copy())
    return infos, np.array(speeds)


def test_each_robot_keeps_its_own_size_and_limits():
    cfg = EnvConfig(scenario="paper", n_followers=4, robots=(SMALL, SMALL, LARGE, SMALL, LARGE))
    env = platoon_env.parallel_env(config=cfg)
    infos, speeds = _run(env, 900)
    np.testing.assert_array_equal(env.world.radii_m, [0.25, 0.25, 0.35, 0.25, 0.35])
    limits = np.array([r.max_speed_mps for r in cfg.robots])
    assert (speeds <= limits + 1e-12).all()
    assert speeds[:, 2].max() > 0.1 and not any(i["collided"] for i in infos.values())
    assert max(i["tracking_error_m"] for i in infos.values()) < 0.2


def test_a_large_robots_action_is_scaled_by_its_own_limits():
    cfg = EnvConfig(scenario="corridor", n_followers=2, robots=(SMALL, SMALL, LARGE), max_cycles=40)
    env = platoon_env.parallel_env(config=cfg)
    env.reset(seed=0)
    for _ in range(40):
        env.step({a: np.array([1.0, 0.0], np.float32) for a in env.agents})
    v = env.world.velocities[:, 0]
    assert v[1] == pytest.approx(SMALL.max_speed_mps) and v[2] == pytest.approx(LARGE.max_speed_mps)


def test_each_robot_scans_with_its_own_laser():
    cfg = EnvConfig(scenario="paper", n_followers=2, lasers=(LaserSpec(), LaserSpec(), SHORT), max_cycles=5)
    env = platoon_env.parallel_env(config=cfg)
    env.reset(seed=0)
    scan = env.world.last_scan
    assert scan.ranges_m.shape == (3, 1081)
    assert (scan.ranges_m[2, 721:] == 20.0).all() and (scan.hit_robot[2, 721:] == -1).all()
    assert scan.ranges_m[2, :721].max() <= 20.0 and scan.ranges_m[1].max() <= 30.0
    assert (scan.ranges_m[2, :721] < 20.0).sum() > 100  # it sees the walls


def test_sixteen_followers_drive_the_paper_route_in_a_column():
    env = platoon_env.parallel_env(scenario="paper", n_followers=MAX_FOLLOWERS, max_cycles=1200)
    assert len(env.possible_agents) == 16
    infos, _ = _run(env, 1200)
    assert not any(i["collided"] for i in infos.values())
    assert max(i["tracking_error_m"] for i in infos.values()) < 0.1
    assert max(abs(i["gap_error_m"]) for i in infos.values()) < 0.1


def test_per_robot_specs_are_checked_at_construction():
    with pytest.raises(ConfigError, match=r"EnvConfig.robots must hold 1 \+ n_followers = 3 specs, got 2"):
        EnvConfig(n_followers=2, robots=(SMALL, SMALL))
    with pytest.raises(ConfigError, match=r"EnvConfig.lasers\[1\] must be a LaserSpec"):
        EnvConfig(lasers=(LaserSpec(), SMALL))
    with pytest.raises(ConfigError, match=r"put the sensor on the robot \(robot 1\)"):
        EnvConfig(n_followers=1, robots=(SMALL, RobotSpec(radius_m=0.15, track_width_m=0.3)),
                  lasers=(LaserSpec(), LaserSpec(mount_x_m=0.2)))
    with pytest.raises(ConfigError, match="EnvConfig.n_followers must be <= 16, got 17"):
        EnvConfig(n_followers=17)
    with pytest.raises(ConfigError, match=r"EnvConfig.robots holds 4 specs for a platoon of 3 robots"):
        platoon_env.parallel_env(scenario="paper", robots=(SMALL,) * 4, max_cycles=5)  # paper: 2 followers


def test_a_homogeneous_tuple_equals_the_single_spec():
    a = platoon_env.parallel_env(scenario="random", max_cycles=60)
    b = platoon_env.parallel_env(scenario="random", max_cycles=60, robots=(SMALL,) * 3, lasers=(LaserSpec(),) * 3)
    ia, _ = _run(a, 60)
    ib, _ = _run(b, 60)
    np.testing.assert_array_equal(a.world.poses, b.world.poses)
    assert ia == ib


def test_followers_with_their_own_lasers_localise_with_slam():
    """SLAM matches the leader's scans with the leader's laser geometry and the follower's own scans
    with its own (here 721 beams and 20 m against the leader's 1081 and 30 m)."""
    cfg = EnvConfig(scenario="paper", localization="slam", n_followers=2, lasers=(LaserSpec(), SHORT, LaserSpec()),
                    max_cycles=90)
    env = platoon_env.parallel_env(config=cfg)
    obs, _ = env.reset(seed=0)
    policy = PaperController.for_env(env)
    assert env.localizers["follower_1"].slam.own_geometry.n_beams == SHORT.n_beams
    while env.agents:
        obs, _, _, _, infos = env.step(policy.act(obs))
    assert all(info["pose_error_m"] < 0.1 and not info["collided"] for info in infos.values())
