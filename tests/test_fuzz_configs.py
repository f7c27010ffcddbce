"""Configuration fuzz: random valid configurations never crash, invalid ones are refused when
they are built.

``tests/_fuzzing.py`` draws configurations from the domains the specs declare (their ends
included), builds, resets and steps an env for each, and counts the draws a check refuses. It runs
in child processes with numba's bounds checking (``tests/_boundscheck.py``), every env of a child
one after the other in the same process, so a kernel that reads or writes out of bounds fails
here (``IndexError``) instead of corrupting memory for a later env.

The draws are seeded, so a run is deterministic. ``PLATOON_FUZZ_SEQUENCES`` (valid sequences,
default 500) and ``PLATOON_FUZZ_SEED`` (default 0) run more or other draws.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

from _boundscheck import run_checked
from _fuzzing import SUMMARY_PREFIX

SEQUENCES = int(os.environ.get("PLATOON_FUZZ_SEQUENCES", "500"))
SEED = int(os.environ.get("PLATOON_FUZZ_SEED", "0"))
CHILDREN = 2  # child processes, each running its share of the sequences one after the other

CHILD_CODE = """
import sys
sys.path.insert(0, "tests")
import _fuzzing
_fuzzing.main({n}, {seed}, {max_draws})
"""


def _run_child(n: int, seed: int) -> dict:
    code = CHILD_CODE.format(n=n, seed=seed, max_draws=20 * n)
    try:
        proc = run_checked(code, timeout=1800.0)
    except subprocess.TimeoutExpired as exc:  # a hang: the last draw printed is the one
        tail = (exc.stdout or b"")[-3000:]
        raise AssertionError(f"fuzz child (seed {seed}) timed out; last output:\n{tail!r}") from None
    lines = proc.stdout.splitlines()
    summary = [ln for ln in lines if ln.startswith(SUMMARY_PREFIX)]
    assert proc.returncode == 0 and summary, (
        f"fuzz child (seed {seed}) died with exit code {proc.returncode}; its last draws:\n"
        + "\n".join(lines[-5:]) + "\n" + proc.stderr[-3000:])
    return json.loads(summary[-1][len(SUMMARY_PREFIX):])


def test_random_valid_configurations_run_and_invalid_ones_are_refused_at_construction():
    shares = [SEQUENCES // CHILDREN + (k < SEQUENCES % CHILDREN) for k in range(CHILDREN)]
    seeds = [SEED * CHILDREN + k for k in range(CHILDREN)]
    with ThreadPoolExecutor(CHILDREN) as pool:
        results = list(pool.map(_run_child, shares, seeds))
    failures = [f for r in results for f in r["failures"]]
    assert not failures, json.dumps(failures[:5], indent=1)
    valid = sum(r["valid"] for r in results)
    assert valid >= SEQUENCES
    rejected = sum(r["rejected"] for r in results)
    invalid = sum(r["invalid_refused"] for r in results)
    covered = {}
    kinds = {}
    for r in results:
        for key, n in r["covered"].items():
            covered[key] = covered.get(key, 0) + n
        for key, n in r["kinds"].items():
            kinds[key] = kinds.get(key, 0) + n
    drawn = {key.split(":")[0] for key in covered}
    print(f"\nfuzz: {valid} valid sequences ({sum(r['steps'] for r in results)} steps), {rejected} in-domain "
          f"draws refused by checks, {invalid} out-of-domain values refused; children "
          f"{[r['seconds'] for r in results]} s", file=sys.stderr)
    _assert_coverage(drawn, covered, kinds)


def _assert_coverage(drawn: set, covered: dict, kinds: dict) -> None:
    """Every declared field was drawn in an accepted configuration; both ends of most domains
    were; every localisation mode, scenario and API ran, with platoons of 1 to 8 followers."""
    from _fuzzing import NESTED

    from platoon_env.config._validate import Integer, Real, domains

    doms = {f"{cls.__name__}.{name}": d for cls in NESTED.values() for name, d in domains(cls).items()}
    assert set(doms) <= drawn, f"fields never drawn in an accepted configuration: {sorted(set(doms) - drawn)}"
    ends = {f"{k}:{end}" for k, d in doms.items() if isinstance(d, (Real, Integer)) for end in ("lo", "hi")}
    missing = sorted(ends - set(covered))
    print(f"domain ends never in an accepted configuration ({len(missing)} of {len(ends)}): {missing}",
          file=sys.stderr)
    assert len(missing) <= 0.2 * len(ends), missing
    for kind in ("ground_truth", "odometry", "slam", "paper", "corridor", "office", "random", "parallel", "aec"):
        assert kinds.get(kind, 0) > 0, kind
    assert all(kinds.get(f"followers={n}", 0) > 0 for n in (1, 2, 3, 4)), kinds
    assert any(kinds.get(f"followers={n}", 0) > 0 for n in range(5, 17)), kinds
