"""Never drive on a clearance it cannot see: the governor's sensing-health rule
(:mod:`platoon_env.control.safety`), closed-form pieces and whole episodes with the laser gone."""

from __future__ import annotations

import math

import numpy as np
import pytest

import platoon_env
from baselines import PaperController
from platoon_env.config import CommsSpec, ConfigError, EnvConfig, Kidnapping, LaserFaults, SafetySpec
from platoon_env.control.safety import peer_clearance, vouched_clearance
from platoon_env.sim.channel import ChannelBatch
from platoon_env.sim.scanning import CLEARANCE_MARGIN_M, clearance_from, forward_clearance

RADIUS = 0.2
MAX_RANGE = 30.0


def _beams(n: int = 541):
    angles = np.linspace(-0.75 * math.pi, 0.75 * math.pi, n)
    return np.cos(angles), np.sin(angles)


def _wall_scan(distance: float, cos_b, sin_b):
    """Ranges of a laser at the origin facing a wall across its x axis at ``distance``."""
    with np.errstate(divide="ignore"):
        r = np.where(cos_b > 1e-9, distance / np.maximum(cos_b, 1e-12), MAX_RANGE)
    return np.minimum(r, MAX_RANGE)


def test_vouched_clearance_follows_the_rule():
    assert vouched_clearance(True, 3.0, True, 1.0, True) == 0.0  # lost: stop, whatever is seen
    assert vouched_clearance(True, 3.0, True, 1.0, False) == 3.0  # sees: the scan
    assert vouched_clearance(False, 3.0, True, 1.0, False) == 1.0  # blind, broadcast usable
    assert vouched_clearance(False, 0.4, False, 9.0, False) == 0.4  # blind: what the last seen scan leaves


def test_peer_clearance_is_the_distance_less_the_reach_and_only_for_a_robot_ahead():
    assert peer_clearance(0.0, 0.0, 0.0, 3.0, 4.0, 1.5) == pytest.approx(3.5)
    assert peer_clearance(0.0, 0.0, 0.0, 1.0, 0.0, 1.5) == 0.0
    assert peer_clearance(0.0, 0.0, 0.0, -3.0, 0.5, 1.0) == -1.0  # behind: no bound from it
    assert peer_clearance(1.0, 1.0, math.pi / 2, 1.0, 3.0, 0.5) == pytest.approx(1.5)


def test_clearance_from_an_unmoved_pose_is_the_scans_forward_clearance():
    cos_b, sin_b = _beams()
    ranges = _wall_scan(4.0, cos_b, sin_b)
    here = clearance_from(ranges, cos_b, sin_b, 0.1, MAX_RANGE, RADIUS, 0.0, 0.0, 0.0)
    assert here == forward_clearance(ranges, cos_b, sin_b, 0.1, MAX_RANGE, RADIUS)
    # the wall is 4 m from the laser, 4.1 m from the robot centre, less the robot's reach
    assert here == pytest.approx(4.1 - RADIUS - CLEARANCE_MARGIN_M, abs=1e-6)


def test_clearance_from_a_moved_pose_is_what_the_old_scan_leaves():
    cos_b, sin_b = _beams()
    ranges = _wall_scan(4.0, cos_b, sin_b)
    moved = clearance_from(ranges, cos_b, sin_b, 0.1, MAX_RANGE, RADIUS, 1.5, 0.0, 0.0)
    assert moved == pytest.approx(4.1 - 1.5 - RADIUS - CLEARANCE_MARGIN_M, abs=1e-6)
    # turned away by more than 90 degrees: the scan says nothing about where it now heads
    assert clearance_from(ranges, cos_b, sin_b, 0.1, MAX_RANGE, RADIUS, 0.0, 0.0, 2.0) == 0.0
    # no scan yet (the -1 sentinel)
    assert clearance_from(np.full_like(ranges, -1.0), cos_b, sin_b, 0.1, MAX_RANGE, RADIUS, 0.0, 0.0, 0.0) == 0.0
    # open space: never more than the range the scan covered, from here
    free = np.full_like(ranges, MAX_RANGE)
    assert clearance_from(free, cos_b, sin_b, 0.1, MAX_RANGE, RADIUS, 3.0, 4.0, 0.0) == pytest.approx(MAX_RANGE - 5.0)


@pytest.mark.parametrize("field, value", [("min_forward_valid", 1.5), ("max_pose_sigma_m", 0.0),
                                          ("forward_half_angle_rad", 0.0), ("peer_max_age_s", -1.0),
                                          ("blind_drift_per_m", math.nan), ("max_unmatched_m", 0.0)])
def test_safety_spec_rejects_bad_sensing_health_values(field, value):
    with pytest.raises(ConfigError, match=field):
        SafetySpec(**{field: value})


def _blind_episode(localization: str, laser: LaserFaults, n_followers: int = 2, steps: int = 600, seed: int = 0):
    env = platoon_env.parallel_env(config=EnvConfig(scenario="paper", n_followers=n_followers,
                                                    localization=localization, laser_faults=laser,
                                                    max_cycles=steps))
    obs, _ = env.reset(seed=seed)
    policy = PaperController.for_env(env)
    rec = env.core.record
    seen = {"collided": False, "sees": False, "lost": False, "peer": False, "moved_m": np.zeros(n_followers)}
    start = env.world.poses[1:, :2].copy()
    while env.agents:
        obs, *_ = env.step(policy.act(obs))
        seen["collided"] |= bool(env.world.collided.any())
        seen["sees"] |= bool(rec.sees_ahead[0].any())
        seen["lost"] |= bool(rec.pose_lost[0].any())
        seen["peer"] |= bool((rec.peer_gap_m[0] < 999.0).any())
    seen["moved_m"] = np.hypot(*(env.world.poses[1:, :2] - start).T)
    seen["end_speed"] = env.world.velocities[1:, 0].copy()
    return seen


@pytest.mark.slow
@pytest.mark.parametrize("laser", [LaserFaults(dropout_probability=1.0), LaserFaults(dead_sector_width_rad=2 * math.pi)],
                         ids=["dropout-1.0", "dead-sector-2pi"])
def test_blind_followers_with_slam_know_they_are_lost_and_stop_without_collision(laser):
    seen = _blind_episode("slam", laser)
    assert not seen["collided"]
    assert not seen["sees"] and seen["lost"]
    assert np.all(np.abs(seen["end_speed"]) < 0.02)
    assert np.all(seen["moved_m"] < 2.0)  # stopped within a few metres of the start


@pytest.mark.slow
def test_blind_followers_with_a_known_pose_follow_the_broadcast_without_collision():
    seen = _blind_episode("ground_truth", LaserFaults(dropout_probability=1.0), n_followers=3)
    assert not seen["collided"] and not seen["sees"] and seen["peer"]
    assert np.all(seen["moved_m"] > 3.0)  # the broadcasts let them follow, blind


def test_reliable_start_delivers_the_first_leader_message_whatever_the_loss():
    assert CommsSpec().reliable_start and not EnvConfig.v0().comms.reliable_start
    for reliable in (True, False):
        chan = ChannelBatch(CommsSpec(loss_probability=1.0, latency_scans=1, reliable_start=reliable), 1, 2, 4)
        rng = np.random.default_rng(0)
        got = []
        for seq in range(6):
            chan.send(0, seq, np.ones(4), np.zeros(3), 0.3, 0.3 * seq, rng)
            chan.receive(0, seq)
            got.append(chan.delivered[0].copy() if seq >= 1 else np.zeros(2, bool))
        got = np.array(got)
        assert got[1].all() == reliable  # message 0, due one scan later
        assert not got[2:].any()  # every later message is lost


def test_the_leader_does_not_drive_into_a_follower_standing_on_its_route():
    """A follower stopped on the route ahead (blind, or round a loop) is a robot in the leader's
    way: the scripted leader's governor stops it short, as it does for a pedestrian."""
    probe = platoon_env.parallel_env(scenario="corridor", max_cycles=5)
    probe.reset(seed=0)
    lead, f1 = probe.world.poses[0], probe.world.poses[1]
    ahead = lead[:2] + 2.0 * np.array([math.cos(lead[2]), math.sin(lead[2])])
    kidnap = Kidnapping(time_s=0.5, robot=1, dx_m=float(ahead[0] - f1[0]), dy_m=float(ahead[1] - f1[1]),
                        dtheta_rad=float(lead[2] - f1[2]))
    env = platoon_env.parallel_env(scenario="corridor", kidnappings=(kidnap,), max_cycles=400)
    env.reset(seed=0)
    for _ in range(400):
        if not env.agents:
            break
        env.step({a: np.zeros(2, np.float32) for a in env.agents})  # the followers stand still
        assert not env.world.collided.any()
    w = env.world
    gap = math.hypot(*(w.poses[0, :2] - w.poses[1, :2])) - w.radii_m[0] - w.radii_m[1]
    assert 0.0 < gap < 1.0 and abs(w.velocities[0, 0]) < 0.01  # it drove up and stopped short


def test_the_shield_hands_a_residual_back_to_the_paper_controller_off_path_or_when_it_must_brake():
    from platoon_env.envs.wrappers import ActionShield

    env = platoon_env.parallel_env(max_cycles=5)
    obs, _ = env.reset(seed=0)
    shield = ActionShield(env.config, env.layout)
    i = env.layout.index
    o = obs["follower_1"].copy()
    o[i["path_remaining"]], o[i["forward_clearance"]], o[i["lateral_error"]] = 20.0, 20.0, 0.0
    paper = np.array([0.3, 0.1], np.float32)
    np.testing.assert_allclose(shield.apply(o, [0.4, -0.2], 0, paper), [0.4, -0.2], rtol=1e-6)  # on the path, free
    o[i["lateral_error"]] = env.config.safety.shield_max_lateral_m + 0.01
    np.testing.assert_array_equal(shield.apply(o, [0.4, -0.2], 0, paper), paper)  # off the path
    o[i["lateral_error"]], o[i["forward_clearance"]] = 0.0, 0.25
    limit = shield.limit(o)
    assert 0.0 <= limit < 0.4
    np.testing.assert_array_equal(shield.apply(o, [0.4, -0.2], 0, paper), paper)  # the governor must cap it
    np.testing.assert_allclose(shield.apply(o, [0.4, -0.2], 0), [limit, -0.2], rtol=1e-6)  # direct: capped
    batch = shield.apply_batch(np.stack([o, o]), np.array([[0.4, -0.2], [0.0, 0.5]]), np.array([0, 1]),
                               np.stack([paper, paper]))
    np.testing.assert_allclose(batch, [paper, [0.0, 0.5]], rtol=1e-6)
