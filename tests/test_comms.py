"""The leader's broadcast channel: delivery, loss, latency, and the env running over a lossy link."""

import numpy as np
import pytest

import platoon_env
from baselines import PaperController
from platoon_env.config import CommsSpec, ConfigError
from platoon_env.sim.channel import BroadcastChannel, LeaderBroadcast


def msg(seq):
    return LeaderBroadcast(seq, 0.3 * seq, np.zeros(3), np.zeros(3), 0.15)


def test_lossless_channel_delivers_every_message_in_order():
    ch = BroadcastChannel(CommsSpec(), 2)
    rng = np.random.default_rng(0)
    for s in range(5):
        ch.send(msg(s), rng)
        assert ch.receive(0).seq == s and ch.receive(1).seq == s


def test_latency_delays_delivery():
    ch = BroadcastChannel(CommsSpec(latency_scans=2), 1)
    rng = np.random.default_rng(0)
    got = []
    for s in range(6):
        ch.send(msg(s), rng)
        m = ch.receive(0)
        got.append(None if m is None else m.seq)
    assert got == [None, None, 0, 1, 2, 3]


def test_loss_rate_matches_configuration():
    ch = BroadcastChannel(CommsSpec(loss_probability=0.3), 4)
    rng = np.random.default_rng(1)
    lost = 0
    n = 2000
    for s in range(n):
        ch.send(msg(s), rng)
        lost += sum(ch.receive(k) is None for k in range(4))
    assert lost / (4 * n) == pytest.approx(0.3, abs=0.02)


def test_invalid_comms_spec():
    CommsSpec(loss_probability=1.0)  # everything lost is a valid (if hopeless) channel
    with pytest.raises(ConfigError, match="loss_probability"):
        CommsSpec(loss_probability=1.5)
    with pytest.raises(ConfigError, match="latency_scans"):
        CommsSpec(latency_scans=-1)
    with pytest.raises(ConfigError, match="latency_scans"):
        CommsSpec(latency_scans=10**6)
    with pytest.raises(ConfigError, match="p_bad_to_good"):
        CommsSpec(p_good_to_bad=0.1, p_bad_to_good=0.0)
    with pytest.raises(ConfigError, match=r"outages\[0\].duration_s"):
        CommsSpec(outages=((10.0, -1.0),))


@pytest.mark.parametrize("localization", ["odometry", "slam"])
def test_env_keeps_formation_over_a_lossy_delayed_link(localization):
    env = platoon_env.parallel_env(localization=localization, max_cycles=900,
                                   comms=CommsSpec(loss_probability=0.3, latency_scans=1))
    obs, _ = env.reset(seed=2)
    n0 = env.localizers["follower_1"].track.n
    policy = PaperController.for_env(env)
    worst = 0.0
    while env.agents:
        obs, rew, term, trunc, infos = env.step(policy.act(obs))
        assert not any(term.values())
        # the leader-pose error is defined every step, also after several lost messages in a row
        assert all(np.isfinite(i["leader_pose_error_m"]) for i in infos.values())
        if infos["follower_1"]["time_s"] > 20:
            worst = max(worst, max(abs(i["gap_error_m"]) for i in infos.values()))
    assert worst < 0.3
    # about 70 % of the 300 broadcasts reached the follower's leader track
    added = env.localizers["follower_1"].track.n - n0
    assert 0.7 * 300 - 30 < added < 0.7 * 300 + 30
