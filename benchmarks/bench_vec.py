"""Throughput of the batched simulator and its vector envs, against stepping worlds one at a time.

Measured in the same run, modes and implementations interleaved per repeat (medians reported):

- ``vector``: :func:`platoon_env.vector_env` (the SB3 ``VecEnv`` ``platoon train`` uses) with
  ``--worlds`` worlds of the paper scenario x 2 followers, random actions or the baseline (the
  paper's controller through the residual mode with a zero residual);
- ``parallel_env``: the PettingZoo env stepped one world at a time with the baseline
  (``PaperController`` on the observation dicts), the way a user without the vector env would;
- ``vector user task``: the vector env with random actions and a task of the user's own
  (``examples/custom_reward.py``: a numpy reward term, an observation entry and a termination
  evaluated in Python on every step) against the default (compiled) task;
- ``v0``: the same loop on the per-world simulator the batched core replaced (git revision
  ``--v0-ref``, run in a subprocess from an extracted copy; skipped if git or the revision is not
  available).

Targets (exit status 1 if missed): ground truth >= 20 000 follower-steps/s and >= 10x the v0
``parallel_env``; SLAM (paper preset) >= 5 000 follower-steps/s; the user task >= 0.8 x the
default task.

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
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # examples/ (the user task)
TARGET_GT = 20_000.0
TARGET_SLAM = 5_000.0
TARGET_RATIO_V0 = 10.0
TARGET_TASK_RATIO = 0.8
USER_TASK = "examples.custom_reward:task"  # numpy reward and observation terms and a termination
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
                scenario: str = "paper", task: str | None = None) -> float:
    """Follower-steps per second of the SB3 VecEnv over ``steps`` steps (after a short warm-up);
    ``task``: an import path of a :class:`platoon_env.task.Task` (None: the default task)."""
    cfg = EnvConfig(scenario=scenario, localization=loc, n_followers=n_followers, task=task)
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
        res: dict[str, list[float]] = {"vector random": [], "vector baseline": [], "vector user task": [],
                                       "parallel_env": [], "v0": []}
        vector_rate(loc, args.worlds, 12, "baseline", 0)  # JIT warm-up
        vector_rate(loc, args.worlds, 12, "random", 0, task=USER_TASK)
        for r in range(args.repeats):
            res["vector random"].append(vector_rate(loc, args.worlds, steps, "random", r))
            res["vector user task"].append(vector_rate(loc, args.worlds, steps, "random", r, task=USER_TASK))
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
        task_ratio = statistics.median(a / b for a, b in zip(res["vector user task"], res["vector random"]))
        task_ok = task_ratio >= TARGET_TASK_RATIO
        print(f"  user task ({USER_TASK}) / default task, random actions: {task_ratio:.2f} "
              f"(median of per-repeat ratios; >= {TARGET_TASK_RATIO}: {'PASS' if task_ok else 'FAIL'})")
        ok &= task_ok
    return 0 if ok else 1


SCALE_WORLDS = (1, 4, 16, 64, 256, 1024)
SCALE_FOLLOWERS = (1, 2, 4, 8, 16)
SCALE_FIELDS = ("mode", "n_followers", "worlds", "us_per_follower_step", "follower_steps_per_s", "mib_per_world",
                "steps", "note")


def scaling_cell(loc: str, worlds: int, nf: int, steps: int, repeats: int) -> dict:
    """One cell of the scaling table: median cost per follower-step over ``repeats`` runs of
    ``steps`` random-action steps on one vector env, and the batch's memory per world."""
    cfg = EnvConfig(scenario="paper", localization=loc, n_followers=nf)
    venv = platoon_env.vector_env(worlds, config=cfg)
    venv.seed(0)
    venv.reset()
    n = venv.num_envs
    rng = np.random.default_rng(0)
    for _ in range(6):
        venv.step(np.zeros((n, 2), np.float32))
    rates = []
    for _ in range(repeats):
        actions = rng.uniform(-1, 1, (steps, n, 2)).astype(np.float32)
        t0 = time.perf_counter()
        for t in range(steps):
            venv.step(actions[t])
        rates.append(n * steps / (time.perf_counter() - t0))
    rate = statistics.median(rates)
    mib = venv.batch.core.memory_bytes() / worlds / 2**20
    venv.close()
    return {"mode": loc, "n_followers": nf, "worlds": worlds, "us_per_follower_step": 1e6 / rate,
            "follower_steps_per_s": rate, "mib_per_world": mib, "steps": steps, "note": ""}


def scaling_steps(loc: str, worlds: int, nf: int, budget: int) -> int:
    """Steps per run: about ``budget`` follower-steps (SLAM: a quarter), at least two scan periods."""
    fs = budget // 4 if loc == "slam" else budget
    return int(min(300, max(8, fs // (worlds * nf))))


def main_scaling(args) -> int:
    """Cost per follower-step [us] and memory per world for worlds x n_followers, every mode asked
    for; writes ``scaling.csv``, ``scaling.md`` and ``scaling.png`` into ``--out``. A cell whose
    batch would hold more than ``--max-gib`` (from the memory per world measured at 4 worlds) is
    skipped and marked so."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for loc in args.modes:
        scaling_cell(loc, 4, 2, 8, 1)  # JIT warm-up
        for nf in args.scale_followers:
            per_world = scaling_cell(loc, 4, nf, 8, 1)["mib_per_world"]
            for w in args.scale_worlds:
                if per_world * w > args.max_gib * 1024:
                    rows.append({"mode": loc, "n_followers": nf, "worlds": w, "us_per_follower_step": "",
                                 "follower_steps_per_s": "", "mib_per_world": per_world, "steps": 0,
                                 "note": f"skipped: ~{per_world * w / 1024:.0f} GiB > --max-gib {args.max_gib:g}"})
                    continue
                rows.append(scaling_cell(loc, w, nf, scaling_steps(loc, w, nf, args.budget), args.repeats))
                r = rows[-1]
                print(f"  {loc:12s} {nf:3d} followers x {w:5d} worlds: {r['us_per_follower_step']:8.1f} us "
                      f"per follower-step, {r['mib_per_world']:7.2f} MiB per world", flush=True)
    write_scaling(rows, out, args.repeats)
    return 0


def write_scaling(rows: list[dict], out: Path, repeats: int) -> None:
    """The table as CSV and Markdown (one table per mode: n_followers x worlds) and a plot."""
    import csv

    with open(out / "scaling.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=SCALE_FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in r.items()})
    modes = list(dict.fromkeys(r["mode"] for r in rows))
    lines = []
    for loc in modes:
        sub = [r for r in rows if r["mode"] == loc]
        worlds = sorted({r["worlds"] for r in sub})
        nfs = sorted({r["n_followers"] for r in sub})
        cell = {(r["n_followers"], r["worlds"]): r for r in sub}
        lines += [f"**{loc}**: us per follower-step (median of {repeats}), random actions, paper scenario", "",
                  "| followers \\ worlds | " + " | ".join(str(x) for x in worlds) + " | MiB per world |",
                  "|---:|" + "---:|" * (len(worlds) + 1)]
        for nf in nfs:
            vals = [cell[(nf, x)]["us_per_follower_step"] for x in worlds]
            mib = statistics.median(cell[(nf, x)]["mib_per_world"] for x in worlds)
            lines.append(f"| {nf} | " + " | ".join(f"{v:.1f}" if v != "" else "-" for v in vals) + f" | {mib:.1f} |")
        lines.append("")
    skipped = [r for r in rows if r["note"]]
    if skipped:
        lines.append("-: not run, the batch would need more memory than the run allowed (scaling.csv says how much)")
    (out / "scaling.md").write_text("\n".join(lines) + "\n")
    plot_scaling(rows, out / "scaling.png")


def plot_scaling(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    modes = list(dict.fromkeys(r["mode"] for r in rows))
    fig, axes = plt.subplots(1, len(modes), figsize=(5.2 * len(modes), 3.8), squeeze=False)
    for ax, loc in zip(axes[0], modes):
        sub = [r for r in rows if r["mode"] == loc and r["us_per_follower_step"] != ""]
        for nf in sorted({r["n_followers"] for r in sub}):
            pts = sorted((r["worlds"], r["us_per_follower_step"]) for r in sub if r["n_followers"] == nf)
            ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", label=f"{nf} followers")
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xlabel("worlds")
        ax.set_ylabel("us per follower-step")
        ax.set_title(loc)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=64)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--modes", nargs="+", default=["ground_truth", "slam"],
                    choices=["ground_truth", "odometry", "slam"])
    ap.add_argument("--v0-ref", default=V0_REF, help="git revision of the per-world simulator (default %(default)s)")
    ap.add_argument("--no-v0", action="store_true", help="skip the v0 reference")
    ap.add_argument("--scaling", action="store_true", help="the cost table (worlds x followers) instead")
    ap.add_argument("--scale-worlds", type=int, nargs="+", default=list(SCALE_WORLDS))
    ap.add_argument("--scale-followers", type=int, nargs="+", default=list(SCALE_FOLLOWERS))
    ap.add_argument("--budget", type=int, default=40_000, help="follower-steps per scaling run (SLAM: a quarter)")
    ap.add_argument("--max-gib", type=float, default=6.0, help="skip scaling cells whose batch needs more memory")
    ap.add_argument("--out", default=str(ROOT / "docs" / "assets"), help="folder of the scaling table and plot")
    args = ap.parse_args()
    return main_scaling(args) if args.scaling else main_throughput(args)


if __name__ == "__main__":
    sys.exit(main())
