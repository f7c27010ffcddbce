"""Pure pursuit + constant-time-headway baseline: the law in closed form, then whole episodes."""

import math

import numpy as np
import pytest

import platoon_env
from baselines import PaperController, PurePursuitController, PurePursuitGains
from platoon_env.analysis.episodes import follower_summary, run_episode
from platoon_env.config import ConfigError, EnvConfig, ObservationConfig, RobotSpec
from platoon_env.task.observation import ObservationLayout

LAYOUT = ObservationLayout.default(ObservationConfig())
W_MAX = RobotSpec().max_yaw_rate_radps
V_MAX = RobotSpec().max_speed_mps


def _obs(points=None, *, v_own=0.3, v_t=0.3, gap_error=0.0, y_d=0.0, theta_d=0.0, remaining=10.0, clearance=30.0):
    o = np.zeros(LAYOUT.size, dtype=np.float32)
    i = LAYOUT.index
    o[i["own_speed"]], o[i["leader_speed"]], o[i["gap_error"]] = v_own, v_t, gap_error
    o[i["lateral_error"]], o[i["heading_error"]] = y_d, theta_d
    o[i["path_remaining"]], o[i["forward_clearance"]] = remaining, clearance
    pts = points if points is not None else [(0.5 * (k + 1), 0.0) for k in range(5)]
    o[LAYOUT.lookahead_slice] = np.asarray(pts, dtype=np.float32).reshape(-1)
    return o


def _command(obs, **gains):
    a = PurePursuitController(PurePursuitGains(**gains)).act_one("follower_1", obs)
    return float(a[0]) * V_MAX, float(a[1]) * W_MAX


def test_on_a_straight_path_it_drives_straight_at_the_leaders_speed():
    v, w = _command(_obs())
    assert v == pytest.approx(0.3, abs=1e-6) and w == pytest.approx(0.0, abs=1e-7)


def test_pure_pursuit_curvature():
    # pursued point (0.5, 0.1) at 0.5 m: kappa = 2 y / (x^2 + y^2) = 0.2 / 0.26
    pts = [(0.5, 0.1)] + [(0.5 * (k + 2), 0.2) for k in range(4)]
    v, w = _command(_obs(pts))
    assert w == pytest.approx(0.3 * 0.2 / 0.26, rel=1e-5)
    # 0.75 m: halfway between the first two points, (0.75, 0.15)
    _, w = _command(_obs(pts), lookahead_m=0.75)
    assert w == pytest.approx(0.3 * 0.3 / (0.75**2 + 0.15**2), rel=1e-5)
    # 0.25 m: halfway between the projection and the first point; robot 0.1 m left of a straight
    # path (projection (0, -0.1)), first point (0.5, -0.1): pursued (0.25, -0.1)
    _, w = _command(_obs([(0.5 * (k + 1), -0.1) for k in range(5)], y_d=0.1), lookahead_m=0.25)
    assert w == pytest.approx(0.3 * 2 * -0.1 / (0.25**2 + 0.1**2), rel=1e-5)


def test_point_behind_turns_in_place():
    v, w = _command(_obs([(-0.5, 0.1)] * 5))
    assert (v, w) == (0.0, pytest.approx(W_MAX))
    v, w = _command(_obs([(-0.5, -0.1)] * 5))
    assert (v, w) == (0.0, pytest.approx(-W_MAX))


def test_spacing_law():
    # v = v_t + k_p (e - h (v_own - v_t)) + k_d (v_t - v_own), k_p 1.5, k_d 0.5, h 0.3
    v, _ = _command(_obs(gap_error=0.05))
    assert v == pytest.approx(0.3 + 1.5 * 0.05, abs=1e-6)
    v, _ = _command(_obs(v_own=0.4))
    assert v == pytest.approx(0.3 + 1.5 * (-0.3 * 0.1) + 0.5 * (-0.1), abs=1e-6)
    v, _ = _command(_obs(gap_error=0.5))
    assert v == pytest.approx(V_MAX)  # clipped at the robot's limit
    v, _ = _command(_obs(gap_error=-0.5))
    assert v == 0.0  # never backwards


def test_governor_and_yaw_saturation():
    v, _ = _command(_obs(remaining=0.5))  # nothing left beyond the track-end margin (0.6 m)
    assert v == 0.0
    v, _ = _command(_obs(clearance=0.5, gap_error=0.5))  # 0.2 m past the standoff, ttc 1 s: 0.2 m/s
    assert v == pytest.approx(0.2, abs=1e-6)
    # a tight turn: kappa = 2 * 0.2 / (0.3^2 + 0.2^2) = 3.08 /m, v 0.5 asks 1.54 rad/s > 1.5
    pts = [(0.3, 0.2)] * 5
    v, w = _command(_obs(pts, gap_error=0.5))
    kappa = 0.4 / 0.13
    assert w == pytest.approx(W_MAX, rel=1e-5) and v == pytest.approx(W_MAX / kappa, rel=1e-5)


def test_batched_equals_per_agent():
    rng = np.random.default_rng(0)
    obs = np.stack([_obs([(0.5 * (k + 1), float(rng.normal(0, 0.1))) for k in range(5)],
                         gap_error=float(rng.normal(0, 0.1))) for _ in range(6)])
    ctrl = PurePursuitController()
    batch = ctrl.act_batch(obs)
    as_dict = ctrl.act({f"follower_{k}": o for k, o in enumerate(obs)})
    for k in range(6):
        np.testing.assert_array_equal(batch[k], as_dict[f"follower_{k}"])
    assert batch.dtype == np.float32 and np.all(np.abs(batch) <= 1.0)


def test_bad_parameters_are_named():
    with pytest.raises(ConfigError, match=r"PurePursuitGains.lookahead_m must be in \(0.0, 100.0\], got -1.0"):
        PurePursuitGains(lookahead_m=-1.0)
    with pytest.raises(ConfigError, match=r"PurePursuitGains.lookahead_m must be within the observation's lookahead "
                                          r"points \(5 x 0.5 m = 2.5 m\), got 3.0"):
        PurePursuitController(PurePursuitGains(lookahead_m=3.0))
    with pytest.raises(ValueError, match=r"observations must have shape \(N, 22\), got \(2, 3\)"):
        PurePursuitController().act_batch(np.zeros((2, 3)))


def test_without_the_governors_inputs():
    config = EnvConfig(observation=ObservationConfig(safety=False))
    ctrl = PurePursuitController.for_config(config)
    layout = ObservationLayout.default(config.observation)
    o = np.zeros(layout.size, dtype=np.float32)
    o[layout.index["leader_speed"]] = o[layout.index["own_speed"]] = 0.3
    o[layout.lookahead_slice] = np.array([(0.5 * (k + 1), 0.0) for k in range(5)]).reshape(-1)
    assert ctrl.command("f", o) == (pytest.approx(0.3, abs=1e-6), 0.0)


def _figures(log):
    out = {}
    for agent in log.agents:
        s = follower_summary(log, agent)
        out[agent] = {"track_rms": s["tracking_error_m"]["overall"]["rms"],
                      "track_rms_ss": s["tracking_error_m"]["steady_state"]["rms"],
                      "gap_rms": s["gap_error_m"]["overall"]["rms"],
                      "gap_rms_ss": s["gap_error_m"]["steady_state"]["rms"], "collided": s["collided"]}
    return out


@pytest.fixture(scope="module")
def paper_runs():
    env = platoon_env.parallel_env(scenario="paper", localization="ground_truth")
    pp = run_episode(env, PurePursuitController.for_env(env), seed=0)
    paper = run_episode(env, PaperController.for_env(env), seed=0)
    env.close()
    return pp, paper


@pytest.mark.slow
def test_paper_scenario_against_the_paper_controller(paper_runs):
    """Full 722 s paper run with ground truth, both controllers on the same episode. Measured
    (steady-state RMS, follower 1 / 2): pure pursuit tracking 8 / 16 mm, gap 15 / 13 mm; paper
    controller tracking 9 / 17 mm, gap 8 / 12 mm."""
    pp, paper = paper_runs
    assert pp.sim_time_s == pytest.approx(722.0)
    ours, theirs = _figures(pp), _figures(paper)
    print("\npure pursuit:", ours, "\npaper controller:", theirs)
    for agent in pp.agents:
        f, g = ours[agent], theirs[agent]
        assert not f["collided"], agent
        assert f["track_rms_ss"] <= 0.03 and f["gap_rms_ss"] <= 0.03, (agent, f)
        assert f["track_rms"] <= 0.08 and f["gap_rms"] <= 0.05, (agent, f)
        # the same league as the paper's controller (measured ratios 0.9-1.8)
        assert f["track_rms_ss"] <= 2.0 * g["track_rms_ss"] and f["gap_rms_ss"] <= 3.0 * g["gap_rms_ss"], (f, g)


@pytest.mark.slow
def test_short_slam_run_without_collision():
    """60 s of the paper scenario on the paper's SLAM: no collision, errors of a working follower (measured
    overall RMS: tracking 8 / 13 mm, gap 13 / 12 mm)."""
    env = platoon_env.parallel_env(scenario="paper", localization="slam", max_cycles=600)
    log = run_episode(env, PurePursuitController.for_env(env), seed=0)
    env.close()
    assert log.sim_time_s == pytest.approx(60.0)
    for agent, f in _figures(log).items():
        assert not f["collided"], agent
        assert f["track_rms"] <= 0.05 and math.isfinite(f["gap_rms"]) and f["gap_rms"] <= 0.05, (agent, f)
