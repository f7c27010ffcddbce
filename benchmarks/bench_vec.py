"""Throughput of the batched simulator and its vector envs, against stepping worlds one at a time.

Measured in the same run, modes and implementations interleaved per repeat (medians reported):

- ``vector``: :func:`platoon_env.vector_env` (the SB3 ``VecEnv`` ``platoon train`` uses) with
  ``--worlds`` worlds of the paper scenario x 2 followers, random actions or the baseline (the
  paper's controller through the residual mode with a zero residual);
- ``parallel_env``: the PettingZoo env stepped one world at a time with the baseline
  (``PaperController`` on the observation dicts), the way a user without the vector env would;
- ``v0``: the same loop on the per-world simulator the batched core replaced (git revision
  ``--v0-ref``, run in a subprocess from an extracted copy; skipped if git or the revision is not
  available).

Targets (exit status 1 if missed): ground truth >= 20 000 follower-steps/s and >= 10x the v0
``parallel_env``; SLAM (paper preset) >= 5 000 follower-steps/s.

    python benchmarks/bench_vec.py [--worlds 64] [--steps 300] [--repeats 5] [--modes ground_truth slam]
    python benchmarks/bench_vec.py --scaling      # the cost table of the README (n_followers x worlds)
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import platoon_env
from platoon_env.config import EnvConfig

ROOT = Path(__file__).resolve().parents[1]
TARGET_GT = 20_000.0
TARGET_SLAM = 5_000.0
TARGET_RATIO_V0 = 10.0
V0_REF = "8a1f2fc"  # the last revision with the per-world simulator (tests/golden were recorded there)

_V0_SCRIPT = """
import sys, time, json
import numpy as np
import platoon_env
from baselines import PaperController
loc, steps, repeats = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
env = platoon_env.parallel_env(scenario="paper", localization=loc)
pol = PaperController.for_env(env)
rates = []
for r in range(repeats + 1):
    obs, _ = env.reset(seed=r)
    pol.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        obs, *_ = env.step(pol.act(obs))
    if r:
        rates.append(2 * steps / (time.perf_counter() - t0))
print(json.dumps(rates))
"""


def vector_rate(loc: str, worlds: int, steps: int, policy: str, seed: int, n_followers: int = 2,
                scenario: str = "paper") -> float:
    """Follower-steps per second of the SB3 VecEnv over ``steps`` steps (after a short warm-up)."""
    cfg = EnvConfig(scenario=scenario, localization=loc, n_followers=n_followers)
    venv = platoon_env.vector_env(worlds, config=cfg, residual_scale=0.3 if policy == "baseline" else None)
    venv.seed(seed)
    venv.reset()
    n = venv.num_envs
    rng = np.random.default_rng(seed)
    zeros = np.zeros((n, 2), np.float32)
    for _ in range(6):
        venv.step(zeros)
    actions = rng.uniform(-1, 1, (steps, n, 2)).astype(np.float32) if policy == "random" else None
    t0 = time.perf_counter()
    for t in range(steps):
        venv.step(zeros if actions is None else actions[t])
    return n * steps / (time.perf_counter() - t0)


def parallel_rate(loc: str, steps: int, seed: int) -> float:
    """Follower-steps per second of the PettingZoo env, one world, the baseline on dicts."""
    from baselines import PaperController

    env = platoon_env.parallel_env(scenario="paper", localization=loc)
    pol = PaperController.for_env(env)
    obs, _ = env.reset(seed=seed)
    pol.reset()
    t0 = time.perf_counter()
    done = 0
    while done < steps and env.agents:
        obs, *_ = env.step(pol.act(obs))
        done += 1
    return 2 * done / (time.perf_counter() - t0)


def v0_source(ref: str, packages: tuple[str, ...] = ("platoon_env", "baselines")) -> Path | None:
    """An extracted copy of ``packages`` at revision ``ref`` (cached under ~/.cache so its numba
    cache persists)."""
    dest = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "platoon_env_bench" / f"v0-{ref}"
    missing = [p for p in packages if not (dest / p).is_dir()]
    if not missing:
        return dest
    try:
        dest.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", ref, *missing],
                                 check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return dest


def v0_rates(src: Path, loc: str, steps: int, repeats: int) -> list[float]:
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as fh:
        fh.write(_V0_SCRIPT)
    env = {**os.environ, "PYTHONPATH": str(src)}
    out = subprocess.run([sys.executable, fh.name, loc, str(steps), str(repeats)], env=env, cwd=str(src),
                         capture_output=True, text=True)
    os.unlink(fh.name)
    if out.returncode != 0:
        raise RuntimeError(out.stderr.strip().splitlines()[-1] if out.stderr.strip() else "v0 run failed")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main_throughput(args) -> int:
    src = None if args.no_v0 else v0_source(args.v0_ref)
    ok = True
    for loc in args.modes:
        steps = args.steps if loc != "slam" else max(args.steps // 3, 60)
        res: dict[str, list[float]] = {"vector random": [], "vector baseline": [], "parallel_env": [], "v0": []}
        vector_rate(loc, args.worlds, 12, "baseline", 0)  # JIT warm-up
        for r in range(args.repeats):
            res["vector random"].append(vector_rate(loc, args.worlds, steps, "random", r))
            res["vector baseline"].append(vector_rate(loc, args.worlds, steps, "baseline", r))
            res["parallel_env"].append(parallel_rate(loc, 4 * steps, r))
            if src is not None:
                try:
                    res["v0"] += v0_rates(src, loc, 4 * steps, 1)
                except RuntimeError as exc:
                    print(f"  v0 reference unavailable: {exc}")
                    src = None
        med = {k: statistics.median(v) for k, v in res.items() if v}
        print(f"{loc}, paper scenario, {args.worlds} worlds x 2 followers ({args.repeats} repeats, medians):")
        for k, v in med.items():
            print(f"  {k:16s} {v:9.0f} follower-steps/s")
        target = TARGET_GT if loc == "ground_truth" else TARGET_SLAM if loc == "slam" else 0.0
        worst = min(med["vector random"], med["vector baseline"])
        line = f"  vector >= {target:.0f}: {'PASS' if worst >= target else 'FAIL'}"
        ok &= worst >= target
        if "v0" in med:
            ratio = worst / med["v0"]
            line += f";  vector / v0 parallel_env = {ratio:.1f}x"
            if loc == "ground_truth":
                line += f" (>= {TARGET_RATIO_V0:.0f}x: {'PASS' if ratio >= TARGET_RATIO_V0 else 'FAIL'})"
                ok &= ratio >= TARGET_RATIO_V0
        line += f";  vector / parallel_env = {worst / med['parallel_env']:.1f}x"
        print(line)
    return 0 if ok else 1


def main_scaling(args) -> int:
    """Cost per follower-step [us] for n_followers x worlds, and memory per world."""
    worlds = (1, 16, 64, 256)
    followers = (1, 2, 4, 8)
    for loc in args.modes:
        print(f"{loc}: cost per follower-step [us], paper scenario, random actions (median of {args.repeats})")
        print("  n_followers \\ worlds " + "".join(f"{w:>9d}" for w in worlds))
        vector_rate(loc, 4, 6, "random", 0, 2)
        for nf in followers:
            row = []
            for w in worlds:
                steps = max(30, min(args.steps, int(40000 / (w * nf))))
                if loc == "slam":
                    steps = max(9, steps // 4)
                rates = [vector_rate(loc, w, steps, "random", r, nf) for r in range(args.repeats)]
                row.append(1e6 / statistics.median(rates))
            print(f"  {nf:>11d}          " + "".join(f"{c:9.1f}" for c in row))
        from platoon_env.core import BatchSim

        core = BatchSim(EnvConfig(scenario="paper", localization=loc), 4)
        core.reset(seeds=[0, 1, 2, 3])
        for _ in range(60):
            core.step(np.zeros((4, 2, 2)))
        print(f"  memory per world ({loc}, 2 followers, after 6 s): {core.memory_bytes() / 4 / 2**20:.1f} MiB")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=64)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--modes", nargs="+", default=["ground_truth", "slam"],
                    choices=["ground_truth", "odometry", "slam"])
    ap.add_argument("--v0-ref", default=V0_REF, help="git revision of the per-world simulator (default %(default)s)")
    ap.add_argument("--no-v0", action="store_true", help="skip the v0 reference")
    ap.add_argument("--scaling", action="store_true", help="print the cost table instead")
    args = ap.parse_args()
    return main_scaling(args) if args.scaling else main_throughput(args)


if __name__ == "__main__":
    sys.exit(main())
