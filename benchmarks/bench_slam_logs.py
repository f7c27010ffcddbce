"""SLAM on the real CARMEN logs over many candidate-generator seeds (a script, not a test).

For each ``--presets`` preset, each log in ``--data`` (``NAME.log.gz`` with ``NAME.gt.tsv`` beside
it) and each ``--seeds`` seed, runs :func:`platoon_env.slam.run_log` — exactly what
``platoon slam-log LOG --out DIR --preset P --seed S`` writes — and compares the trajectory with
the reference (both from the first reference pose). Prints, per preset and log, the ratio of the
SLAM trajectory's max position error to dead reckoning's for every seed, how many seeds meet the
issue's target (ratio <= 0.10), and the median over seeds of the mean / max position error and of
the mean / max heading error.

The exit status is 0 when every seed of every ``--require`` preset (default: ``improved``) meets
the target on every log.

    python benchmarks/bench_slam_logs.py [--presets paper improved] [--seeds 0 1 ... 15]
                                         [--data ../shared/data] [--jobs 2] [--require improved]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

RATIO_LIMIT = 0.10  # SLAM max position error <= 1/10 of dead reckoning's (issue 3)
DEFAULT_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def run_one(log_path: str, preset_name: str, seed: int) -> dict:
    from platoon_env.slam import run_log

    with tempfile.TemporaryDirectory() as tmp:
        res = run_log(log_path, tmp, preset=preset_name, seed=seed, write_png=False)
    e, o = res.slam_errors, res.odometry_errors
    return {"log": Path(log_path).name.split(".")[0], "preset": preset_name, "seed": seed,
            "ratio": e.max_position_m / o.max_position_m, "mean_m": e.mean_position_m, "max_m": e.max_position_m,
            "mean_head_deg": math.degrees(e.mean_heading_rad), "max_head_deg": math.degrees(e.max_heading_rad),
            "dr_max_m": o.max_position_m, "dr_max_head_deg": math.degrees(o.max_heading_rad),
            "runtime_s": res.runtime_s}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", nargs="+", default=["paper", "improved"])
    ap.add_argument("--seeds", nargs="+", type=int, default=list(range(16)))
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="folder with NAME.log.gz + NAME.gt.tsv")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes")
    ap.add_argument("--require", nargs="*", default=["improved"],
                    help="presets whose every seed must meet the target for exit status 0")
    args = ap.parse_args(argv)
    logs = sorted(p for p in args.data.glob("*.log.gz") if p.with_name(p.name[:-7] + ".gt.tsv").is_file())
    if not logs:
        print(f"bench_slam_logs: no NAME.log.gz with NAME.gt.tsv in {args.data}", file=sys.stderr)
        return 2
    jobs = [(str(p), pr, s) for pr in args.presets for p in logs for s in args.seeds]
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            rows = list(pool.map(run_one, *zip(*jobs)))
    else:
        rows = [run_one(*j) for j in jobs]

    print(f"max position error SLAM / dead reckoning per seed (target <= {RATIO_LIMIT}); "
          f"medians over {len(args.seeds)} seeds (seeds {args.seeds[0]}..{args.seeds[-1]})")
    print(f"{'preset':9s} {'log':6s} {'pass':>6s} {'median':>7s} {'worst':>6s}  {'pos mean':>8s} {'pos max':>8s} "
          f"{'head mean':>9s} {'head max':>9s} | {'DR max':>7s} {'DR head':>7s} | {'run s':>5s} | ratios")
    ok = True
    for pr in args.presets:
        for p in logs:
            name = p.name.split(".")[0]
            rs = [r for r in rows if r["preset"] == pr and r["log"] == name]
            ratios = np.array([r["ratio"] for r in rs])
            n_pass = int((ratios <= RATIO_LIMIT).sum())
            if pr in args.require and n_pass < len(rs):
                ok = False

            def med(key: str) -> float:
                return float(np.median([r[key] for r in rs]))  # noqa: B023 (rs of this iteration)

            print(f"{pr:9s} {name:6s} {n_pass:>3d}/{len(rs):<2d} {np.median(ratios):7.3f} {ratios.max():6.3f}  "
                  f"{med('mean_m'):7.2f}m {med('max_m'):7.2f}m "
                  f"{med('mean_head_deg'):8.2f}° {med('max_head_deg'):8.2f}° | "
                  f"{rs[0]['dr_max_m']:6.1f}m {rs[0]['dr_max_head_deg']:6.1f}° | {med('runtime_s'):5.2f} | "
                  + " ".join(f"{x:.3f}" for x in ratios))
    print("every required seed meets the target" if ok else
          f"some seeds of {', '.join(args.require)} miss the target")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
