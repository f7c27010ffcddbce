"""The marl-eval results format: writer, strict JSON, validator, reader, score matrices."""

import copy
import json

import numpy as np
import pytest

from training import stats
from training.results import BenchmarkResults, ResultsError, read_results, score_matrices, validate_results

TASKS = ("nominal", "bursty_loss")
ALGORITHMS = ("paper", "ppo")
SEEDS = (0, 1, 2)


def _results(with_undefined: bool = False) -> BenchmarkResults:
    rng = np.random.default_rng(0)
    res = BenchmarkResults()
    for task in TASKS:
        for algo in ALGORITHMS:
            for seed in SEEDS:
                for step in (1000, 2000):
                    res.add("platoon", task, algo, seed, {"track_rms_m": rng.uniform(0, 0.1, 4),
                                                          "collided": [False, True, False, False]},
                            step_count=step)
                gap = list(rng.uniform(0, 0.05, 4))
                if with_undefined and seed == 1:
                    gap[2] = float("nan")
                res.add("platoon", task, algo, seed, {"track_rms_m": rng.uniform(0, 0.1, 4), "gap_rms_m": gap})
    return res


def test_layout_is_marl_eval():
    data = _results().to_json_dict()
    run = data["platoon"]["bursty_loss"]["ppo"]["seed_2"]
    assert list(run) == ["step_0", "step_1", "absolute_metrics"]
    assert run["step_1"]["step_count"] == 2000
    assert run["step_0"]["collided"] == [0.0, 1.0, 0.0, 0.0]
    assert set(run["absolute_metrics"]) == {"track_rms_m", "gap_rms_m"}


def test_round_trip_and_strict_json(tmp_path):
    res = _results(with_undefined=True)
    text = res.to_json()
    json.dumps(json.loads(text), allow_nan=False)  # strict JSON throughout
    assert "NaN" not in text and "Infinity" not in text
    block = json.loads(text)["platoon"]["nominal"]["ppo"]["seed_1"]["absolute_metrics"]
    assert block["gap_rms_m"][2] is None and block["gap_rms_m_count"] == 3
    path = tmp_path / "results.json"
    res.write(path)
    back = read_results(path)
    assert back == res
    assert back.to_json() == text


def test_infinite_and_malformed_values_are_refused():
    res = BenchmarkResults()
    with pytest.raises(ResultsError, match=r"platoon/t/a/seed_0/absolute_metrics/x\[1\] must be finite.*got inf"):
        res.add("platoon", "t", "a", 0, {"x": [1.0, float("inf")]})
    with pytest.raises(ResultsError, match=r"x\[0\] must be a number or None, got 'a'"):
        res.add("platoon", "t", "a", 0, {"x": ["a"]})
    with pytest.raises(ResultsError, match=r"one value per evaluation episode, got lengths \{'x': 2, 'y': 1\}"):
        res.add("platoon", "t", "a", 0, {"x": [1.0, 2.0], "y": [1.0]})
    with pytest.raises(ResultsError, match=r"seed must be an integer >= 0, got -1"):
        res.add("platoon", "t", "a", -1, {"x": [1.0]})
    res.add("platoon", "t", "a", 0, {"x": [1.0]}, step_count=5)
    with pytest.raises(ResultsError, match=r"step_count 5 was added twice"):
        res.add("platoon", "t", "a", 0, {"x": [2.0]}, step_count=5)


def _absolute_first(runs):
    run = runs["seed_1"]
    runs["seed_1"] = {"absolute_metrics": run.pop("absolute_metrics"), **run}


def _broken(edit):
    data = copy.deepcopy(_results().to_json_dict())
    edit(data)
    return data


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["platoon"]["bursty_loss"].pop("ppo"), r"platoon: every entry must have the same algorithms"),
    (lambda d: d["platoon"]["nominal"]["ppo"].pop("seed_1"), r"platoon: every entry must have the same runs"),
    (lambda d: d["platoon"]["nominal"]["ppo"]["seed_1"].pop("step_1"),
     r"platoon: every entry must have the same steps and metrics"),
    (lambda d: d["platoon"]["nominal"]["ppo"]["seed_1"]["step_0"].pop("collided"),
     r"same steps and metrics"),
    (lambda d: d["platoon"]["nominal"]["ppo"]["seed_1"]["step_0"].update(step_count=-3),
     r"seed_1/step_0/step_count must be an integer >= 0, got -3"),
    (lambda d: d["platoon"]["nominal"]["ppo"]["seed_1"]["step_1"].update(step_count=500),
     r"seed_1/step_1/step_count must increase from step to step, got 500 after 1000"),
    (lambda d: d["platoon"]["nominal"]["ppo"]["seed_1"]["step_0"].update(track_rms_m=[0.1, "x", 0.1, 0.1]),
     r"seed_1/step_0/track_rms_m\[1\] must be a finite number or null, got 'x'"),
    (lambda d: d["platoon"]["nominal"]["ppo"]["seed_1"]["step_0"].update(track_rms_m=[0.1, None, 0.1, 0.1]),
     r"holds 1 null\(s\): track_rms_m_count must be 3 \(its defined values\), got None"),
    (lambda d: d["platoon"]["nominal"]["ppo"]["seed_1"]["step_0"].update(track_rms_m=[]),
     r"track_rms_m must be a non-empty list"),
    (lambda d: d["platoon"]["nominal"]["ppo"]["seed_1"]["step_0"].update(track_rms_m=[0.1]),
     r"one value per evaluation episode, got lengths \[1, 4\]"),
    (lambda d: d["platoon"]["nominal"]["ppo"]["seed_1"].update(final={}), r"'final' is neither step_<k>"),
    (lambda d: _absolute_first(d["platoon"]["nominal"]["ppo"]), r"absolute_metrics must be the run's last entry"),
    (lambda d: d.update(other=[]), r"results: other must be a non-empty object of tasks"),
])
def test_validator_names_what_is_broken(edit, message):
    with pytest.raises(ResultsError, match=message):
        validate_results(_broken(edit))


def test_reader_refuses_nan_literals(tmp_path):
    path = tmp_path / "r.json"
    path.write_text('{"platoon": {"t": {"a": {"seed_0": {"absolute_metrics": {"x": [NaN]}}}}}}')
    with pytest.raises(ResultsError, match=r"r.json: NaN is not valid strict JSON"):
        read_results(path)
    path.write_text("{")
    with pytest.raises(ResultsError, match=r"r.json: not valid JSON"):
        read_results(path)


def test_score_matrices_feed_the_statistics(tmp_path):
    res = _results(with_undefined=True)
    res.write(tmp_path / "results.json")
    table = score_matrices(read_results(tmp_path / "results.json"), "platoon", "gap_rms_m")
    assert table.tasks == TASKS and table.runs == ("seed_0", "seed_1", "seed_2")
    assert set(table.scores) == set(ALGORITHMS)
    assert table.scores["ppo"].shape == (3, 2)
    # an entry is the mean of the run's defined episode values
    block = res.to_json_dict()["platoon"]["bursty_loss"]["ppo"]["seed_1"]["absolute_metrics"]["gap_rms_m"]
    assert table.scores["ppo"][1, 1] == pytest.approx(np.mean([x for x in block if x is not None]))
    estimates = stats.aggregate_estimates(table.scores, rng=0, n_resamples=200)
    assert set(estimates) == set(ALGORITHMS)
    p = stats.probability_of_improvement_ci(table.scores["ppo"], table.scores["paper"], rng=0,
                                            higher_is_better=False, n_resamples=200)
    assert 0.0 <= p.low <= p.point <= p.high <= 1.0
    during = score_matrices(res, "platoon", "track_rms_m", step="last")
    first = score_matrices(res, "platoon", "track_rms_m", step=0)
    assert during.scores["paper"].shape == first.scores["paper"].shape == (3, 2)


def test_score_matrices_errors():
    res = _results()
    with pytest.raises(ResultsError, match=r"metric 'nope' is not in the results; they hold \['gap_rms_m', "):
        score_matrices(res, "platoon", "nope")
    with pytest.raises(ResultsError, match=r"env 'x' is not in the results"):
        score_matrices(res, "x", "gap_rms_m")
    with pytest.raises(ResultsError, match=r"step must be .* got 7"):
        score_matrices(res, "platoon", "track_rms_m", step=7)
    undefined = BenchmarkResults()
    for seed in (0, 1):
        undefined.add("platoon", "t", "a", seed, {"x": [None, None] if seed else [1.0, 2.0]})
    with pytest.raises(ResultsError, match=r"platoon/t/a/seed_1/x: every value is null"):
        score_matrices(undefined, "platoon", "x")
