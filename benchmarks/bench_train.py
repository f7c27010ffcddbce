"""Wall time of ``platoon train`` (PPO, ground truth, the random scenario): today's batched vector
env against the per-world simulator it replaced, same number of steps, in the same run.

Both run their own defaults — what a user gets from ``platoon train --algo ppo``: the v0 command
(git revision ``--v0-ref``, extracted under ~/.cache) stepped 2 env copies with ``n_steps=1024``;
today's steps 8 worlds with ``n_steps=512`` (8 192 follower steps per rollout against v0's 4 096) and
then run the same PPO update (10 epochs of minibatches of 256), so the learner's work per step is
the same; what differs is the simulator and how it is batched. Evaluation and checkpoints are off
in both (``--eval-freq 0 --checkpoint-freq 0``). Runs alternate (v0, today, v0, today...) so a
change in the machine's load hits both. Reports the median of ``--repeats`` of the process wall
time (imports and set-up included) and of SB3's ``learn`` (``train_summary.json``), and their
ratios. Target (exit status 1 if missed): process wall time ratio >= 5.

    python benchmarks/bench_train.py [--timesteps 122880] [--repeats 3]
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

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_vec import V0_REF, v0_source  # noqa: E402

TARGET_RATIO = 5.0
COMMON = ["--algo", "ppo", "--eval-freq", "0", "--checkpoint-freq", "0", "--no-progress", "--seed", "0"]


def run(cmd: list[str], out: str, env: dict, cwd: str | None) -> tuple[float, float]:
    """(process wall time, SB3 learn wall time) of one training command."""
    t0 = time.perf_counter()
    proc = subprocess.run(cmd + ["--out", out], env=env, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr.strip()[-2000:]}")
    learn = float(json.loads((Path(out) / "train_summary.json").read_text())["wall_time_s"])
    return wall, learn


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timesteps", type=int, default=122_880, help="follower steps per run (default %(default)s)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--v0-ref", default=V0_REF, help="git revision of the per-world simulator (default %(default)s)")
    args = ap.parse_args()
    src = v0_source(args.v0_ref, ("platoon_env", "baselines", "training"))
    if src is None:
        print(f"cannot extract revision {args.v0_ref} (needs git and the repository's history)")
        return 1
    steps = ["--timesteps", str(args.timesteps)]
    v0_cmd = [sys.executable, "-c", "import sys; from training.train import main; sys.exit(main(sys.argv[1:]))",
              *COMMON, *steps]
    now_cmd = [sys.executable, "-m", "platoon_cli.main", "train", *COMMON, *steps]
    v0_env = {**os.environ, "PYTHONPATH": str(src)}
    results: dict[str, list[tuple[float, float]]] = {"v0": [], "now": []}
    with tempfile.TemporaryDirectory() as tmp:
        # a first short run of each fills its numba cache (compile time is not what is compared)
        run(v0_cmd[:-1] + ["4096"], os.path.join(tmp, "warm_v0"), v0_env, str(src))
        run(now_cmd[:-1] + ["4096"], os.path.join(tmp, "warm_now"), dict(os.environ), None)
        for i in range(args.repeats):
            results["v0"].append(run(v0_cmd, os.path.join(tmp, f"v0_{i}"), v0_env, str(src)))
            results["now"].append(run(now_cmd, os.path.join(tmp, f"now_{i}"), dict(os.environ), None))
    med = {k: (statistics.median(w for w, _ in v), statistics.median(s for _, s in v)) for k, v in results.items()}
    n = args.timesteps
    print(f"platoon train --algo ppo, {n} follower steps, ground truth, random scenario "
          f"(medians of {args.repeats} alternating runs)")
    for k, label in (("v0", f"v0 ({args.v0_ref}, 2 env copies)"), ("now", "vector env (8 worlds)")):
        wall, learn = med[k]
        print(f"  {label:32s} process {wall:7.1f} s ({n / wall:6.0f} follower-steps/s)   "
              f"learn {learn:7.1f} s ({n / learn:6.0f} follower-steps/s)")
    ratio_wall = med["v0"][0] / med["now"][0]
    ratio_learn = med["v0"][1] / med["now"][1]
    ok = ratio_wall >= TARGET_RATIO
    print(f"  speed-up: process {ratio_wall:.1f}x, learn {ratio_learn:.1f}x;  "
          f"process >= {TARGET_RATIO:.0f}x: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
