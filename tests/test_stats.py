"""Aggregate statistics: closed forms, interval coverage, probability of improvement, profiles."""

import numpy as np
import pytest

from training import stats


def test_iqm_closed_form():
    # 0..99: the middle half is 25..74, mean 49.5; the layout over runs x tasks does not matter
    assert stats.iqm(np.arange(100.0).reshape(100, 1)) == pytest.approx(49.5)
    assert stats.iqm(np.arange(100.0).reshape(20, 5)) == pytest.approx(49.5)
    # an outlier does not move the IQM: 0..7 with 7 -> 1000: the middle half is still 2..5
    x = np.arange(8.0)
    x[-1] = 1000.0
    assert stats.iqm(x.reshape(4, 2)) == pytest.approx(3.5)


def test_mean_median_of_task_means():
    x = np.array([[1.0, 10.0, 100.0], [3.0, 30.0, 300.0]])  # task means 2, 20, 200
    assert stats.mean(x) == pytest.approx(74.0)
    assert stats.median(x) == pytest.approx(20.0)


def test_optimality_gap_both_directions():
    x = np.array([[0.2, 1.5], [0.6, 0.9]])
    # higher is better: shortfall from 1: (0.8 + 0 + 0.4 + 0.1) / 4
    assert stats.optimality_gap(x, 1.0) == pytest.approx(0.325)
    # lower is better: excess over 0.5: (0 + 1.0 + 0.1 + 0.4) / 4
    assert stats.optimality_gap(x, 0.5, higher_is_better=False) == pytest.approx(0.375)


def test_matches_rliable_point_estimates():
    metrics = pytest.importorskip("rliable.metrics")
    rng = np.random.default_rng(3)
    x, y = rng.normal(size=(7, 4)), rng.normal(0.3, 1.0, size=(9, 4))
    y[:, 1] = np.round(y[:, 1])  # ties
    x[:, 1] = np.round(x[:, 1])
    assert stats.iqm(x) == pytest.approx(metrics.aggregate_iqm(x))
    assert stats.mean(x) == pytest.approx(metrics.aggregate_mean(x))
    assert stats.median(x) == pytest.approx(metrics.aggregate_median(x))
    assert stats.optimality_gap(x, 0.5) == pytest.approx(metrics.aggregate_optimality_gap(x, 0.5))
    assert stats.probability_of_improvement(x, y) == pytest.approx(metrics.probability_of_improvement(x, y))


@pytest.mark.parametrize("statistic", ["iqm", "mean"])
def test_interval_coverage_on_normal_data(statistic):
    """Over 300 experiments of 10 runs x 3 tasks from N(1, 2^2), the 95 % interval holds the true
    value (1: the IQM of a symmetric distribution is its centre) in about 95 % of them."""
    rng = np.random.default_rng(12345)
    hits = 0
    repeats = 300
    for _ in range(repeats):
        x = rng.normal(1.0, 2.0, size=(10, 3))
        ci = stats.interval_estimate(x, statistic, rng=rng, n_resamples=1000)
        assert ci.low <= ci.point <= ci.high
        hits += ci.low <= 1.0 <= ci.high
    # binomial std at 95 % over 300: 1.3 %; the percentile bootstrap runs slightly narrow at n = 30
    assert 0.89 <= hits / repeats <= 0.99, hits / repeats


def test_interval_is_deterministic_per_seed():
    x = np.random.default_rng(0).normal(size=(6, 2))
    a = stats.interval_estimate(x, rng=7, n_resamples=500)
    b = stats.interval_estimate(x, rng=np.random.default_rng(7), n_resamples=500)
    c = stats.interval_estimate(x, rng=8, n_resamples=500)
    assert a == b
    assert (a.low, a.high) != (c.low, c.high)


def test_aggregate_estimates_independent_of_other_algorithms():
    rng = np.random.default_rng(1)
    x, y = rng.normal(size=(5, 2)), rng.normal(size=(5, 2))
    both = stats.aggregate_estimates({"x": x, "y": y}, rng=11, n_resamples=300)
    alone = stats.aggregate_estimates({"x": x}, rng=11, n_resamples=300)
    assert both["x"] == alone["x"]
    assert set(both["y"]) == {"iqm", "mean", "median"}
    again = stats.aggregate_estimates({"x": x, "y": y}, rng=11, n_resamples=300)
    assert again == both


def test_bca_and_basic_methods_bracket_the_point():
    x = np.random.default_rng(2).exponential(size=(12, 2))
    for method in ("basic", "bca"):
        ci = stats.interval_estimate(x, "mean", rng=0, n_resamples=2000, method=method)
        assert ci.low < ci.point < ci.high


def test_probability_of_improvement_identical_and_dominating():
    rng = np.random.default_rng(5)
    x = rng.normal(size=(40, 3))
    assert stats.probability_of_improvement(x, x) == pytest.approx(0.5)
    # two samples of one distribution: P ~ 0.5 on average, and its interval holds 0.5 ~95 % of the time
    points, hits = [], 0
    for _ in range(200):
        a, b = rng.normal(size=(10, 2)), rng.normal(size=(10, 2))
        ci = stats.probability_of_improvement_ci(a, b, rng=rng, n_resamples=500)
        points.append(ci.point)
        hits += ci.low <= 0.5 <= ci.high
    assert np.mean(points) == pytest.approx(0.5, abs=0.02)
    assert 0.88 <= hits / 200 <= 1.0, hits / 200
    y = rng.normal(size=(40, 3))
    dominating = stats.probability_of_improvement_ci(x + 100.0, y, rng=0, n_resamples=500)
    assert (dominating.point, dominating.low, dominating.high) == (1.0, 1.0, 1.0)


def test_probability_of_improvement_lower_is_better():
    errors_small = np.full((4, 2), 0.01)
    errors_large = np.full((5, 2), 0.05)
    assert stats.probability_of_improvement(errors_small, errors_large, higher_is_better=False) == 1.0
    assert stats.probability_of_improvement(errors_small, errors_large) == 0.0
    # one tie in four pairs of the single task: (2 wins + 1/2) / 4
    x, y = np.array([[1.0], [2.0]]), np.array([[2.0], [3.0]])
    assert stats.probability_of_improvement(x, y, higher_is_better=False) == pytest.approx(0.875)


def test_performance_profiles_are_monotone_with_bands():
    rng = np.random.default_rng(9)
    scores = {"a": rng.normal(size=(8, 3)), "b": rng.normal(0.5, 1.0, size=(8, 3))}
    taus = stats.tau_grid(scores, n=41)
    for higher in (True, False):
        profiles = stats.performance_profiles(scores, taus, rng=3, higher_is_better=higher, n_resamples=500)
        for p in profiles.values():
            steps = np.diff(p.fraction)
            assert np.all(steps <= 0) if higher else np.all(steps >= 0)
            for band in (p.low, p.high):
                assert np.all(np.diff(band) <= 1e-12) if higher else np.all(np.diff(band) >= -1e-12)
            assert np.all(p.low <= p.fraction + 1e-12) and np.all(p.fraction <= p.high + 1e-12)
        # the grid spans every score: no score is above its top (below its bottom)
        a = profiles["a"]
        assert (a.fraction[-1] if higher else a.fraction[0]) == 0.0


def test_profile_closed_form():
    x = np.array([[0.1, 0.4], [0.2, 0.3]])
    p = stats.performance_profile(x, [0.0, 0.25, 0.5], rng=0, n_resamples=100)
    np.testing.assert_allclose(p.fraction, [1.0, 0.5, 0.0])
    q = stats.performance_profile(x, [0.0, 0.25, 0.5], rng=0, n_resamples=100, higher_is_better=False)
    np.testing.assert_allclose(q.fraction, [0.0, 0.5, 1.0])


@pytest.mark.parametrize("bad, message", [
    (np.array([[1.0, np.nan], [2.0, 3.0]]), r"scores must be finite, got nan at run 0, task 1"),
    (np.array([[1.0, np.inf], [2.0, 3.0]]), r"got inf at run 0, task 1"),
    (np.arange(5.0), r"scores must have shape \(runs, tasks\).*got shape \(5,\)"),
    (np.ones((1, 3)), r"scores has 1 run\(s\).*at least 2, got shape \(1, 3\)"),
    ([["a", "b"]], r"scores must be a numeric array"),
])
def test_bad_scores_are_named(bad, message):
    with pytest.raises(ValueError, match=message):
        stats.interval_estimate(bad, rng=0)


def test_bad_options_are_named():
    x = np.ones((3, 2))
    with pytest.raises(ValueError, match=r"confidence must be in \(0, 1\), got 1.5"):
        stats.interval_estimate(x, rng=0, confidence=1.5)
    with pytest.raises(ValueError, match=r"method must be one of .*got 'bootstrap'"):
        stats.interval_estimate(x, rng=0, method="bootstrap")
    with pytest.raises(ValueError, match=r"statistic must be one of .*got 'max'"):
        stats.interval_estimate(x, "max", rng=0)
    with pytest.raises(ValueError, match=r"needs a finite gamma, got gamma=None"):
        stats.interval_estimate(x, "optimality_gap", rng=0)
    with pytest.raises(ValueError, match=r"rng must be a numpy.random.Generator or a seed.*got None"):
        stats.interval_estimate(x, rng=None)
    with pytest.raises(ValueError, match=r"higher_is_better must be a bool, got 'no'"):
        stats.probability_of_improvement(x, x, higher_is_better="no")
    with pytest.raises(ValueError, match=r"same tasks.*\(3, 2\) and \(3, 3\)"):
        stats.probability_of_improvement(x, np.ones((3, 3)))
    with pytest.raises(ValueError, match=r"same tasks.*'a': 2, 'b': 3"):
        stats.aggregate_estimates({"a": x, "b": np.ones((3, 3))}, rng=0)
    with pytest.raises(ValueError, match=r"taus must be strictly increasing"):
        stats.performance_profile(x, [1.0, 0.0], rng=0)
    with pytest.raises(ValueError, match=r"score_dict\['b'\] must be finite"):
        stats.aggregate_estimates({"a": x, "b": np.full((3, 2), np.nan)}, rng=0)
