"""A configuration that cannot run is refused when it is built, with one ConfigError naming the
field and the value; inputs are checked when they are given (actions, seeds); results files are
strict JSON."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

import platoon_env
from platoon_env.config import (
    CommsSpec,
    ConfigError,
    ControllerGains,
    EnvConfig,
    Kidnapping,
    LaserFaults,
    LaserSpec,
    OdometryNoise,
    PathConfig,
    RewardConfig,
    RobotSpec,
    SafetySpec,
)
from platoon_env.config._validate import Flag, Integer, Real, Windows, domains
from platoon_env.control.path import fillet_polyline
from platoon_env.core.checks import (
    FORMATION_MARGIN_M,
    RANDOM_MIN_SPACING_M,
    check_scenario_fits,
    formation_min_distance,
)
from platoon_env.envs.parallel import validated_action
from platoon_env.maps.grid import OccupancyMap
from platoon_env.task.formation import FormationPhase, FormationSchedule, column_schedule
from platoon_env.task.scenarios import BUILTIN_SCENARIOS as SCENARIOS
from platoon_env.task.scenarios import Setup as Scenario
from platoon_env.task.scenarios import make_scenario

SPECS = [f.default_factory for f in dataclasses.fields(EnvConfig)
         if f.default_factory is not dataclasses.MISSING and domains(f.default_factory)] + [Kidnapping]


# ---------------------------------------------------------------------- every field's domain
def _beyond(d):
    """Values just outside each closed end of a numeric domain, and each open end itself."""
    if isinstance(d, Integer):
        return [d.lo - 1, d.hi + 1]
    span = max(abs(d.lo), abs(d.hi), 1.0)
    return [d.lo if d.lo_open else d.lo - 1e-9 * span, d.hi if d.hi_open else d.hi + 1e-9 * span]


def _make(cls, **kw):
    return cls(**({"time_s": 1.0} if cls is Kidnapping else {}) | kw)


@pytest.mark.parametrize("cls", SPECS, ids=lambda c: c.__name__)
def test_every_declared_field_refuses_values_outside_its_domain_naming_field_and_value(cls):
    for name, d in domains(cls).items():
        bad = [None, "1", [1.0]]
        if isinstance(d, (Real, Integer)):
            bad += _beyond(d) + [True, math.nan, math.inf, 2**62 * 1.0]
        if isinstance(d, Integer):
            bad.append(float(d.lo) + 0.5)
        if isinstance(d, Flag):
            bad += [1, 0.0]
        if isinstance(d, Windows):
            bad += [((-1.0, 1.0),), ((0.0, math.nan),), ((1.0,),), ((0.0, 1.0),) * (d.max_count + 1)]
        for value in bad:
            with pytest.raises(ConfigError) as exc:
                _make(cls, **{name: value})
            assert f"{cls.__name__}.{name}" in str(exc.value), (name, value, str(exc.value))
            if isinstance(value, (int, float)) and not isinstance(value, bool) and not isinstance(d, Windows):
                assert repr(value) in str(exc.value), (name, value, str(exc.value))


@pytest.mark.parametrize("cls", SPECS, ids=lambda c: c.__name__)
def test_the_ends_of_every_domain_are_accepted_or_refused_by_a_named_check_between_fields(cls):
    for name, d in domains(cls).items():
        if not isinstance(d, (Real, Integer)):
            continue
        lo = float(np.nextafter(d.lo, d.hi)) if getattr(d, "lo_open", False) else d.lo
        hi = float(np.nextafter(d.hi, d.lo)) if getattr(d, "hi_open", False) else d.hi
        for value in (lo, hi):
            try:
                spec = _make(cls, **{name: value})
            except ConfigError as exc:  # a check between fields (e.g. track width within the footprint)
                assert not str(exc).startswith(f"{cls.__name__}.{name} must be in"), str(exc)
                continue
            assert getattr(spec, name) == value


@pytest.mark.parametrize("make, field, value", [
    (lambda: OdometryNoise(wheel_noise_var_per_m=2**62), "OdometryNoise.wheel_noise_var_per_m", "4611686018427387904"),
    (lambda: RobotSpec(wheel_radius_m=1e12), "RobotSpec.wheel_radius_m", "1000000000000.0"),
    (lambda: RobotSpec(max_speed_mps=1e12), "RobotSpec.max_speed_mps", "1000000000000.0"),
    (lambda: RobotSpec(max_yaw_accel_radps2=1e6), "RobotSpec.max_yaw_accel_radps2", "1000000.0"),
    (lambda: RobotSpec(radius_m=1e-12), "RobotSpec.radius_m", "1e-12"),
    (lambda: LaserSpec(max_range_m=1e-12), "LaserSpec.max_range_m", "1e-12"),
    (lambda: ControllerGains(k1_per_m2=1e12), "ControllerGains.k1_per_m2", "1000000000000.0"),
    (lambda: PathConfig(smoothing_std_m=1e6), "PathConfig.smoothing_std_m", "1000000.0"),
    (lambda: PathConfig(max_curvature_per_m=2**62), "PathConfig.max_curvature_per_m", "4611686018427387904"),
    (lambda: RewardConfig(collision_penalty=1e300), "RewardConfig.collision_penalty", "1e+300"),
    (lambda: RewardConfig(alive_bonus=-1e12), "RewardConfig.alive_bonus", "-1000000000000.0"),
    (lambda: RewardConfig(error_clip_m=1e6), "RewardConfig.error_clip_m", "1000000.0"),
    (lambda: CommsSpec(outages=((1e300, 1.0),)), "CommsSpec.outages[0].start_s", "1e+300"),
    (lambda: LaserFaults(glass_seed=2**64), "LaserFaults.glass_seed", "18446744073709551616"),
    (lambda: Kidnapping(time_s=1e300), "Kidnapping.time_s", "1e+300"),
    (lambda: SafetySpec(brake_decel_mps2=0.0), "SafetySpec.brake_decel_mps2", "0.0"),
])
def test_physically_meaningless_values_are_refused(make, field, value):
    with pytest.raises(ConfigError) as exc:
        make()
    assert str(exc.value).startswith(field) and value in str(exc.value), str(exc.value)


def test_numbers_are_stored_as_python_floats_and_windows_as_float_pairs():
    spec = RobotSpec(radius_m=np.float64(0.3), max_speed_mps=1)
    assert type(spec.radius_m) is float and type(spec.max_speed_mps) is float
    assert CommsSpec(outages=[[1, 2]]).outages == ((1.0, 2.0),)


# ---------------------------------------------------------------------- checks between fields
@pytest.mark.parametrize("kwargs, start", [
    ({"laser_faults": LaserFaults(spurious_probability=0.1, spurious_max_range_m=0.02)},
     "LaserFaults.spurious_max_range_m must be > LaserSpec.min_range_m (0.02)"),
    ({"robot": RobotSpec(max_accel_mps2=0.3)}, "SafetySpec.brake_decel_mps2 must be <= RobotSpec.max_accel_mps2 (0.3)"),
    ({"n_followers": 2, "kidnappings": (Kidnapping(time_s=1.0, robot=3),)},
     "EnvConfig.kidnappings[0].robot must be in [0, 2] (0 = the leader; n_followers = 2), got 3"),
])
def test_env_config_refuses_inconsistent_specs(kwargs, start):
    with pytest.raises(ConfigError) as exc:
        EnvConfig(**kwargs)
    assert str(exc.value).startswith(start), str(exc.value)


def test_a_spurious_range_below_the_minimum_range_is_fine_while_spurious_returns_are_off():
    EnvConfig(laser_faults=LaserFaults(spurious_max_range_m=0.01))


# ---------------------------------------------------------------------- the scenario checks
@pytest.mark.parametrize("scenario", ["paper", "corridor", "office"])
def test_a_robot_too_big_for_the_formation_is_refused_when_the_env_is_built(scenario):
    """Radius 1.0 used to pass construction and fail at reset ("robot overlaps a wall or robot")."""
    with pytest.raises(ConfigError) as exc:
        platoon_env.parallel_env(scenario=scenario, robot=RobotSpec(radius_m=1.0))
    assert str(exc.value) == (f"RobotSpec.radius_m = 1.0 does not fit scenario {scenario!r}: robots 0 and 1 "
                              "(0 = the leader) start 1.500 m apart, less than 2 radii")


def test_the_largest_radius_the_column_leaves_room_for_runs():
    """The column is 1.5 m apart: 2 * 0.7 + 0.1 m fits exactly; 0.71 does not."""
    env = platoon_env.parallel_env(scenario="paper", robot=RobotSpec(radius_m=0.7), max_cycles=20)
    env.reset(seed=0)
    for _ in range(20):
        env.step({a: np.array([0.2, 0.0]) for a in env.agents})
    with pytest.raises(ConfigError, match=r"RobotSpec.radius_m = 0.71 does not fit scenario 'paper': its formation "
                                          r"puts robots 0 and 1 .* 1.500 m apart at t = 0.0 s, less than their "
                                          r"radii \+ 0.1 m = 1.520 m"):
        platoon_env.parallel_env(scenario="paper", robot=RobotSpec(radius_m=0.71))


def test_the_random_scenario_is_checked_for_every_seed_not_only_the_probe():
    cfg = EnvConfig(scenario="random", robot=RobotSpec(radius_m=0.65))
    probe = make_scenario("random", np.random.default_rng(0))
    assert formation_min_distance(probe.schedule)[0] >= 2 * 0.65 + FORMATION_MARGIN_M  # the probe alone passes
    with pytest.raises(ConfigError, match=r"RobotSpec.radius_m = 0.65 does not fit scenario 'random': its formations "
                                          r"\(drawn per episode\) put consecutive robots as close as 1.3 m"):
        check_scenario_fits(cfg, probe)


def test_random_formations_keep_the_spacing_the_check_assumes():
    for seed in range(60):
        sc = make_scenario("random", np.random.default_rng(seed), int(1 + seed % 8))
        assert formation_min_distance(sc.schedule)[0] >= RANDOM_MIN_SPACING_M - 1e-9, seed


def test_a_radius_that_fits_every_random_formation_resets_on_many_seeds():
    env = platoon_env.parallel_env(scenario="random", robot=RobotSpec(radius_m=0.6), n_followers=4, max_cycles=2)
    for seed in range(8):
        env.reset(seed=seed)


def _corridor_scenario(half_width_m: float, schedule: FormationSchedule) -> Scenario:
    """A straight corridor along y = 5 m whose free band is |y - 5| < half_width_m (cell edges)."""
    res = 0.05
    occ = np.ones((200, 600), dtype=bool)
    rows = int(round((5.0 - half_width_m) / res)), int(round((5.0 + half_width_m) / res))
    occ[rows[0]:rows[1], 10:-10] = False
    route = fillet_polyline(np.array([[1.0, 5.0], [29.0, 5.0]]), 2.0, 0.05, False)
    start = float(max(schedule.phases[0].d2_m)) + 1.0
    return Scenario("narrow", OccupancyMap(occ, res), route, 0.2, 60.0, schedule, start, False)


def test_the_start_must_be_free_for_the_disc_and_the_error_says_how_much_room_there_is():
    sc = _corridor_scenario(0.6, column_schedule(2, 1.6))
    check_scenario_fits(EnvConfig(robot=RobotSpec(radius_m=0.6)), sc)  # exactly the half width
    with pytest.raises(ConfigError) as exc:
        check_scenario_fits(EnvConfig(robot=RobotSpec(radius_m=0.65)), sc)
    assert str(exc.value) == ("RobotSpec.radius_m = 0.65 does not fit scenario 'narrow': robot 0's start "
                              "(5.20, 5.00) m has room for a radius of 0.600 m only (0 = the leader)")


def test_robots_that_would_start_on_each_other_are_refused():
    side_by_side = FormationSchedule((FormationPhase(0.0, (0.3, -0.3), (1.5, 1.5)),))
    sc = _corridor_scenario(2.0, side_by_side)
    with pytest.raises(ConfigError, match=r"robots 1 and 2 \(0 = the leader\) start 0.600 m apart, less than 2 radii"):
        check_scenario_fits(EnvConfig(robot=RobotSpec(radius_m=0.31, track_width_m=0.4)), sc)


def test_formation_min_distance_is_exact_between_breakpoints():
    # followers 1 and 2 swap sides at the same gap: they meet half way, 10 s after the change
    swap = FormationSchedule((FormationPhase(0.0, (1.0, -1.0), (2.0, 2.0)),
                              FormationPhase(100.0, (-1.0, 1.0), (2.0, 2.0))))
    d, t, i, j = formation_min_distance(swap)
    assert (i, j) == (1, 2) and d == pytest.approx(0.0, abs=1e-12) and t == pytest.approx(110.0)
    # one follower crosses behind the leader at gap 1 m: closest (1 m) in the middle of its ramp
    cross = FormationSchedule((FormationPhase(0.0, (-1.0,), (1.0,)), FormationPhase(50.0, (1.0,), (1.0,))))
    assert formation_min_distance(cross) == pytest.approx((1.0, 60.0, 0, 1))
    assert formation_min_distance(column_schedule(3, 1.7))[0] == pytest.approx(1.7)
    # with steps (infinite rates) the swap is a jump, checked as a straight move: they meet at the change
    steps = FormationSchedule(swap.phases, math.inf, math.inf)
    assert formation_min_distance(steps)[:1] == pytest.approx((0.0,))
    # and the new set-points after a step are checked too: here follower 1 jumps next to the leader
    jump = FormationSchedule((FormationPhase(0.0, (0.0,), (2.0,)), FormationPhase(10.0, (0.0,), (0.4,))),
                             math.inf, math.inf)
    assert formation_min_distance(jump)[0] == pytest.approx(0.4)


def test_the_paper_formation_leaves_room_for_the_default_robot():
    d, *_ = formation_min_distance(make_scenario("paper", np.random.default_rng(0)).schedule)
    assert d == pytest.approx(1.5) and d >= 2 * RobotSpec().radius_m + FORMATION_MARGIN_M


@pytest.mark.parametrize("n_followers", [None, 1])
def test_a_kidnapping_of_a_robot_the_platoon_lacks_is_refused_when_the_env_is_built(n_followers):
    robot = 99 if n_followers is None else 2
    kw = {} if n_followers is None else {"n_followers": n_followers}
    with pytest.raises(ConfigError) as exc:
        platoon_env.parallel_env(kidnappings=(Kidnapping(time_s=1.0, robot=robot),), **kw)
    assert str(exc.value).startswith("EnvConfig.kidnappings[0].robot must be in [0, ")
    assert str(exc.value).endswith(f"got {robot}")


def test_a_kidnapping_of_the_last_follower_runs():
    env = platoon_env.parallel_env(kidnappings=(Kidnapping(time_s=0.2, robot=2, dx_m=0.3),), max_cycles=5)
    env.reset(seed=0)
    x0 = env.world.poses[2, 0]
    for _ in range(5):
        env.step({a: np.zeros(2) for a in env.agents})
    assert env.world.poses[2, 0] == pytest.approx(x0 + 0.3, abs=0.05)


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_every_scenario_fits_the_default_robot_with_up_to_eight_followers(scenario):
    for n in (1, 2, 8):
        check_scenario_fits(EnvConfig(), make_scenario(scenario, np.random.default_rng(0), n))


# ---------------------------------------------------------------------- actions and seeds
@pytest.mark.parametrize("bad", [np.array([1 + 1j, 0.0]), np.array([True, False]), ["a", "b"], "ab", None,
                                 np.array([object(), object()]), {"v": 1.0}])
def test_actions_that_are_not_real_numbers_are_refused(bad):
    with pytest.raises(ValueError, match=r"action of 'follower_1' must hold real numbers"):
        validated_action("follower_1", bad)


def test_int_and_float32_actions_are_taken():
    assert validated_action("f", [1, -3]).tolist() == [1.0, -1.0]
    assert validated_action("f", np.array([0.5, 0.25], np.float32)).tolist() == [0.5, 0.25]


def test_the_vector_env_refuses_complex_actions():
    env = platoon_env.vector_env(1, max_cycles=5)
    env.reset()
    with pytest.raises(ValueError, match="actions must hold real numbers"):
        env.step(np.zeros((env.num_envs, 2), dtype=complex))


def _aec_cycle(env, actions):
    for _ in range(env.num_agents):
        env.step(actions[env.agent_selection])


def test_a_bad_aec_action_is_refused_at_once_and_changes_nothing():
    """The bad action raises for the agent that gives it; a valid action follows and the episode
    goes on exactly as one that never saw the bad action."""
    ref, env = platoon_env.env(max_cycles=10), platoon_env.env(max_cycles=10)
    ref.reset(seed=4)
    env.reset(seed=4)
    go = {"follower_1": np.array([0.3, 0.1]), "follower_2": np.array([0.2, -0.1])}
    for bad in (np.array([np.nan, 0.0]), np.array([1 + 1j, 0.0]), np.zeros(3), "ab"):
        with pytest.raises(ValueError, match="action of 'follower_1'"):
            env.step(bad)
        assert env.agent_selection == "follower_1"
    env.step(go["follower_1"])
    with pytest.raises(ValueError, match=r"action of 'follower_2' must be finite, got \[0.0, inf\]"):
        env.step(np.array([0.0, np.inf]))
    env.step(go["follower_2"])
    _aec_cycle(ref, go)
    for _ in range(3):
        _aec_cycle(env, go)
        _aec_cycle(ref, go)
    for agent in env.agents:
        np.testing.assert_array_equal(env.observe(agent), ref.observe(agent))


def test_a_done_aec_agent_takes_only_none():
    env = platoon_env.env(max_cycles=1)
    env.reset(seed=0)
    _aec_cycle(env, {a: np.zeros(2) for a in env.agents})
    assert env.truncations[env.agent_selection]
    with pytest.raises(ValueError, match=r"action of 'follower_1' must be None: the agent is done"):
        env.step(np.zeros(2))
    env.step(None)


@pytest.mark.parametrize("seed", [-1, 2.5, True, "3"])
def test_vector_env_seed_refuses_what_reset_would(seed):
    env = platoon_env.vector_env(2, max_cycles=3)
    with pytest.raises(ValueError, match=f"seed must be None or an integer >= 0, got {seed!r}"):
        env.seed(seed)
    assert env.seed(7) == [7, 7, 8, 8]
    env.reset()


# ---------------------------------------------------------------------- results files
def _no_constants(name):
    raise AssertionError(f"results.json holds the bare constant {name}")


def test_evaluate_writes_strict_json_with_counts_where_a_figure_is_undefined(tmp_path):
    from training.evaluate import PolicySpec, evaluate

    evaluate([PolicySpec("baseline", "baseline")], tmp_path / "ev", episodes=1, paper_episodes=1, max_cycles=50,
             progress=False)
    data = json.loads((tmp_path / "ev" / "results.json").read_text(), parse_constant=_no_constants)
    for block in data["scenarios"].values():
        res = block["results"]["baseline"]
        for row in res["per_follower"]:
            assert row["steps"] == 50 and row["steady_samples"] == 0  # 5 s: no steady state yet
            assert row["track_rms_ss"] is None and row["gap_max_ss"] is None
            assert row["track_rms"] is not None and math.isfinite(row["track_rms"])
        assert res["summary"]["track_rms_ss"] == {"mean": None, "std": None, "n": 0}
        assert res["summary"]["track_rms"]["n"] == len(res["per_follower"])
    assert "–" in (tmp_path / "ev" / "results.md").read_text()
