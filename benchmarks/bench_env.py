"""Env stepping rate per localisation mode, with the paper's controller on the paper scenario.

Reports steps per second (median over repeats of ``--steps`` steps from a fresh reset) for each
mode and the ratio to ground truth; the SLAM target is at least half the ground-truth rate.
Run: ``python benchmarks/bench_env.py`` (or ``make bench``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import platoon_env
from baselines import PaperController


def rate(localization: str, steps: int, repeats: int) -> list[float]:
    env = platoon_env.parallel_env(scenario="paper", localization=localization)
    policy = PaperController.for_env(env)
    out = []
    for r in range(repeats + 1):
        obs, _ = env.reset(seed=r)
        policy.reset()
        t0 = time.perf_counter()
        for _ in range(steps):
            obs, *_ = env.step(policy.act(obs))
        if r:  # the first run warms up the JIT
            out.append(steps / (time.perf_counter() - t0))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--modes", nargs="+", default=["ground_truth", "odometry", "slam"])
    args = ap.parse_args()
    results = {m: statistics.median(rate(m, args.steps, args.repeats)) for m in args.modes}
    base = results.get("ground_truth")
    ok = True
    for m, r in results.items():
        line = f"env {m:13s}: {r:7.0f} steps/s ({r * 0.1:5.0f}x real time)"
        if base:
            line += f"   ratio to ground truth {r / base:.2f}"
        print(line)
    if base and "slam" in results:
        ok = results["slam"] >= 0.5 * base
        print(f"slam >= 0.5 x ground truth: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
