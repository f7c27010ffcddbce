"""platoon slam-log LOG --out DIR: the SLAM on a real CARMEN laser log, compared with its reference.

Runs the SLAM (platoon_env.slam.logrun.run_log) over every FLASER scan of LOG and writes into DIR:
trajectory.tsv (index x y theta sigma_xy, one row per scan of the log, index = the scan's position
in the log), trajectory.tum (the same poses in the TUM format, for evo), map.yaml + map.pgm (ROS
map_server map), map.png and summary.yaml. With a reference NAME.gt.tsv beside NAME.log.gz (one
row per scan) it prints the position and heading errors of SLAM and of dead reckoning, the ATE
(after an SE(2) alignment) and RPE as evo defines them, and the position NEES.

The default preset is the paper's; on real logs use --preset full (loop closure, needs gtsam) or
improved; benchmarks/bench_slam_logs.py has the table over the nine shared logs.

Implausible values are repaired, never skipped: a reading that is not finite or is negative is
ignored (that beam only); an odometry step no robot can drive (a corrupt value, a reset, a robot
carried) is unknown to the estimator (it predicts no motion and searches wide) and counted. A log
without usable timestamps is timed at --period seconds a scan. A warning line gives the counts;
summary.yaml lists them (reader:). Comment lines and other record types are skipped.

Output folder: --out is checked before the log is read (a folder or nothing; a non-empty one only
with --overwrite, and only if it holds an earlier slam-log output). Everything is written under a
temporary name into a staging folder beside it and swapped in at the end, so Ctrl-C (exit status
130) or an error (one line, exit status 2) leaves --out as it was. A truncated gzip log is a
one-line error; a map that would exceed the memory bound (the log's extent at the cell size) is
refused before the run.
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from pathlib import Path

__all__ = ["register_cli", "PROG"]

PROG = "platoon slam-log"


def register_cli(subparsers) -> argparse.ArgumentParser:
    """Add ``slam-log`` to an argparse subparsers object; the handler (``args.func``) returns the
    exit code."""
    from platoon_cli.support import EXIT_STATUS_HELP
    from platoon_env.slam.config import PRESETS

    p = subparsers.add_parser(
        "slam-log", help="run the paper's SLAM on a CARMEN laser log (writes trajectory, ROS map, PNG)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EXIT_STATUS_HELP)
    p.add_argument("log", metavar="LOG", help="CARMEN log (.log or .log.gz)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (checked before the log is read, "
                                                                 "written only when complete)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing non-empty --out that holds an earlier slam-log output")
    p.add_argument("--preset", default="paper", metavar="NAME",
                   help=f"SLAM preset, one of {', '.join(PRESETS)} (default: %(default)s, as in the env; on "
                        "real logs with a scan per metre use full or improved, see the README)")
    p.add_argument("--cell", default=None, metavar="M", help="cell size [m] (default: the preset's; bounds: "
                                                             "SlamConfig.cell_size_m)")
    p.add_argument("--seed", default="0", metavar="N", help="candidate generator seed (default: 0)")
    p.add_argument("--max-range", default=None, metavar="M",
                   help="readings at or above this are no-returns [m] (default: read off the log: its largest "
                        "reading less max(5 cm, 1 %%))")
    p.add_argument("--fov", default="180", metavar="DEG",
                   help="the scanner's field of view [deg], centred ahead, beam 0 at its right edge (default: 180)")
    p.add_argument("--period", default="0.3", metavar="SECONDS",
                   help="time between two scans of a log without usable timestamps [s] (default: 0.3)")
    p.set_defaults(func=_cmd_slam_log)
    return p


def _fail(message: str) -> int:
    from platoon_cli.support import fail

    return fail(PROG, message)


def _number(text) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def _options(args) -> dict | str:
    """The keyword arguments of ``run_log`` from the parsed options, or the error message."""
    from platoon_env.config._validate import ConfigError
    from platoon_env.slam.config import PRESETS
    from platoon_env.slam.logrun import preset_config

    if args.preset not in PRESETS:
        return f"--preset must be one of {', '.join(PRESETS)}, got {args.preset!r}"
    cell = None if args.cell is None else _number(args.cell)
    if cell is not None:
        if not (math.isfinite(cell) and cell > 0):
            return f"--cell must be a positive number of metres, got {args.cell!r}"
        try:
            preset_config(args.preset, cell)
        except ConfigError as exc:
            return f"--cell {args.cell}: {exc}"
    try:
        seed = int(args.seed)
        if seed < 0:
            raise ValueError
    except ValueError:
        return f"--seed must be a non-negative integer, got {args.seed!r}"
    max_range = None if getattr(args, "max_range", None) is None else _number(args.max_range)
    if max_range is not None and not (math.isfinite(max_range) and 0.0 < max_range <= 1000.0):
        return f"--max-range must be a number of metres in (0, 1000], got {args.max_range!r}"
    fov = _number(getattr(args, "fov", "180"))
    if not (math.isfinite(fov) and 0.0 < fov <= 360.0):
        return f"--fov must be a number of degrees in (0, 360], got {getattr(args, 'fov', None)!r}"
    period = _number(getattr(args, "period", "0.3"))
    if not (math.isfinite(period) and 0.0 < period <= 3600.0):
        return f"--period must be a number of seconds in (0, 3600], got {getattr(args, 'period', None)!r}"
    return {"preset": args.preset, "cell_m": cell, "seed": seed, "max_range_m": max_range, "fov_deg": fov,
            "period_s": period}


def _cmd_slam_log(args) -> int:
    from platoon_cli.support import OutputDir, run_command
    from platoon_env.slam import logrun
    from platoon_env.slam.carmen import CarmenLogWarning

    options = _options(args)
    if isinstance(options, str):
        return _fail(options)
    if not Path(args.log).is_file():
        return _fail(f"no such log file: {args.log}")

    def work(_args) -> int:
        guard = OutputDir(args.out, overwrite=getattr(args, "overwrite", False), signature=logrun.OUTPUT_FILES,
                          command=PROG)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", CarmenLogWarning)
            with guard as folder:
                result = logrun.run_log(args.log, folder, **options)
        for w in caught:
            if issubclass(w.category, CarmenLogWarning):
                print(f"{PROG}: warning: {w.message}", file=sys.stderr)
            else:
                warnings.showwarning(w.message, w.category, w.filename, w.lineno)
        for line in result.summary_lines():
            print(line)
        written = [Path(args.out) / Path(v).name for v in result.files.values()]
        print(f"  wrote {', '.join(str(v) for v in written)}")
        return 0

    # the guard turns Ctrl-C into "interrupted: nothing written to DIR" (exit status 130)
    return run_command(PROG, work, args)
