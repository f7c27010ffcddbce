"""Cold JIT compile time: what a first run on a fresh install spends compiling, and on which kernels.

Each case runs in a fresh child process with ``NUMBA_CACHE_DIR`` pointed at a new empty folder, so
every kernel it calls compiles (the source tree's ``__pycache__`` is not read):

- ``import``: ``import platoon_env, baselines`` (the controllers import
  :mod:`platoon_env.control.smoothing`, whose FITPACK fit is a C function compiled at import);
- ``ground_truth``: one ground-truth world of the paper scenario (``parallel_env``) stepped with the
  paper's controller over two scans (every kernel of a ground-truth step: serial builds);
- ``slam``: one SLAM follower's update (:func:`platoon_env.core.precompile.compile_slam_kernel`,
  what ``platoon demo`` runs in its second process);
- ``vector``: the SB3 vector env, 64 worlds x 2 followers, ground truth (the parallel builds too);
- ``demo``: ``platoon demo --no-figures`` end to end (SLAM compiled in a second process meanwhile),
  then once more on the filled cache: the difference is its compile time.

Reports CPU time (the child and its own children) and wall time per case, and, from numba's compile
events, the kernels that cost most: ``self`` is a function's own compile time (typing, lowering and
LLVM of its module, callees' compiles excluded), ``total`` includes the callees it compiled (the
demo's second process is not in its table: the ``slam`` case lists those kernels). Times are noisy
on a shared machine: ``--repeats`` runs each case that many times, alternating, and reports
medians; the wall time cannot be lower than the CPU time divided by the cores, printed as the
floor (other jobs on the machine raise the wall time, not the CPU time). Target (exit status 1 if
missed): the demo's cold compile wall time <= 15 s.

    python benchmarks/bench_compile.py [--cases ground_truth slam demo] [--repeats 3] [--top 15]
    python benchmarks/bench_compile.py --json results.json
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASES = ("import", "ground_truth", "slam", "vector", "demo")
DEFAULT_CASES = ("ground_truth", "slam", "demo")
TARGET_DEMO_S = 15.0


# ------------------------------------------------------------------ in the child
def _profile_compiles():
    """Install a listener on numba's compile events; returns the per-function table it fills:
    ``{name: [signatures compiled, total s, self s]}``."""
    from numba.core import event

    rows: dict[str, list] = defaultdict(lambda: [0, 0.0, 0.0])
    stack: list[list] = []

    class Profile(event.Listener):
        def on_start(self, ev):
            stack.append([ev.data["dispatcher"], time.perf_counter(), 0.0])

        def on_end(self, ev):
            disp, t0, inner = stack.pop()
            dt = time.perf_counter() - t0
            if stack:
                stack[-1][2] += dt
            fn = disp.py_func
            row = rows[f"{fn.__module__}.{fn.__qualname__}"]
            row[0] += 1
            row[1] += dt
            row[2] += dt - inner

    event.register("numba:compile", Profile())
    return rows


def _step_ground_truth() -> None:
    import platoon_env
    from baselines import PaperController

    env = platoon_env.parallel_env(scenario="paper", localization="ground_truth")
    policy = PaperController.for_env(env)
    obs, _ = env.reset(seed=0)
    for _ in range(2 * env.config.steps_per_scan + 1):
        obs, *_ = env.step(policy.act(obs))


def _compile_slam() -> None:
    """What ``platoon demo``'s second process runs: the precompile module loaded on its own (so
    that the simulator and the smoothing fit are not imported) reading the pickled config the
    parent sends on stdin (:func:`slam_config_bytes`; unpickling does not import the scenarios)."""
    import importlib.util

    import platoon_env

    path = Path(platoon_env.__file__).parent / "core" / "precompile.py"
    spec = importlib.util.spec_from_file_location("_precompile", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module._child()


def slam_config_bytes() -> bytes:
    """The SLAM case's config, pickled as :func:`platoon_env.core.precompile.start_slam_compile`
    sends it."""
    import pickle

    from platoon_env.config import EnvConfig

    return pickle.dumps(EnvConfig(scenario="paper", localization="slam"))


def _step_vector() -> None:
    import numpy as np

    import platoon_env
    from platoon_env.config import EnvConfig

    venv = platoon_env.vector_env(64, config=EnvConfig(scenario="paper", localization="ground_truth"),
                                  residual_scale=0.3)
    venv.seed(0)
    venv.reset()
    for _ in range(12):
        venv.step(np.zeros((venv.num_envs, 2), np.float32))


def _run_demo(out: str) -> None:
    from platoon_cli.demo import run_demo

    run_demo("slam", 0, out, progress=False, figures=False, overwrite=True)


def child(case: str, out: str) -> None:  # pragma: no cover (runs in the child process)
    t0 = time.perf_counter()
    rows = _profile_compiles()
    import platoon_env  # noqa: F401

    import_s = time.perf_counter() - t0
    if case == "import":
        import baselines  # noqa: F401
    elif case == "ground_truth":
        _step_ground_truth()
    elif case == "slam":
        _compile_slam()
    elif case == "vector":
        _step_vector()
    elif case == "demo":
        _run_demo(out)
    print(json.dumps({"import_s": import_s, "wall_s": time.perf_counter() - t0, "kernels": dict(rows)}))


# ------------------------------------------------------------------ in the parent
def run_case(case: str, cache_dir: str, out: str) -> dict:
    """One child: its JSON line plus the CPU time (child and grandchildren) and wall time seen here."""
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    stdin = slam_config_bytes() if case == "slam" else b""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, __file__, "--child", case, "--out", out], env=env, cwd=str(ROOT),
                          input=stdin, capture_output=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"case {case} failed:\n{proc.stderr.decode(errors='replace').strip()[-3000:]}")
    res = json.loads(proc.stdout.decode().strip().splitlines()[-1])
    res["process_wall_s"] = wall
    res["cpu_s"] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return res


def measure(cases, repeats: int) -> dict[str, list[dict]]:
    results: dict[str, list[dict]] = {c: [] for c in cases}
    for _ in range(repeats):
        for case in cases:  # alternate the cases within a repeat
            with tempfile.TemporaryDirectory() as tmp:
                cache = os.path.join(tmp, "numba_cache")
                res = run_case(case, cache, os.path.join(tmp, "out"))
                if case == "demo":
                    res["warm"] = run_case(case, cache, os.path.join(tmp, "out"))
            results[case].append(res)
    return results


def summarise(results: dict[str, list[dict]], top: int) -> dict:
    summary = {}
    for case, runs in results.items():
        med = {k: statistics.median(r[k] for r in runs) for k in ("cpu_s", "process_wall_s", "import_s")}
        if case == "demo":
            med["warm_cpu_s"] = statistics.median(r["warm"]["cpu_s"] for r in runs)
            med["warm_wall_s"] = statistics.median(r["warm"]["process_wall_s"] for r in runs)
            med["compile_cpu_s"] = statistics.median(r["cpu_s"] - r["warm"]["cpu_s"] for r in runs)
            med["compile_wall_s"] = statistics.median(r["process_wall_s"] - r["warm"]["process_wall_s"] for r in runs)
        kernels: dict[str, list[float]] = defaultdict(list)
        for r in runs:
            for name, (n, total, own) in r["kernels"].items():
                kernels[name].append((n, total, own))
        table = sorted(((name, v[0][0], statistics.median(x[1] for x in v), statistics.median(x[2] for x in v))
                        for name, v in kernels.items()), key=lambda row: -row[3])
        med["compiled_s"] = sum(row[3] for row in table)
        med["n_compiles"] = sum(row[1] for row in table)
        med["top"] = table[:top]
        summary[case] = med
    return summary


def report(summary: dict, repeats: int) -> bool:
    print(f"cold compile, empty numba cache, fresh process per case (median of {repeats}); "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    print(f"  {'case':14s} {'CPU [s]':>8s} {'wall [s]':>9s} {'import [s]':>11s} {'in numba compile [s]':>21s}"
          f" {'compiles':>9s}")
    for case, m in summary.items():
        print(f"  {case:14s} {m['cpu_s']:8.1f} {m['process_wall_s']:9.1f} {m['import_s']:11.1f}"
              f" {m['compiled_s']:21.1f} {m['n_compiles']:9d}")
    ok = True
    if "demo" in summary:
        m = summary["demo"]
        ok = m["compile_wall_s"] <= TARGET_DEMO_S
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
        print(f"  demo: cached run {m['warm_cpu_s']:.1f} s CPU / {m['warm_wall_s']:.1f} s wall -> compile "
              f"{m['compile_cpu_s']:.1f} s CPU / {m['compile_wall_s']:.1f} s wall, floor on {cores} cores "
              f"{m['compile_cpu_s'] / cores:.1f} s (<= {TARGET_DEMO_S:.0f} s wall: {'PASS' if ok else 'FAIL'})")
    for case, m in summary.items():
        if not m["top"]:
            continue
        print(f"\n  {case}: kernels by own compile time [s] (self / total, signatures)")
        for name, n, total, own in m["top"]:
            print(f"    {own:6.2f} {total:6.2f} {n:3d}  {name.removeprefix('platoon_env.')}")
    return ok


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=list(DEFAULT_CASES), choices=CASES,
                    help="default: %(default)s")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--top", type=int, default=15, help="kernels listed per case (default %(default)s)")
    ap.add_argument("--json", help="also write the medians and per-kernel tables to this file")
    ap.add_argument("--child", choices=CASES, help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child, args.out)
        return 0
    summary = summarise(measure(args.cases, args.repeats), args.top)
    ok = report(summary, args.repeats)
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
