"""The paper's controller keeps the paper's formation (ground-truth localisation, full 722 s run)."""

import numpy as np
import pytest
from _phases import settled_phases

import platoon_env
from baselines import PaperController
from platoon_env.analysis.episodes import follower_summary, run_episode


@pytest.fixture(scope="module")
def paper_run():
    env = platoon_env.parallel_env(scenario="paper", localization="ground_truth")
    log = run_episode(env, PaperController.for_env(env), seed=0)
    return env, log


def test_full_length_and_no_collision(paper_run):
    env, log = paper_run
    assert log.sim_time_s == pytest.approx(722.0)
    for agent in log.agents:
        assert not log.infos[agent]["collided"].any()


def test_steady_state_errors_within_10_cm(paper_run):
    _, log = paper_run
    for agent in log.agents:
        s = follower_summary(log, agent)
        assert s["tracking_error_m"]["steady_state"]["max"] <= 0.10, (agent, s["tracking_error_m"])
        assert s["gap_error_m"]["steady_state"]["max"] <= 0.10, (agent, s["gap_error_m"])


def test_formation_schedule_is_applied(paper_run):
    """The measured gaps and offsets settle at each phase's Table-1 values."""
    env, log = paper_run
    for agent, start, d1, d2, inf, settled in settled_phases(log):
        assert np.abs(inf["gap_m"][settled] - d2).max() < 0.1, (agent, start)
        assert np.abs(inf["lateral_offset_m"][settled] - d1).max() < 0.1, (agent, start)


def test_leader_hidden_from_follower_2_a_good_part_of_the_run(paper_run):
    _, log = paper_run
    hidden = 1.0 - log.infos["follower_2"]["leader_visible"].mean()
    assert hidden > 0.2
