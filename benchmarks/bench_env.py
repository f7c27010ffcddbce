"""Env stepping rate per localisation mode, with the paper's controller on the paper scenario.

Every repeat runs each mode once, in turn, for ``--steps`` steps from a fresh reset (same seed for
all modes within a repeat), so the modes share the machine's state of the moment; the first
repeat warms up the JIT and is discarded. Reports the median steps per second of each mode and
the median over repeats of the per-repeat ratio to ground truth (the ratio is what the SLAM
target is about: at least half the ground-truth rate).

Run: ``python benchmarks/bench_env.py [--steps 1500] [--repeats 9]`` (or ``make bench``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import platoon_env
from baselines import PaperController


def run(env, policy, seed: int, steps: int) -> float:
    """Steps per second over ``steps`` steps from ``reset(seed)`` (fewer if every follower left the
    episode: odometry followers drift into walls)."""
    obs, _ = env.reset(seed=seed)
    policy.reset()
    done = 0
    t0 = time.perf_counter()
    while done < steps and env.agents:
        obs, *_ = env.step(policy.act(obs))
        done += 1
    return done / (time.perf_counter() - t0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--modes", nargs="+", default=["ground_truth", "odometry", "slam"],
                    choices=["ground_truth", "odometry", "slam"])
    args = ap.parse_args()
    modes = list(dict.fromkeys(["ground_truth", *args.modes]))
    envs = {m: platoon_env.parallel_env(scenario="paper", localization=m) for m in modes}
    policies = {m: PaperController.for_env(e) for m, e in envs.items()}
    rates: dict[str, list[float]] = {m: [] for m in modes}
    for r in range(args.repeats + 1):
        this = {m: run(envs[m], policies[m], r, args.steps) for m in modes}
        if r:  # repeat 0 warms up the JIT
            for m in modes:
                rates[m].append(this[m])
    ok = True
    for m in modes:
        med = statistics.median(rates[m])
        ratios = [a / b for a, b in zip(rates[m], rates["ground_truth"])]
        ratio = statistics.median(ratios)
        print(f"env {m:13s}: {med:7.0f} steps/s ({med * 0.1:5.0f}x real time)   "
              f"ratio to ground truth {ratio:.2f} (per repeat {min(ratios):.2f}-{max(ratios):.2f})")
        if m == "slam":
            ok = ratio >= 0.5
            print(f"slam >= 0.5 x ground truth: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
