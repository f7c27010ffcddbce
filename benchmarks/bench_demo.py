"""The paper's 722 s experiment with SLAM (what ``make demo`` runs): simulation time and JIT compile time.

Runs ``platoon demo --no-figures --quiet`` in fresh processes: first with an empty numba cache
(``NUMBA_CACHE_DIR`` pointed at a new temporary folder: every kernel compiles), then ``--repeats``
times with that cache filled. Reports the simulation's wall time (``summary.json``'s
``wall_time_s``: the env loop, JIT excluded once cached), the real-time factor and the first run's
extra time, which is the compile time. Targets (exit status 1 if missed): simulation <= 3.6 s
(>= 200x real time), compile <= 30 s.

    python benchmarks/bench_demo.py [--repeats 3] [--localization slam]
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

TARGET_SIM_S = 3.6
TARGET_COMPILE_S = 30.0


def run(cache_dir: str, out: str, localization: str) -> tuple[float, float]:
    """(process wall time, simulation wall time) of one demo run."""
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "platoon_cli.main", "demo", "--no-figures", "--quiet", "--out", out,
                    "--localization", localization], env=env, check=True, capture_output=True)
    wall = time.perf_counter() - t0
    summary = json.loads((Path(out) / "summary.json").read_text())
    return wall, float(summary["wall_time_s"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--localization", default="slam", choices=["slam", "odometry", "ground_truth"])
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        cache = os.path.join(tmp, "numba_cache")
        cold_wall, cold_sim = run(cache, os.path.join(tmp, "cold"), args.localization)
        warm = [run(cache, os.path.join(tmp, f"warm{i}"), args.localization) for i in range(args.repeats)]
    warm_wall = statistics.median(w for w, _ in warm)
    sim = statistics.median(s for _, s in warm)
    compile_s = cold_wall - warm_wall
    print(f"platoon demo --localization {args.localization}: 722 s simulated in {sim:.2f} s "
          f"({722.0 / sim:.0f}x real time; median of {args.repeats} runs with the numba cache filled)")
    print(f"  process wall time: first run (empty cache) {cold_wall:.1f} s, cached {warm_wall:.1f} s "
          f"-> compile time ~{compile_s:.1f} s (the first run's simulation took {cold_sim:.2f} s)")
    ok_sim, ok_compile = sim <= TARGET_SIM_S, compile_s <= TARGET_COMPILE_S
    print(f"  simulation <= {TARGET_SIM_S} s: {'PASS' if ok_sim else 'FAIL'};  "
          f"compile <= {TARGET_COMPILE_S:.0f} s: {'PASS' if ok_compile else 'FAIL'}")
    return 0 if ok_sim and ok_compile else 1


if __name__ == "__main__":
    sys.exit(main())
