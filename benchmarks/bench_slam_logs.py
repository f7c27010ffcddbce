"""SLAM on the real CARMEN logs, per log and preset, over many seeds (a script, not a test).

For each ``--presets`` preset, each log in ``--data`` (``NAME.log.gz`` with ``NAME.gt.tsv`` beside
it) and each ``--seeds`` seed, runs :func:`platoon_env.slam.run_log` — exactly what
``platoon slam-log LOG --out DIR --preset P --seed S`` writes — and compares the trajectory with
the reference (both from the first reference pose). Prints one row per preset and log: how many
seeds meet the issue's targets (max position error <= 1/10 of dead reckoning's; RMS <= 0.3 m on the
indoor logs; never worse than dead reckoning), the median over seeds of the mean / RMS / max position
error and of the max heading error, the worst max, dead reckoning's max, seconds per scan and the
real-time factor (the log's duration, :func:`platoon_env.slam.carmen.log_duration_s`, over the run
time; target >= 10). ``--table`` also prints it as a Markdown table (the README's).

The exit status is 0 when every seed of every ``--require`` preset (default: ``full``) meets every
target on every log.

    python benchmarks/bench_slam_logs.py [--presets paper improved full] [--seeds 0 1 ... 7]
                                         [--data ../shared/data] [--jobs 1] [--require full] [--table]
                                         [--figure docs/slam_hardest_log.png]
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

RATIO_LIMIT = 0.10  # SLAM max position error <= 1/10 of dead reckoning's
RMS_LIMIT_M = 0.30  # RMS position error on the indoor logs
OUTDOOR = ("freiburg-campus",)  # the logs the RMS target does not apply to
SPEED_LIMIT = 10.0  # run at least 10x faster than the robot
DEFAULT_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def run_one(log_path: str, preset_name: str, seed: int) -> dict:
    from platoon_env.slam import run_log
    from platoon_env.util.geometry import relative

    with tempfile.TemporaryDirectory() as tmp:
        res = run_log(log_path, tmp, preset=preset_name, seed=seed, write_png=False)
    e, o = res.slam_errors, res.odometry_errors
    a = relative(res.trajectory[0], res.trajectory)
    b = relative(res.reference[0], res.reference)
    rms = float(np.sqrt(np.mean(np.sum((a[:, :2] - b[:, :2]) ** 2, axis=1))))
    n = res.trajectory.shape[0]
    return {"log": Path(log_path).name.split(".")[0], "preset": preset_name, "seed": seed,
            "ratio": e.max_position_m / o.max_position_m, "mean_m": e.mean_position_m, "rms_m": rms,
            "max_m": e.max_position_m, "max_head_deg": math.degrees(e.max_heading_rad),
            "dr_max_m": o.max_position_m, "runtime_s": res.runtime_s, "ms_per_scan": 1000 * res.runtime_s / n,
            "duration_s": res.log_duration_s, "realtime": res.realtime_factor, "scans": n}


def passes(r: dict) -> bool:
    ok = r["ratio"] <= RATIO_LIMIT and r["realtime"] >= SPEED_LIMIT
    if r["log"] not in OUTDOOR:
        ok = ok and r["rms_m"] <= RMS_LIMIT_M
    return ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", nargs="+", default=["paper", "improved", "full"])
    ap.add_argument("--seeds", nargs="+", type=int, default=list(range(8)))
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="folder with NAME.log.gz + NAME.gt.tsv")
    ap.add_argument("--logs", nargs="*", default=None, help="only these log names")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes")
    ap.add_argument("--require", nargs="*", default=["full"],
                    help="presets whose every seed must meet the targets for exit status 0")
    ap.add_argument("--table", action="store_true", help="also print a Markdown table")
    ap.add_argument("--figure", type=Path, default=None,
                    help="draw the map and trajectories of the log with the largest max/bar ratio (first "
                         "required preset, seed 0) to this PNG")
    args = ap.parse_args(argv)
    logs = sorted(p for p in args.data.glob("*.log.gz") if p.with_name(p.name[:-7] + ".gt.tsv").is_file())
    if args.logs:
        logs = [p for p in logs if p.name.split(".")[0] in args.logs]
    if not logs:
        print(f"bench_slam_logs: no NAME.log.gz with NAME.gt.tsv in {args.data}", file=sys.stderr)
        return 2
    jobs = [(str(p), pr, s) for pr in args.presets for p in logs for s in args.seeds]
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            rows = list(pool.map(run_one, *zip(*jobs)))
    else:
        rows = [run_one(*j) for j in jobs]

    print(f"targets: max position error <= {RATIO_LIMIT} x dead reckoning's, RMS <= {RMS_LIMIT_M} m (indoor), "
          f">= {SPEED_LIMIT:g}x real time; medians over {len(args.seeds)} seeds {args.seeds}")
    head = (f"{'preset':9s} {'log':18s} {'pass':>5s} {'mean':>6s} {'rms':>6s} {'max':>7s} {'worst':>7s} "
            f"{'bar':>6s} {'DR max':>7s} {'head':>6s} {'ms/scan':>7s} {'x real':>6s} | max/DR per seed")
    print(head)
    ok = True
    table = []
    for pr in args.presets:
        for p in logs:
            name = p.name.split(".")[0]
            rs = [r for r in rows if r["preset"] == pr and r["log"] == name]
            n_pass = sum(passes(r) for r in rs)
            worse = sum(r["ratio"] > 1.0 for r in rs)
            if pr in args.require and n_pass < len(rs):
                ok = False

            def med(key: str) -> float:
                return float(np.median([r[key] for r in rs]))  # noqa: B023 (rs of this iteration)

            worst = max(r["max_m"] for r in rs)
            print(f"{pr:9s} {name:18s} {n_pass:>2d}/{len(rs):<2d} {med('mean_m'):6.2f} {med('rms_m'):6.2f} "
                  f"{med('max_m'):7.2f} {worst:7.2f} {rs[0]['dr_max_m'] / 10:6.2f} {rs[0]['dr_max_m']:7.1f} "
                  f"{med('max_head_deg'):6.1f} {med('ms_per_scan'):7.1f} {med('realtime'):6.0f} | "
                  + " ".join(f"{r['ratio']:.3f}" for r in rs) + (f"  ({worse} worse than DR)" if worse else ""))
            table.append((pr, name, n_pass, len(rs), med("mean_m"), med("rms_m"), med("max_m"), worst,
                          rs[0]["dr_max_m"], med("max_head_deg"), med("ms_per_scan"), med("realtime"), worse))
    if args.table:
        print()
        print("| preset | log | seeds passing | mean [m] | RMS [m] | max [m] | worst max [m] | bar (DR/10) [m] | "
              "DR max [m] | heading max [°] | ms/scan | × real time | worse than DR |")
        print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
        for t in table:
            print(f"| {t[0]} | {t[1]} | {t[2]}/{t[3]} | {t[4]:.2f} | {t[5]:.2f} | {t[6]:.2f} | {t[7]:.2f} | "
                  f"{t[8] / 10:.2f} | {t[8]:.1f} | {t[9]:.1f} | {t[10]:.1f} | {t[11]:.0f} | {t[12]} |")
    if args.figure is not None:
        pr = args.require[0] if args.require else args.presets[-1]
        cand = [r for r in rows if r["preset"] == pr and r["seed"] == args.seeds[0]]
        if cand:
            hardest = max(cand, key=lambda r: r["ratio"])
            from platoon_env.slam import run_log

            path = next(p for p in logs if p.name.split(".")[0] == hardest["log"])
            with tempfile.TemporaryDirectory() as tmp:
                run_log(path, tmp, preset=pr, seed=args.seeds[0], write_png=True)
                args.figure.parent.mkdir(parents=True, exist_ok=True)
                Path(args.figure).write_bytes((Path(tmp) / "map.png").read_bytes())
            print(f"figure of {hardest['log']} ({pr}, seed {args.seeds[0]}) written to {args.figure}")
    print("every required seed meets the targets" if ok else
          f"some seeds of {', '.join(args.require)} miss a target")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
