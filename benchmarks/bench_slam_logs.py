"""SLAM on the real CARMEN logs, per log and preset, over many seeds, beside a Karto scan matcher
(a script, not a test).

For each ``--presets`` preset, each log in ``--data`` (``NAME.log.gz`` with ``NAME.gt.tsv`` beside
it) and each ``--seeds`` seed, runs :func:`platoon_env.slam.run_log` — exactly what
``platoon slam-log LOG --out DIR --preset P --seed S`` writes — and compares the trajectory with
the reference. Prints one row per preset and log: how many seeds meet the targets (max position
error <= 1/10 of dead reckoning's; RMS <= 0.3 m on the indoor logs; >= 10x real time), the median
over seeds of the mean / RMS / max position error (both trajectories from their first pose), the
worst max, dead reckoning's max, the max heading error, the ATE (RMSE after an SE(2) Umeyama
alignment without scale) and the RPE over one scan (translation, rotation) as the ``evo`` package
defines them, the position NEES of the estimator's reported uncertainty (mean of ``|e|² / σ²``,
2 when consistent), seconds per scan and the real-time factor (the log's duration from the
reader's clock over the run time). ``--table`` also prints them as Markdown tables.

Checks on every run: ``trajectory.tsv`` has one row per FLASER line of the log (counted in the file
itself, not by the reader) with the indexes 0..n-1, and — when ``evo`` is installed (the ``bench``
extra) — evo's own APE/RPE on the written ``trajectory.tum`` against the reference agree with the
library's to 1e-5 (the file holds micrometres) (``evo`` column: ok / off / "-" when not installed;
evo's ATE is not compared when its 3-D alignment mirrors the plane, which no SE(2) alignment does).

**Karto anchor** (``--karto``, on by default when ``karto_scanmatcher`` is installed): OpenKarto's
correlative scan matcher (the ``karto-scanmatcher`` package) as a sequential front end, the way
OpenKarto's mapper runs it without loop closure: each scan is predicted from the previous estimate
and the odometry increment and matched (penalised, refined) against the running buffer of the
last 70 scans within 20 m; the package's default matcher parameters (0.3 m search square, 1 cm
grid, ±20° coarse search) except ``--karto-search`` and the range threshold (the log's no-return
threshold, at most 40 m). It is deterministic: one run per log.

The exit status is 0 when every seed of every ``--require`` preset (default: ``full``) meets every
target on every log.

    python benchmarks/bench_slam_logs.py [--presets paper improved full] [--seeds 0 1 ... 7]
                                         [--data ../shared/data] [--jobs 1] [--require full] [--table]
                                         [--no-karto] [--karto-search 0.3] [--figure docs/slam_hardest_log.png]
"""

from __future__ import annotations

import argparse
import gzip
import math
import os
import sys
import tempfile
import time
from collections import deque
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

RATIO_LIMIT = 0.10  # SLAM max position error <= 1/10 of dead reckoning's
RMS_LIMIT_M = 0.30  # RMS position error on the indoor logs
OUTDOOR = ("freiburg-campus",)  # the logs the RMS target does not apply to
SPEED_LIMIT = 10.0  # run at least 10x faster than the robot
DEFAULT_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
KARTO_BUFFER_SCANS = 70  # OpenKarto's ScanBufferSize
KARTO_BUFFER_M = 20.0  # OpenKarto's ScanBufferMaximumScanDistance


def flaser_lines(log_path: str) -> int:
    """FLASER records of a log, counted in the file itself."""
    opener = gzip.open if log_path.endswith(".gz") else open
    with opener(log_path, "rt", encoding="ascii", errors="replace") as fh:
        return sum(1 for line in fh if line.startswith("FLASER"))


def evo_errors(tum_path: Path, reference: np.ndarray) -> dict | None:
    """evo's ATE (APE translation RMSE after ``align(correct_scale=False)``) and RPE (delta 1 frame:
    translation RMSE [m], rotation angle RMSE [rad]) of a TUM file against ``reference``; None
    without evo. The ATE is left out when evo's 3-D alignment turns the plane over (it does for a
    diverged trajectory whose mirror image fits the reference better)."""
    try:
        from evo.core import metrics
        from evo.core.trajectory import PoseTrajectory3D
        from evo.tools.file_interface import read_tum_trajectory_file
    except ImportError:
        return None
    est = read_tum_trajectory_file(str(tum_path))
    th = reference[:, 2]
    quat = np.column_stack([np.cos(th / 2), np.zeros((len(th), 2)), np.sin(th / 2)])
    ref = PoseTrajectory3D(np.column_stack([reference[:, :2], np.zeros(len(th))]), quat, est.timestamps)
    out = {}
    for key, rel in (("rpe_translation_rmse_m", metrics.PoseRelation.translation_part),
                     ("rpe_rotation_rmse_rad", metrics.PoseRelation.rotation_angle_rad)):
        rpe = metrics.RPE(rel, delta=1, delta_unit=metrics.Unit.frames)
        rpe.process_data((ref, est))
        out[key] = rpe.get_statistic(metrics.StatisticsType.rmse)
    rotation, _, _ = est.align(ref, correct_scale=False)
    if rotation[2, 2] > 0.0:  # a 3-D alignment may mirror the plane (turn it over): no SE(2) motion does
        ape = metrics.APE(metrics.PoseRelation.translation_part)
        ape.process_data((ref, est))
        out["ate_rmse_m"] = ape.get_statistic(metrics.StatisticsType.rmse)
    return out


def run_one(log_path: str, preset_name: str, seed: int) -> dict:
    from platoon_env.slam import run_log

    with tempfile.TemporaryDirectory() as tmp:
        res = run_log(log_path, tmp, preset=preset_name, seed=seed, write_png=False)
        index = np.loadtxt(Path(tmp) / "trajectory.tsv", skiprows=1, ndmin=2)[:, 0]
        evo = evo_errors(Path(tmp) / "trajectory.tum", res.reference)
    e, o = res.slam_errors, res.odometry_errors
    n = res.trajectory.shape[0]
    n_lines = flaser_lines(log_path)
    evo_ok = None if evo is None else all(math.isclose(evo[k], getattr(e, k), rel_tol=1e-5, abs_tol=1e-5)
                                          for k in evo)
    return {"log": Path(log_path).name.split(".")[0], "preset": preset_name, "seed": seed, **_error_fields(e, o),
            "nees": res.nees[0], "runtime_s": res.runtime_s, "ms_per_scan": 1000 * res.runtime_s / n,
            "duration_s": res.log_duration_s, "realtime": res.realtime_factor, "scans": n, "flaser_lines": n_lines,
            "rows_ok": bool(index.shape[0] == n_lines and np.array_equal(index, np.arange(n_lines))), "evo_ok": evo_ok}


def _error_fields(e, o) -> dict:
    return {"ratio": e.max_position_m / o.max_position_m, "mean_m": e.mean_position_m, "rms_m": e.rms_position_m,
            "max_m": e.max_position_m, "max_head_deg": math.degrees(e.max_heading_rad), "ate_m": e.ate_rmse_m,
            "rpe_m": e.rpe_translation_rmse_m, "rpe_deg": math.degrees(e.rpe_rotation_rmse_rad),
            "dr_max_m": o.max_position_m}


def karto_available() -> bool:
    try:
        import karto_scanmatcher  # noqa: F401
    except ImportError:
        return False
    return True


def run_karto(log_path: str, search_m: float) -> dict:
    """The Karto anchor (module docstring) over one log."""
    import karto_scanmatcher as karto

    from platoon_env.slam.carmen import read_carmen_log, read_reference_poses
    from platoon_env.slam.logrun import compare_trajectories, reference_path_for
    from platoon_env.util.geometry import compose, relative

    log = read_carmen_log(log_path)
    geometry = log.scan_geometry()
    cfg = karto.ScanMatcherConfig()
    cfg.search_size = search_m
    cfg.range_threshold = min(40.0, geometry.max_range_m - 0.01)
    a = geometry.angles_rad
    laser = karto.LaserScanConfig(float(a[0]), float(a[-1]), float(a[1] - a[0]), 0.0, float(geometry.max_range_m),
                                  cfg.range_threshold, "laser")
    matcher = karto.Wrapper(cfg)
    odom = log.dead_reckoning
    est = odom.copy()
    buffer: deque = deque()
    t0 = time.perf_counter()
    for k in range(log.n_scans):
        if k:
            est[k] = compose(est[k - 1], relative(odom[k - 1], odom[k]))
        ranges = np.where(np.isfinite(log.ranges_m[k]), log.ranges_m[k], 1e3).tolist()  # invalid: beyond range
        scan = karto.LocalizedRangeScan(laser, ranges, karto.Pose2(*odom[k]), karto.Pose2(*est[k]), k,
                                        float(log.scan_clock_s[k]))
        if buffer:
            best = matcher.match_scan(scan, list(buffer), True, True).best_pose
            est[k] = (best.x, best.y, best.yaw)
            scan.corrected_pose = best
        buffer.append(scan)
        while len(buffer) > KARTO_BUFFER_SCANS or math.hypot(est[k, 0] - buffer[0].corrected_pose.x,
                                                              est[k, 1] - buffer[0].corrected_pose.y) > KARTO_BUFFER_M:
            buffer.popleft()
    runtime = time.perf_counter() - t0
    ref = read_reference_poses(reference_path_for(log_path))
    e, o = compare_trajectories(est, ref), compare_trajectories(odom, ref)
    return {"log": Path(log_path).name.split(".")[0], "preset": "karto", "seed": 0, **_error_fields(e, o),
            "nees": math.nan, "runtime_s": runtime, "ms_per_scan": 1000 * runtime / log.n_scans,
            "duration_s": log.duration_s, "realtime": log.duration_s / runtime, "scans": log.n_scans,
            "flaser_lines": log.n_scans, "rows_ok": None, "evo_ok": None}


def passes(r: dict) -> bool:
    ok = r["ratio"] <= RATIO_LIMIT and r["realtime"] >= SPEED_LIMIT
    if r["log"] not in OUTDOOR:
        ok = ok and r["rms_m"] <= RMS_LIMIT_M
    return ok


def _parse(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", nargs="+", default=["paper", "improved", "full"])
    ap.add_argument("--seeds", nargs="+", type=int, default=list(range(8)))
    ap.add_argument("--full-seeds", nargs="+", type=int, default=None,
                    help="seeds of the full preset (default: --seeds; its search is exhaustive)")
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="folder with NAME.log.gz + NAME.gt.tsv")
    ap.add_argument("--logs", nargs="*", default=None, help="only these log names")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes")
    ap.add_argument("--require", nargs="*", default=["full"],
                    help="presets whose every seed must meet the targets for exit status 0")
    ap.add_argument("--table", action="store_true", help="also print Markdown tables")
    ap.add_argument("--no-karto", dest="karto", action="store_false", help="leave out the Karto anchor")
    ap.add_argument("--karto-search", type=float, default=0.3, help="Karto's search square [m] (default: 0.3)")
    ap.add_argument("--figure", type=Path, default=None,
                    help="draw the map and trajectories of the log with the largest max/bar ratio (first "
                         "required preset, first seed) to this PNG")
    return ap.parse_args(argv)


def _run_all(args, logs: list[Path]) -> list[dict]:
    jobs = [(str(p), pr, s) for pr in args.presets for p in logs
            for s in (args.full_seeds if pr == "full" and args.full_seeds else args.seeds)]
    karto = args.karto and karto_available()
    if args.karto and not karto:
        print("bench_slam_logs: karto_scanmatcher is not installed (pip install karto-scanmatcher): no Karto rows")
    with ProcessPoolExecutor(max(1, args.jobs)) as pool:  # the long runs (full, Karto) first
        futures = [pool.submit(run_one, *j) for j in jobs if j[1] == "full"]
        if karto:
            futures += [pool.submit(run_karto, str(p), args.karto_search) for p in logs]
        futures += [pool.submit(run_one, *j) for j in jobs if j[1] != "full"]
        return [f.result() for f in futures]


def _summarise(rows: list[dict], preset: str, name: str) -> dict | None:
    rs = [r for r in rows if r["preset"] == preset and r["log"] == name]
    if not rs:
        return None

    def med(key: str) -> float:
        return float(np.median([r[key] for r in rs]))

    checks = [r["rows_ok"] for r in rs if r["rows_ok"] is not None]
    evo = [r["evo_ok"] for r in rs if r["evo_ok"] is not None]
    return {"preset": preset, "log": name, "n": len(rs), "pass": sum(passes(r) for r in rs),
            "worse": sum(r["ratio"] > 1.0 for r in rs), "worst": max(r["max_m"] for r in rs),
            "dr": rs[0]["dr_max_m"], "scans": rs[0]["scans"], "ratios": [r["ratio"] for r in rs],
            "rows": "-" if not checks else ("ok" if all(checks) else "WRONG"),
            "evo": "-" if not evo else ("ok" if all(evo) else "off"),
            **{k: med(k) for k in ("mean_m", "rms_m", "max_m", "max_head_deg", "ate_m", "rpe_m", "rpe_deg", "nees",
                                   "ms_per_scan", "realtime")}}


def _print_rows(table: list[dict]) -> None:
    print(f"{'preset':9s} {'log':18s} {'pass':>5s} {'mean':>6s} {'rms':>6s} {'max':>7s} {'worst':>7s} {'bar':>6s} "
          f"{'DR max':>7s} {'head':>6s} {'ATE':>6s} {'RPE m':>6s} {'RPE°':>5s} {'NEES':>8s} {'ms/scan':>7s} "
          f"{'x real':>6s} rows evo | max/DR per seed")
    for t in table:
        print(f"{t['preset']:9s} {t['log']:18s} {t['pass']:>2d}/{t['n']:<2d} {t['mean_m']:6.2f} {t['rms_m']:6.2f} "
              f"{t['max_m']:7.2f} {t['worst']:7.2f} {t['dr'] / 10:6.2f} {t['dr']:7.1f} {t['max_head_deg']:6.1f} "
              f"{t['ate_m']:6.2f} {t['rpe_m']:6.3f} {t['rpe_deg']:5.2f} {t['nees']:8.3g} {t['ms_per_scan']:7.1f} "
              f"{t['realtime']:6.0f} {t['rows']:>4s} {t['evo']:>3s} | " + " ".join(f"{x:.3f}" for x in t["ratios"])
              + (f"  ({t['worse']} worse than DR)" if t["worse"] else ""))


def _print_markdown(table: list[dict], presets: list[str], names: list[str]) -> None:
    print()
    print("| preset | log | seeds passing | mean [m] | RMS [m] | max [m] | worst max [m] | DR max [m] | "
          "heading max [°] | ATE [m] | RPE [m / °] | NEES (2) | ms/scan | × real time | worse than DR |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for t in table:
        print(f"| {t['preset']} | {t['log']} | {t['pass']}/{t['n']} | {t['mean_m']:.2f} | {t['rms_m']:.2f} | "
              f"{t['max_m']:.2f} | {t['worst']:.2f} | {t['dr']:.1f} | {t['max_head_deg']:.1f} | {t['ate_m']:.2f} | "
              f"{t['rpe_m']:.3f} / {t['rpe_deg']:.2f} | {t['nees']:.3g} | {t['ms_per_scan']:.1f} | "
              f"{t['realtime']:.0f} | {t['worse']} |")
    print()
    print("| log | scans (= rows, indexes 0..n-1) | DR max [m] | " + " | ".join(f"{p} max / RMS / ATE [m]"
                                                                          for p in presets) + " |")
    print("|" + " --- |" * (3 + len(presets)))
    for name in names:
        cells = {t["preset"]: t for t in table if t["log"] == name}
        first = next(iter(cells.values()))
        rows = "yes" if all(t["rows"] in ("ok", "-") for t in cells.values()) else "NO"
        print(f"| {name} | {first['scans']} ({rows}) | {first['dr']:.1f} | " + " | ".join(
            f"{cells[p]['max_m']:.2f} / {cells[p]['rms_m']:.2f} / {cells[p]['ate_m']:.2f}" if p in cells else "-"
            for p in presets) + " |")


def _figure(args, rows: list[dict], logs: list[Path]) -> None:
    pr = args.require[0] if args.require else args.presets[-1]
    cand = [r for r in rows if r["preset"] == pr and r["seed"] == args.seeds[0]]
    if not cand:
        return
    hardest = max(cand, key=lambda r: r["ratio"])
    from platoon_env.slam import run_log

    path = next(p for p in logs if p.name.split(".")[0] == hardest["log"])
    with tempfile.TemporaryDirectory() as tmp:
        run_log(path, tmp, preset=pr, seed=args.seeds[0], write_png=True)
        args.figure.parent.mkdir(parents=True, exist_ok=True)
        Path(args.figure).write_bytes((Path(tmp) / "map.png").read_bytes())
    print(f"figure of {hardest['log']} ({pr}, seed {args.seeds[0]}) written to {args.figure}")


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    logs = sorted(p for p in args.data.glob("*.log.gz") if p.with_name(p.name[:-7] + ".gt.tsv").is_file())
    if args.logs:
        logs = [p for p in logs if p.name.split(".")[0] in args.logs]
    if not logs:
        print(f"bench_slam_logs: no NAME.log.gz with NAME.gt.tsv in {args.data}", file=sys.stderr)
        return 2
    rows = _run_all(args, logs)
    names = [p.name.split(".")[0] for p in logs]
    presets = args.presets + (["karto"] if any(r["preset"] == "karto" for r in rows) else [])
    table = [t for pr in presets for n in names if (t := _summarise(rows, pr, n)) is not None]
    print(f"targets: max position error <= {RATIO_LIMIT} x dead reckoning's, RMS <= {RMS_LIMIT_M} m (indoor), "
          f">= {SPEED_LIMIT:g}x real time; medians over seeds {args.seeds}"
          + (f" (full: {args.full_seeds})" if args.full_seeds else "")
          + ("" if "karto" not in presets else f"; karto: one run, search {args.karto_search:g} m"))
    _print_rows(table)
    if args.table:
        _print_markdown(table, presets, names)
    if args.figure is not None:
        _figure(args, rows, logs)
    ok = all(t["pass"] == t["n"] for t in table if t["preset"] in args.require)
    ok = ok and all(t["rows"] != "WRONG" for t in table)
    print("every required seed meets the targets" if ok else
          f"some seeds of {', '.join(args.require)} miss a target")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
