"""Benchmark results in the ``marl-eval`` JSON format: writer, validator, reader, score matrices.

The file (strict JSON: no NaN, no Infinity) nests environment -> task -> algorithm -> run::

    {"platoon": {                                  # environment
      "bursty_loss": {                             # task (an evaluation condition)
        "ppo": {                                   # algorithm (policy)
          "seed_0": {                              # run (its training seed)
            "step_0": {"step_count": 100000,       # an evaluation during training
                       "track_rms_m": [0.021, 0.019, ...],   # one value per evaluation episode
                       "gap_rms_m": [0.011, null, ...],      # null: undefined for that episode
                       "gap_rms_m_count": 19},               # ... with the count of defined values
            "step_1": {...},
            "absolute_metrics": {"track_rms_m": [...], ...}  # the final held-out evaluation
    }}}}}

Rules the validator enforces (what ``marl-eval`` needs to aggregate a file): in an environment
every task has the same algorithms, every algorithm the same runs, every run the same steps (and
``absolute_metrics`` in all runs or none, always last), every step the same metrics;
``step_count`` is an integer >= 0 increasing from step to step; a metric is a non-empty list of
finite numbers or nulls, the same length as the other metrics of its step. A null stands for an
undefined figure (NaN in memory: e.g. a steady-state RMS of an episode without a steady-state
sample); a metric holding nulls carries ``<metric>_count``, the number of its defined values
(``marl-eval`` itself cannot average nulls: such a file is for these tools).

:class:`BenchmarkResults` collects results in memory (``add``), writes them
(:meth:`~BenchmarkResults.to_json` passes ``json.dumps(..., allow_nan=False)``) and reads them back
(:func:`read_results`, which validates first); :func:`score_matrices` turns one metric of one
environment into the ``{algorithm: (runs, tasks)}`` matrices :mod:`training.stats` takes.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["BenchmarkResults", "ResultsError", "ScoreMatrices", "validate_results", "read_results",
           "score_matrices", "run_key", "ABSOLUTE_METRICS", "STEP_COUNT", "COUNT_SUFFIX"]

ABSOLUTE_METRICS = "absolute_metrics"
STEP_COUNT = "step_count"
COUNT_SUFFIX = "_count"
RUN_PREFIX = "seed_"
STEP_RE = re.compile(r"step_(\d+)")
MAX_PROBLEMS = 20  # problems listed in one ResultsError


class ResultsError(ValueError):
    """A results file or an addition to it breaks the format; the message names the path
    (``env/task/algorithm/run/step/metric``) and the value."""


def run_key(seed: int) -> str:
    """The run's key: ``seed_<seed>``."""
    return f"{RUN_PREFIX}{seed}"


Values = tuple[float | None, ...]


@dataclass
class _Run:
    steps: dict[int, dict[str, Values]] = field(default_factory=dict)  # step_count -> metric -> values
    absolute: dict[str, Values] | None = None


def _clean_values(values: Any, where: str) -> Values:
    """Per-episode values: numbers (bools as 0/1) and NaN/None (undefined -> None); infinities and
    anything else are refused."""
    if isinstance(values, (str, bytes, Mapping)) or not isinstance(values, (Sequence, np.ndarray)):
        raise ResultsError(f"{where} must be a list of per-episode values, got {values!r}")
    out: list[float | None] = []
    for k, v in enumerate(np.asarray(values, dtype=object).reshape(-1) if isinstance(values, np.ndarray) else values):
        if v is None:
            out.append(None)
            continue
        if not isinstance(v, (bool, int, float, np.bool_, np.integer, np.floating)):
            raise ResultsError(f"{where}[{k}] must be a number or None, got {v!r}")
        x = float(v)
        if math.isnan(x):
            out.append(None)
        elif math.isinf(x):
            raise ResultsError(f"{where}[{k}] must be finite (or NaN/None for undefined), got {v!r}")
        else:
            out.append(x)
    if not out:
        raise ResultsError(f"{where} must hold at least one episode's value, got {values!r}")
    return tuple(out)


def _clean_metrics(metrics: Mapping[str, Any], where: str) -> dict[str, Values]:
    if not isinstance(metrics, Mapping) or not metrics:
        raise ResultsError(f"{where}: metrics must be a non-empty mapping name -> values, got {metrics!r}")
    out = {}
    for name, values in metrics.items():
        if not isinstance(name, str) or not name or name == STEP_COUNT:
            raise ResultsError(f"{where}: a metric name must be a non-empty string other than {STEP_COUNT!r}, "
                               f"got {name!r}")
        out[name] = _clean_values(values, f"{where}/{name}")
    for name in out:
        if name.endswith(COUNT_SUFFIX) and name[: -len(COUNT_SUFFIX)] in out:
            raise ResultsError(f"{where}: metric {name!r} clashes with the count field of metric "
                               f"{name[: -len(COUNT_SUFFIX)]!r}")
    lengths = {name: len(v) for name, v in out.items()}
    if len(set(lengths.values())) > 1:
        raise ResultsError(f"{where}: every metric needs one value per evaluation episode, got lengths {lengths}")
    return out


def _metrics_json(metrics: Mapping[str, Values]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, values in metrics.items():
        out[name] = list(values)
        defined = sum(v is not None for v in values)
        if defined < len(values):
            out[name + COUNT_SUFFIX] = defined
    return out


class BenchmarkResults:
    """Results of a benchmark in memory: per environment, task, algorithm and run (training seed)
    the evaluations during training (``step_count`` -> per-episode metric values) and the final
    (absolute) evaluation."""

    def __init__(self) -> None:
        self._data: dict[str, dict[str, dict[str, dict[str, _Run]]]] = {}

    def _run(self, env: str, task: str, algorithm: str, run: str) -> _Run:
        for name, value in (("env", env), ("task", task), ("algorithm", algorithm), ("run", run)):
            if not isinstance(value, str) or not value:
                raise ResultsError(f"{name} must be a non-empty string, got {value!r}")
        return self._data.setdefault(env, {}).setdefault(task, {}).setdefault(algorithm, {}).setdefault(run, _Run())

    def add(self, env: str, task: str, algorithm: str, seed: int | str, metrics: Mapping[str, Any], *,
            step_count: int | None = None) -> None:
        """Per-episode ``metrics`` of run ``seed`` (an int: key ``seed_<seed>``; a str: the key
        itself): of the evaluation at ``step_count`` training steps, or the final (absolute)
        evaluation when ``step_count`` is None. Each (run, step) is added once."""
        run = seed if isinstance(seed, str) else run_key(_nonneg_int(seed, "seed"))
        where = f"{env}/{task}/{algorithm}/{run}"
        record = self._run(env, task, algorithm, run)
        if step_count is None:
            if record.absolute is not None:
                raise ResultsError(f"{where}: {ABSOLUTE_METRICS} added twice")
            record.absolute = _clean_metrics(metrics, f"{where}/{ABSOLUTE_METRICS}")
            return
        step = _nonneg_int(step_count, f"{where}: step_count")
        if step in record.steps:
            raise ResultsError(f"{where}: the evaluation at step_count {step} was added twice")
        record.steps[step] = _clean_metrics(metrics, f"{where}/step_count={step}")

    def to_json_dict(self) -> dict[str, Any]:
        """The marl-eval structure (validated): steps ``step_<k>`` in order of ``step_count``."""
        out: dict[str, Any] = {}
        for env, tasks in self._data.items():
            for task, algorithms in tasks.items():
                for algorithm, runs in algorithms.items():
                    for run, record in runs.items():
                        steps: dict[str, Any] = {}
                        for k, count in enumerate(sorted(record.steps)):
                            steps[f"step_{k}"] = {STEP_COUNT: count, **_metrics_json(record.steps[count])}
                        if record.absolute is not None:
                            steps[ABSOLUTE_METRICS] = _metrics_json(record.absolute)
                        out.setdefault(env, {}).setdefault(task, {}).setdefault(algorithm, {})[run] = steps
        validate_results(out)
        return out

    def to_json(self) -> str:
        return json.dumps(self.to_json_dict(), indent=2, allow_nan=False) + "\n"

    def write(self, path: str | Path) -> None:
        """Write the JSON file (under a temporary name renamed to ``path`` when complete)."""
        from platoon_env.util.files import atomic_write_text

        atomic_write_text(Path(path), self.to_json())

    @classmethod
    def from_json_dict(cls, data: Any, source: str = "results") -> BenchmarkResults:
        """Results from the marl-eval structure (validated first)."""
        validate_results(data, source)
        out = cls()
        for env, tasks in data.items():
            for task, algorithms in tasks.items():
                for algorithm, runs in algorithms.items():
                    for run, steps in runs.items():
                        for key, metrics in steps.items():
                            values = {m: v for m, v in metrics.items() if m != STEP_COUNT and not _is_count(m, metrics)}
                            out.add(env, task, algorithm, run, values,
                                    step_count=None if key == ABSOLUTE_METRICS else metrics[STEP_COUNT])
        return out

    def __eq__(self, other: object) -> bool:
        return isinstance(other, BenchmarkResults) and self._data == other._data

    __hash__ = None  # type: ignore[assignment]


def _nonneg_int(value: Any, name: str) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ResultsError(f"{name} must be an integer >= 0, got {value!r}")
    return int(value)


def _is_count(key: str, metrics: Mapping[str, Any]) -> bool:
    return key.endswith(COUNT_SUFFIX) and key[: -len(COUNT_SUFFIX)] in metrics and key != STEP_COUNT


# ---------------------------------------------------------------------- validation
def _check_metric_block(block: Any, where: str, is_step: bool, problems: list[str]) -> tuple[str, ...] | None:
    """Problems of one step (or absolute_metrics) block; returns its metric names."""
    if not isinstance(block, dict):
        problems.append(f"{where} must be an object, got {block!r}")
        return None
    if is_step:
        count = block.get(STEP_COUNT)
        if isinstance(count, bool) or not isinstance(count, int) or count < 0:
            problems.append(f"{where}/{STEP_COUNT} must be an integer >= 0, got {count!r}")
    names = tuple(k for k in block if k != STEP_COUNT and not _is_count(k, block))
    if not names:
        problems.append(f"{where} holds no metric")
    lengths = set()
    for name in names:
        values = block[name]
        if not isinstance(values, list) or not values:
            problems.append(f"{where}/{name} must be a non-empty list of per-episode values, got {values!r}")
            continue
        lengths.add(len(values))
        for k, v in enumerate(values):
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
                problems.append(f"{where}/{name}[{k}] must be a finite number or null, got {v!r}")
        defined = sum(v is not None for v in values)
        count = block.get(name + COUNT_SUFFIX)
        if defined < len(values) and count != defined:
            problems.append(f"{where}/{name} holds {len(values) - defined} null(s): {name}{COUNT_SUFFIX} must be "
                            f"{defined} (its defined values), got {count!r}")
        elif defined == len(values) and count is not None and count != defined:
            problems.append(f"{where}/{name}{COUNT_SUFFIX} must be {defined}, got {count!r}")
    if len(lengths) > 1:
        problems.append(f"{where}: every metric needs one value per evaluation episode, got lengths {sorted(lengths)}")
    return names


def _check_run(steps: Any, where: str, problems: list[str]) -> tuple | None:
    """Problems of one run; returns its signature ``((step key, metric names), ...)``."""
    if not isinstance(steps, dict) or not steps:
        problems.append(f"{where} must be a non-empty object of steps, got {steps!r}")
        return None
    signature = []
    last_count = -1
    for key, block in steps.items():
        is_step = STEP_RE.fullmatch(key) is not None
        if not is_step and key != ABSOLUTE_METRICS:
            problems.append(f"{where}: key {key!r} is neither step_<k> nor {ABSOLUTE_METRICS}")
            continue
        if key == ABSOLUTE_METRICS and key != list(steps)[-1]:
            problems.append(f"{where}: {ABSOLUTE_METRICS} must be the run's last entry")
        names = _check_metric_block(block, f"{where}/{key}", is_step, problems)
        if is_step and isinstance(block, dict) and isinstance(block.get(STEP_COUNT), int):
            if block[STEP_COUNT] <= last_count:
                problems.append(f"{where}/{key}/{STEP_COUNT} must increase from step to step, got "
                                f"{block[STEP_COUNT]} after {last_count}")
            last_count = block[STEP_COUNT]
        signature.append((key, tuple(sorted(names or ()))))
    return tuple(signature)


def _same(values: dict[str, Any], what: str, where: str, problems: list[str]) -> None:
    """One problem if the entries of ``values`` (name -> signature) differ."""
    known = {k: v for k, v in values.items() if v is not None}  # broken entries are reported already
    if not known:
        return
    first = next(iter(known))
    odd = [k for k, v in known.items() if v != known[first]]
    if odd:
        problems.append(f"{where}: every entry must have the same {what}; {first!r} has {known[first]!r}, "
                        f"{odd[0]!r} has {known[odd[0]]!r}")


def _objects(value: Any, where: str, what: str, problems: list[str]) -> dict:
    if not isinstance(value, dict) or not value:
        problems.append(f"{where} must be a non-empty object of {what}, got {value!r}")
        return {}
    return value


def validate_results(data: Any, source: str = "results") -> None:
    """Raise :class:`ResultsError` listing the problems of a marl-eval structure (see the module
    docstring for the rules); nothing if it is valid."""
    problems: list[str] = []
    for env, tasks in _objects(data, source, "environments", problems).items():
        algorithm_sets, run_sets, run_signatures = {}, {}, {}
        for task, algorithms in _objects(tasks, f"{source}: {env}", "tasks", problems).items():
            algorithms = _objects(algorithms, f"{source}: {env}/{task}", "algorithms", problems)
            algorithm_sets[task] = sorted(algorithms)
            for algorithm, runs in algorithms.items():
                runs = _objects(runs, f"{source}: {env}/{task}/{algorithm}", "runs", problems)
                run_sets[f"{task}/{algorithm}"] = sorted(runs)
                for run, steps in runs.items():
                    run_signatures[f"{task}/{algorithm}/{run}"] = _check_run(
                        steps, f"{source}: {env}/{task}/{algorithm}/{run}", problems)
        _same(algorithm_sets, "algorithms", f"{source}: {env}", problems)
        _same(run_sets, "runs", f"{source}: {env}", problems)
        _same(run_signatures, "steps and metrics", f"{source}: {env}", problems)
    if problems:
        more = f" (and {len(problems) - MAX_PROBLEMS} more)" if len(problems) > MAX_PROBLEMS else ""
        raise ResultsError("; ".join(problems[:MAX_PROBLEMS]) + more)


def _reject_constant(name: str) -> Any:
    raise ResultsError(f"{name} is not valid strict JSON (undefined values are written as null)")


def read_results(path: str | Path) -> BenchmarkResults:
    """Read and validate a results file (NaN/Infinity literals are refused)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(), parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise ResultsError(f"{path}: not valid JSON ({exc})") from None
    except ResultsError as exc:
        raise ResultsError(f"{path}: {exc}") from None
    return BenchmarkResults.from_json_dict(data, str(path))


# ---------------------------------------------------------------------- to score matrices
@dataclass(frozen=True)
class ScoreMatrices:
    """One metric of one environment as :mod:`training.stats` takes it: ``scores[algorithm]`` of
    shape ``(runs, tasks)``, rows in the order of ``runs``, columns in the order of ``tasks``; each
    entry the mean of the run's defined per-episode values."""

    metric: str
    tasks: tuple[str, ...]
    runs: tuple[str, ...]
    scores: dict[str, np.ndarray]


def score_matrices(results: BenchmarkResults | Mapping[str, Any], env: str, metric: str,
                   step: str | int = ABSOLUTE_METRICS) -> ScoreMatrices:
    """The ``(runs, tasks)`` matrices of ``metric`` in environment ``env`` at ``step``:
    ``"absolute_metrics"`` (default), ``"last"`` (the last ``step_<k>``) or an index ``k``. A run
    whose values are all null on a task has no score there: ResultsError naming it."""
    data = results.to_json_dict() if isinstance(results, BenchmarkResults) else results
    if not isinstance(results, BenchmarkResults):
        validate_results(data)
    if env not in data:
        raise ResultsError(f"env {env!r} is not in the results; they hold {sorted(data)}")
    tasks = tuple(data[env])
    algorithms = tuple(data[env][tasks[0]])
    runs = tuple(data[env][tasks[0]][algorithms[0]])
    scores = {a: np.empty((len(runs), len(tasks))) for a in algorithms}
    for j, task in enumerate(tasks):
        for a in algorithms:
            for i, run in enumerate(runs):
                block = _step_block(data[env][task][a][run], step, f"{env}/{task}/{a}/{run}")
                if metric not in block or _is_count(metric, block) or metric == STEP_COUNT:
                    names = sorted(k for k in block if k != STEP_COUNT and not _is_count(k, block))
                    raise ResultsError(f"metric {metric!r} is not in the results; they hold {names}")
                values = [v for v in block[metric] if v is not None]
                if not values:
                    raise ResultsError(f"{env}/{task}/{a}/{run}/{metric}: every value is null (undefined), "
                                       "so the run has no score")
                scores[a][i, j] = float(np.mean(values))
    return ScoreMatrices(metric, tasks, runs, scores)


def _step_block(steps: Mapping[str, Any], step: str | int, where: str) -> Mapping[str, Any]:
    keys = [k for k in steps if k != ABSOLUTE_METRICS]
    if step == ABSOLUTE_METRICS:
        if ABSOLUTE_METRICS not in steps:
            raise ResultsError(f"{where} has no {ABSOLUTE_METRICS}")
        return steps[ABSOLUTE_METRICS]
    if step == "last":
        if not keys:
            raise ResultsError(f"{where} has no step_<k> entry")
        return steps[keys[-1]]
    if isinstance(step, bool) or not isinstance(step, int) or not 0 <= step < len(keys):
        raise ResultsError(f"step must be {ABSOLUTE_METRICS!r}, 'last' or an index in [0, {len(keys)}), "
                           f"got {step!r}")
    return steps[f"step_{step}"]
