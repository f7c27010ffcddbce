"""Faults, realism and safety: every fault is configuration, seeded, and survivable by the baseline."""

from __future__ import annotations

import math

import numpy as np
import pytest

import platoon_env
from baselines import PaperController
from platoon_env.analysis.episodes import follower_summary, platoon_summary, run_episode
from platoon_env.config import (
    CommsSpec,
    ConfigError,
    EnvConfig,
    Kidnapping,
    LaserFaults,
    MotionNoise,
    PeopleSpec,
)
from platoon_env.core import BatchSim
from platoon_env.envs.wrappers import SafetyShield
from platoon_env.sim.channel import ChannelBatch
from platoon_env.sim.faults import glass_cells

ALL_FAULTS = dict(
    comms=CommsSpec(loss_probability=0.3, latency_scans=3, p_good_to_bad=0.05, p_bad_to_good=0.2,
                    outages=((20.0, 5.0),), relay=True),
    motion=MotionNoise(wheel_speed_noise=0.05, slip_rate_per_s=0.2),
    laser_faults=LaserFaults(dropout_probability=0.2, dead_sector_width_rad=0.5, dead_sector_center_rad=2.0,
                             spurious_probability=0.01, glass_fraction=0.1),
    people=PeopleSpec(count=3),
    kidnappings=(Kidnapping(time_s=30.0, robot=2, dx_m=0.3, dtheta_rad=0.2),),
)


def _rollout(config: EnvConfig, seed: int, steps: int):
    env = platoon_env.parallel_env(config=config)
    obs, _ = env.reset(seed=seed)
    pol = PaperController.for_env(env)
    trace = []
    for _ in range(steps):
        if not env.agents:
            break
        obs, rew, term, trunc, infos = env.step(pol.act(obs))
        trace.append((np.stack([obs[a] for a in sorted(obs)]), env.world.poses.copy(), env.world.odometry.copy(),
                      env.core.faults.people[0].copy(), sorted(rew.items())))
    return trace


@pytest.mark.parametrize("localization", ["ground_truth", "slam"])
def test_every_fault_on_is_deterministic_per_seed_bit_for_bit(localization):
    cfg = EnvConfig(localization=localization, **ALL_FAULTS)
    a, b = _rollout(cfg, 4, 500), _rollout(cfg, 4, 500)
    assert len(a) == len(b) == 500
    for x, y in zip(a, b):
        for u, w in zip(x, y):
            if isinstance(u, np.ndarray):
                assert u.tobytes() == w.tobytes()
            else:
                assert u == w
    c = _rollout(cfg, 5, 50)
    assert not np.array_equal(c[-1][1], a[49][1])


def test_faults_that_are_off_change_nothing():
    """A fault that is configured but inert (zero rate) draws nothing: same episode as without it."""
    base = EnvConfig(localization="odometry")
    inert = EnvConfig(localization="odometry", laser_faults=LaserFaults(dropout_probability=0.0),
                      people=PeopleSpec(count=0), comms=CommsSpec(p_good_to_bad=0.0, relay=False))
    a, b = _rollout(base, 2, 200), _rollout(inert, 2, 200)
    np.testing.assert_array_equal(a[-1][1], b[-1][1])


GRID = [(loss, lat, outage, loc) for loss in (0.5, 0.9, 1.0) for lat in (0, 40) for outage in ((), ((5.0, 15.0),))
        for loc in ("ground_truth", "slam")]


@pytest.mark.parametrize("loss, latency, outages, localization", GRID)
def test_no_exception_and_no_collision_under_any_loss_latency_or_outage(loss, latency, outages, localization):
    cfg = EnvConfig(localization=localization, max_cycles=400,
                    comms=CommsSpec(loss_probability=loss, latency_scans=latency, outages=outages))
    env = platoon_env.parallel_env(config=cfg)
    log = run_episode(env, PaperController.for_env(env), seed=1)
    for a in log.agents:
        s = follower_summary(log, a)
        assert not s["collided"] and s["steps"] == 400


def test_follower_stops_at_the_end_of_its_known_track_and_resumes():
    """A 15 s outage: the follower slows to a stop short of the last leader pose it knows (never
    into the leader it can see) and catches up when the broadcasts return."""
    cfg = EnvConfig(localization="ground_truth", comms=CommsSpec(outages=((30.0, 15.0),)), max_cycles=900)
    env = platoon_env.parallel_env(config=cfg)
    log = run_episode(env, PaperController.for_env(env), seed=0)
    inf = log.infos["follower_1"]
    t = inf["time_s"]
    during = (t > 40.0) & (t < 45.0)
    assert np.all(inf["path_remaining_m"][during] > 0.5)  # stopped short of the known track's end
    assert np.max(np.abs(inf["gap_error_m"][t > 80.0])) < 0.3  # back in formation
    assert not inf["collided"].any()


def test_gilbert_elliott_bursts_have_the_configured_statistics():
    spec = CommsSpec(loss_probability=0.0, p_good_to_bad=0.05, p_bad_to_good=0.25, burst_loss_probability=1.0)
    ch = ChannelBatch(spec, 1, 4, 3)
    rng, rng_f = np.random.default_rng(0), np.random.default_rng(1)
    lost = []
    for j in range(40000):
        ch.send(0, j, np.zeros(3), np.zeros(3), 0.0, 0.3 * j, rng, rng_f)
        lost.append(ch.lost[0, 0].copy())
    lost = np.array(lost)
    pi_bad = 0.05 / (0.05 + 0.25)  # stationary probability of the bad state
    assert lost.mean() == pytest.approx(pi_bad, abs=0.01)
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], lost[:, 0].astype(int), [0]]))))[::2]
    assert runs.mean() == pytest.approx(1 / 0.25, rel=0.08)  # mean burst length 1 / p_bad_to_good


def test_relay_delivers_what_the_direct_link_lost():
    def rate(relay):
        ch = ChannelBatch(CommsSpec(loss_probability=0.5, relay=relay), 1, 3, 1)
        rng, rng_f = np.random.default_rng(3), np.random.default_rng(4)
        got = []
        for j in range(20000):
            ch.send(0, j, np.zeros(1), np.zeros(3), 0.0, 0.0, rng, rng_f)
            ch.receive(0, j)
            got.append(ch.delivered[0].copy())
        return np.mean(got, axis=0)

    direct, relayed = rate(False), rate(True)
    np.testing.assert_allclose(direct, 0.5, atol=0.02)
    assert relayed[0] == pytest.approx(0.5, abs=0.02)  # the first follower has no one ahead
    assert relayed[1] == pytest.approx(1 - 0.5 * (1 - 0.5 * 0.5), abs=0.02)
    assert relayed[2] > relayed[1]


def test_channel_outage_loses_everything_in_the_window():
    spec = CommsSpec(outages=((3.0, 1.5),))
    ch = ChannelBatch(spec, 1, 2, 1)
    rng = np.random.default_rng(0)
    for j in range(30):
        ch.send(0, j, np.zeros(1), np.zeros(3), 0.0, 0.3 * j, rng, rng)
        ch.receive(0, j)
        assert ch.delivered[0].all() == (not 3.0 <= 0.3 * j < 4.5)


def test_laser_faults():
    cfg = EnvConfig(laser_faults=LaserFaults(dropout_probability=0.3, dead_sector_width_rad=math.radians(60),
                                             dead_sector_center_rad=0.0))
    env = platoon_env.parallel_env(config=cfg)
    env.reset(seed=0)
    ref = platoon_env.parallel_env()
    ref.reset(seed=0)
    angles = env.world.beam_angles_rad
    dead = np.abs(angles) <= math.radians(30)
    r, r0 = env.world.last_scan.ranges_m, ref.world.last_scan.ranges_m
    assert np.all(r[:, dead] == cfg.laser.max_range_m)
    returns = r0[:, ~dead] < cfg.laser.max_range_m
    dropped = r[:, ~dead][returns] == cfg.laser.max_range_m
    assert dropped.mean() == pytest.approx(0.3, abs=0.03)
    spur = platoon_env.parallel_env(laser_faults=LaserFaults(spurious_probability=0.1, spurious_max_range_m=1.0))
    spur.reset(seed=0)
    short = spur.world.last_scan.ranges_m < 1.0
    assert short.mean() > 0.05


def test_glass_is_transparent_to_the_laser_and_solid_to_robots():
    env = platoon_env.parallel_env(laser_faults=LaserFaults(glass_fraction=0.5, glass_seed=3))
    env.reset(seed=0)
    occ = env.world.map
    glass = glass_cells(occ.blocked, occ.resolution_m, 0.5, 3)
    assert glass.any() and np.all(occ.blocked[glass])  # still walls for the collision check
    caster = env.core._caster_of(env.world)
    assert not np.any(caster.opaque[glass])  # but not for the beams
    ref = platoon_env.parallel_env()
    ref.reset(seed=0)
    assert np.mean(env.world.last_scan.ranges_m) > np.mean(ref.world.last_scan.ranges_m)


def test_actuation_noise_moves_the_robot_off_its_odometry():
    quiet = BatchSim(EnvConfig.v0(localization="odometry", odometry=platoon_env.config.OdometryNoise(0.0, 0.0, 0.0)), 1)
    noisy = BatchSim(EnvConfig(localization="odometry", odometry=platoon_env.config.OdometryNoise(0.0, 0.0, 0.0),
                               motion=MotionNoise(wheel_speed_noise=0.05)), 1)
    for core in (quiet, noisy):
        core.reset(seeds=[0])
        for _ in range(300):
            core.step(np.full((1, 2, 2), [0.4, 0.0]))
    # exact encoders: the quiet robot is exactly where its odometry says; the noisy one is not
    np.testing.assert_allclose(quiet.poses[0, 1:], quiet.odometry[0, 1:], atol=1e-9)
    assert np.max(np.hypot(*(noisy.poses[0, 1:, :2] - noisy.odometry[0, 1:, :2]).T)) > 0.01


def test_slip_events_turn_the_robot_while_odometry_goes_straight():
    cfg = EnvConfig(scenario="corridor", localization="odometry", max_cycles=400,
                    odometry=platoon_env.config.OdometryNoise(0.0, 0.0, 0.0),
                    motion=MotionNoise(wheel_speed_noise=0.0, slip_rate_per_s=1.0, slip_duration_s=0.5, slip_loss=0.5))
    core = BatchSim(cfg, 1)
    core.reset(seeds=[0])
    slips = 0
    for _ in range(200):
        core.step(np.full((1, 2, 2), [0.5, 0.0]))
        slips += int(np.count_nonzero(core.faults.slip[0, :, 0] > 0))
    assert slips > 0
    heading_err = np.abs(np.angle(np.exp(1j * (core.poses[0, 1:, 2] - core.odometry[0, 1:, 2]))))
    assert heading_err.max() > 0.02


def test_people_walk_are_seen_and_do_not_walk_into_robots():
    env = platoon_env.parallel_env(people=PeopleSpec(count=4, speed_mps=1.2), max_cycles=600)
    env.reset(seed=2)
    start = env.core.faults.people[0, :, :2].copy()
    assert np.all(np.isfinite(start))
    n_robots = env.world.n_robots
    seen = False
    for _ in range(600):
        if not env.agents:
            break
        env.step({a: np.zeros(2) for a in env.agents})  # the followers stand still
        seen |= bool(np.any(env.world.last_scan.hit_robot >= n_robots))
        d = np.hypot(env.core.faults.people[0, :, None, 0] - env.world.poses[None, :, 0],
                     env.core.faults.people[0, :, None, 1] - env.world.poses[None, :, 1])
        assert d.min() >= 0.5 - 1e-9  # a person never walks into a standing robot (radii 0.25 + 0.25)
    assert seen and np.max(np.hypot(*(env.core.faults.people[0, :, :2] - start).T)) > 1.0


def test_a_person_close_to_a_waiting_robot_walks_away_instead_of_waiting_for_ever():
    # the deadlock bench_faults found (paper, 2 people, seed 3): a person within keep-clear distance
    # of a robot that had stopped for it waited for the robot, and every new goal was refused because
    # the way there started too close to that robot; the platoon stood for a lap
    env = platoon_env.parallel_env(people=PeopleSpec(count=1, speed_mps=1.0, pause_s=0.0), max_cycles=400)
    env.reset(seed=0)
    f = env.world.poses[1]
    faults = env.core.faults
    faults.people[0, 0, :2] = (f[0] + 0.7 * math.cos(f[2]), f[1] + 0.7 * math.sin(f[2]))  # 0.2 m between bodies
    faults.people_goal[0, 0] = env.world.poses[1, :2]  # walking into the robot: it must wait
    start = faults.people[0, 0, :2].copy()
    for _ in range(100):  # 10 s, more than PATIENCE_S
        env.step({a: np.zeros(2) for a in env.agents})
        d = np.hypot(*(env.world.poses[:, :2] - faults.people[0, 0, :2]).T)
        assert d.min() >= 0.5 - 1e-9
    assert np.hypot(*(faults.people[0, 0, :2] - start)) > 0.5


def test_a_robot_driving_into_a_person_collides():
    env = platoon_env.parallel_env(scenario="corridor", people=PeopleSpec(count=1, speed_mps=0.01, pause_s=600.0))
    env.reset(seed=0)
    lead = env.world.poses[0]
    env.core.faults.people[0, 0, :2] = (lead[0] - 0.75 * math.cos(lead[2]), lead[1] - 0.75 * math.sin(lead[2]))
    hit = False
    for _ in range(40):
        _, _, term, _, infos = env.step({a: np.array([1.0, 0.0]) for a in env.agents})
        if term.get("follower_1"):
            hit = infos["follower_1"]["collided"]
            break
    assert hit


def test_kidnapping_moves_the_true_pose_not_the_odometry():
    cfg = EnvConfig(localization="odometry", kidnappings=(Kidnapping(time_s=1.0, robot=1, dy_m=0.2, dtheta_rad=0.3),))
    env = platoon_env.parallel_env(config=cfg)
    env.reset(seed=0)
    for _ in range(9):
        env.step({a: np.zeros(2) for a in env.agents})
    before = env.world.poses[1].copy()
    odom = env.world.odometry[1].copy()
    env.step({a: np.zeros(2) for a in env.agents})
    np.testing.assert_allclose(env.world.poses[1] - before, [0.0, 0.2, 0.3], atol=1e-9)
    np.testing.assert_allclose(env.world.odometry[1], odom, atol=1e-12)
    with pytest.raises(ValueError, match="kidnappings"):
        BatchSim(EnvConfig(kidnappings=(Kidnapping(time_s=1.0, robot=5),)), 1).reset(seeds=[0])


def test_fault_specs_reject_bad_values_naming_the_field():
    for make, field in ((lambda: MotionNoise(wheel_speed_noise=2.0), "wheel_speed_noise"),
                        (lambda: LaserFaults(dropout_probability=-0.1), "dropout_probability"),
                        (lambda: PeopleSpec(count=1000), "count"),
                        (lambda: Kidnapping(time_s=-1.0), "time_s"),
                        (lambda: EnvConfig(kidnappings=(1.0,)), "kidnappings")):
        with pytest.raises(ConfigError, match=field):
            make()


def test_safety_shield_keeps_a_full_throttle_policy_out_of_the_leader():
    env = SafetyShield(platoon_env.parallel_env(scenario="corridor", max_cycles=400))
    env.reset(seed=0)
    for _ in range(400):
        _, _, term, _, infos = env.step({a: np.array([1.0, 0.0]) for a in env.agents})
        assert not any(term.values())
    raw = platoon_env.parallel_env(scenario="corridor", max_cycles=400)
    raw.reset(seed=0)
    crashed = False
    for _ in range(400):
        _, _, term, _, _ = raw.step({a: np.array([1.0, 0.0]) for a in raw.agents})
        crashed |= any(term.values())
        if not raw.agents:
            break
    assert crashed


def test_state_and_platoon_metrics():
    env = platoon_env.parallel_env(n_followers=3, people=PeopleSpec(count=2), max_cycles=300)
    env.reset(seed=0)
    s = env.state()
    assert s.shape == env.state_space.shape == (6 * 4 + 4 * 3 + 2 * 2 + 1,) and env.state_space.contains(s)
    np.testing.assert_allclose(s[:2], env.world.poses[0, :2], atol=1e-5)
    log = run_episode(env, PaperController.for_env(env), seed=0)
    p = platoon_summary(log)
    assert len(p["string_stability"]["gap_rms_ratio"]) == 2 and p["collisions"] == 0
    f = follower_summary(log, "follower_1")
    assert 0 < f["min_time_to_collision_s"] < 999 and f["path_tracking_error_m"]["overall"]["max"] < 0.2
