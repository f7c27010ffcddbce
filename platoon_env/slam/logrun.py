"""Run the SLAM estimator over a real CARMEN laser log and compare it with the reference trajectory.

``run_log`` drives :class:`~platoon_env.slam.estimators.ScanMatcherSLAM` (the same code path the
environment uses) over every FLASER scan, with the scan's wheel-odometry pose as dead reckoning,
and writes into ``out_dir``:

* ``trajectory.tsv`` — one row per scan: ``index x y theta`` (tab-separated, one header line), in the
  map frame of ``map.yaml``;
* ``map.yaml`` + ``map.pgm`` — the EM as a ROS map_server map (``maps.ros.save_probability_map``);
* ``map.png`` — the map with the trajectory (and the aligned reference, if any) drawn;
* ``summary.yaml`` — preset, configuration, frame and the error summary.

Map frame: the odometry frame (the log's first pose is the origin). With ``SlamConfig.align_grid``
the EM grid is rotated by ``map_frame_yaw_rad``; ROS maps cannot be rotated, so the trajectory is
always written in the map's frame (it then starts at ``(0, 0, -yaw)``).

The command-line entry is ``platoon slam-log LOG --out DIR [--preset paper|improved|full] [--cell M]
[--fov DEG] [--max-range M]``.
The default preset is the paper's; on real logs use ``--preset full`` (loop closure, needs gtsam:
below dead reckoning on all nine logs of ``../shared/data``) or ``improved`` (better on most indoor
logs, worse than dead reckoning on two); ``benchmarks/bench_slam_logs.py`` has the table.

Every file is written under a temporary name and renamed into place when complete (the map's
``.pgm`` before the ``.yaml`` that names it). The command also checks ``--out`` before reading the
log (a folder or nothing; a non-empty one only with ``--overwrite``, and only if it holds an earlier
slam-log output), writes into a staging folder beside it and swaps that in at the end, so Ctrl-C
(exit status 130) or an error (one line, exit status 2) leaves ``--out`` as it was. Implausible log
lines (odometry jumps no robot can drive, negative ranges) are skipped with a one-line warning and
their count (:mod:`platoon_env.slam.carmen`); a truncated gzip log is a one-line error. A map that
would exceed ``MAX_MAP_CELLS`` cells (the log's odometry extent plus the window, at the cell size)
is refused before the run.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from platoon_env.config._validate import ConfigError
from platoon_env.slam.carmen import log_duration_s, read_carmen_log, read_reference_poses
from platoon_env.slam.config import PRESETS, SlamConfig, preset
from platoon_env.util.geometry import relative, wrap_angle

__all__ = ["TrajectoryErrors", "LogRunResult", "compare_trajectories", "reference_path_for", "run_log",
           "write_trajectory_tsv", "read_trajectory_tsv", "register_cli", "MAX_MAP_CELLS", "OUTPUT_FILES"]

#: largest EM run_log builds [cells] (the paper preset stores 4 bytes a cell, the improved one 28):
#: freiburg-campus, the largest shared log (283 m x 381 m), needs 1.5e7 at 0.1 m cells
MAX_MAP_CELLS = 20_000_000
#: files of a slam-log output (an existing --out holding one of them may be replaced with --overwrite)
OUTPUT_FILES = ("summary.yaml", "trajectory.tsv", "map.yaml", "map.pgm", "map.png")


@dataclass(frozen=True)
class TrajectoryErrors:
    """Position [m] and heading [rad] errors of a trajectory against a reference, both expressed
    relative to their own first pose."""

    mean_position_m: float
    max_position_m: float
    mean_heading_rad: float
    max_heading_rad: float
    n_poses: int

    def line(self) -> str:
        mean_h, max_h = math.degrees(self.mean_heading_rad), math.degrees(self.max_heading_rad)
        return (f"position mean {self.mean_position_m:7.3f} m  max {self.max_position_m:7.3f} m | heading "
                f"mean {mean_h:6.2f} deg  max {max_h:6.2f} deg")


def compare_trajectories(estimate, reference) -> TrajectoryErrors:
    """Errors of ``estimate`` against ``reference`` (``(n, 3)`` each, same scans): both are first
    expressed relative to their own first pose (i.e. aligned on the first reference pose)."""
    est = np.asarray(estimate, dtype=np.float64).reshape(-1, 3)
    ref = np.asarray(reference, dtype=np.float64).reshape(-1, 3)
    if est.shape != ref.shape or est.shape[0] == 0:
        raise ValueError(f"estimate and reference must have the same non-empty (n, 3) shape, got "
                         f"{est.shape} and {ref.shape}")
    a = relative(est[0], est)
    b = relative(ref[0], ref)
    pos = np.hypot(a[:, 0] - b[:, 0], a[:, 1] - b[:, 1])
    head = np.abs(np.asarray(wrap_angle(a[:, 2] - b[:, 2]), dtype=np.float64))
    return TrajectoryErrors(float(pos.mean()), float(pos.max()), float(head.mean()), float(head.max()),
                            int(est.shape[0]))


def reference_path_for(log_path) -> Path | None:
    """``NAME.gt.tsv`` beside ``NAME.log`` / ``NAME.log.gz`` (or ``NAME.gz``), if it exists."""
    p = Path(log_path)
    name = p.name
    for suffix in (".log.gz", ".gz", ".log"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
            break
    cand = p.with_name(f"{name}.gt.tsv")
    return cand if cand.is_file() else None


def write_trajectory_tsv(path, poses) -> Path:
    """Write ``(n, 3)`` poses as ``index x y theta`` rows with a header line."""
    from platoon_env.util.files import atomic_path

    path = Path(path)
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    with atomic_path(path) as tmp, open(tmp, "w", encoding="ascii") as fh:
        fh.write("index\tx\ty\ttheta\n")
        for k, (x, y, th) in enumerate(poses):
            fh.write(f"{k}\t{x:.6f}\t{y:.6f}\t{th:.6f}\n")
    return path


def read_trajectory_tsv(path) -> np.ndarray:
    """``(n, 3)`` poses of a file written by :func:`write_trajectory_tsv` (header line skipped)."""
    path = Path(path)
    rows = []
    with open(path, encoding="ascii") as fh:
        for lineno, line in enumerate(fh, start=1):
            tok = line.split()
            if not tok or tok[0] in ("index", "#") or tok[0].startswith("#"):
                continue
            if len(tok) < 4:
                raise ValueError(f"{path}:{lineno}: expected 'index x y theta', got {len(tok)} fields")
            try:
                rows.append([float(t) for t in tok[1:4]])
            except ValueError:
                raise ValueError(f"{path}:{lineno}: non-numeric pose {tok[1:4]}") from None
    return np.array(rows, dtype=np.float64).reshape(-1, 3)


@dataclass(frozen=True, eq=False)
class LogRunResult:
    """What :func:`run_log` computed and wrote."""

    log_path: Path
    out_dir: Path
    preset: str
    config: SlamConfig
    trajectory: np.ndarray  # (n, 3) estimate, map frame
    odometry: np.ndarray  # (n, 3) dead reckoning, odometry frame
    map_frame_yaw_rad: float
    accepted_fraction: float
    runtime_s: float
    reference: np.ndarray | None = None
    slam_errors: TrajectoryErrors | None = None
    odometry_errors: TrajectoryErrors | None = None
    files: dict[str, Path] = field(default_factory=dict)
    skipped_lines: tuple[tuple[int, str], ...] = ()  # implausible log lines left out by the reader
    no_return_m: float = math.nan  # [m] readings at or above this were no-returns
    log_duration_s: float = math.nan  # [s] how long the robot took (carmen.log_duration_s)
    duration_from: str = ""  # how the duration was estimated

    @property
    def realtime_factor(self) -> float:
        """The log's duration over the run time (>= 10: ten times faster than the robot)."""
        return self.log_duration_s / max(self.runtime_s, 1e-9)

    def summary_lines(self) -> list[str]:
        n = self.trajectory.shape[0]
        lines = [f"{self.log_path.name}: {n} scans, preset {self.preset}, {self.runtime_s:.1f} s "
                 f"({1000 * self.runtime_s / max(1, n):.1f} ms a scan, {self.realtime_factor:.0f}x the log's "
                 f"{self.log_duration_s:.0f} s), {100 * self.accepted_fraction:.0f}% matches accepted, no-return "
                 f"readings >= {self.no_return_m:.2f} m"]
        if self.skipped_lines:
            lines[0] += f", {len(self.skipped_lines)} implausible log lines skipped"
        if self.slam_errors is not None and self.odometry_errors is not None:
            lines.append(f"  SLAM           {self.slam_errors.line()}")
            lines.append(f"  dead reckoning {self.odometry_errors.line()}")
            ratio = self.slam_errors.max_position_m / max(self.odometry_errors.max_position_m, 1e-12)
            lines.append(f"  max position error SLAM / dead reckoning = {ratio:.3f}")
        return lines


def _check_preset(name) -> SlamConfig:
    if not isinstance(name, str):
        raise ConfigError(f"preset must be one of {PRESETS}, got {name!r}")
    return preset(name)


def run_log(log_path, out_dir, preset: str = "paper", cell_m: float | None = None, *, seed: int = 0,
            reference_path="auto", write_png: bool = True, max_range_m: float | None = None,
            fov_deg: float = 180.0) -> LogRunResult:
    """Run :class:`ScanMatcherSLAM` over a CARMEN log and write the outputs (see the module docstring).

    Args:
        log_path: ``.log`` or ``.log.gz`` CARMEN file.
        out_dir: output folder (created).
        preset: ``"paper"`` or ``"improved"``.
        cell_m: override the cell size [m] (the window keeps its size in metres).
        seed: seed of the candidate generator.
        reference_path: ``"auto"`` (``NAME.gt.tsv`` beside the log), a path, or None.
        write_png: also draw ``map.png``.
        max_range_m: readings at or above this are no-returns [m] (None: read off the log,
            :func:`~platoon_env.slam.carmen.no_return_threshold`).
        fov_deg: the scanner's field of view [deg], centred ahead, beam 0 at its right edge.
    """
    cfg = _check_preset(preset)
    if cell_m is not None:
        if isinstance(cell_m, bool) or not isinstance(cell_m, (int, float)) or not math.isfinite(cell_m) \
                or cell_m <= 0:
            raise ConfigError(f"cell_m must be a positive number of metres, got {cell_m!r}")
        cfg = cfg.with_cell_size(float(cell_m))
    log_path = Path(log_path)
    log = read_carmen_log(log_path)
    span = np.ptp(log.odom_poses[:, :2], axis=0) + cfg.window_m
    cells = float(np.prod(span / cfg.cell_size_m + 2 * cfg.em_margin_cells))
    if cells > MAX_MAP_CELLS:
        raise ConfigError(f"{log_path.name} spans {span[0] - cfg.window_m:.0f} m x {span[1] - cfg.window_m:.0f} m: "
                          f"its map at cell_size_m={cfg.cell_size_m:g} would have {cells:.3g} cells, more than "
                          f"{MAX_MAP_CELLS:.3g}; use larger cells")
    ref_path = reference_path_for(log_path) if reference_path == "auto" else reference_path
    reference = None
    if ref_path is not None:
        reference = read_reference_poses(ref_path)
        if reference.shape[0] != log.n_scans:
            raise ValueError(f"{ref_path}: {reference.shape[0]} reference poses for {log.n_scans} scans in "
                             f"{log_path}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    geometry = log.scan_geometry(max_range_m, math.radians(fov_deg))
    from platoon_env.slam.estimators import ScanMatcherSLAM  # (compiled kernels: not at `platoon --help`)

    slam = ScanMatcherSLAM(cfg, geometry, rng=np.random.default_rng(seed))
    slam.reset(log.odom_poses[0])
    traj = np.empty((log.n_scans, 3))
    accepted = 0
    t0 = time.perf_counter()
    for k in range(log.n_scans):
        step = slam.update(log.ranges_m[k], log.odom_poses[k])
        traj[k] = slam.grid_frame.to_map(step.pose)
        accepted += step.accepted
    optimised = slam.trajectory()
    if optimised is not None:  # with loop closure: every pose as the pose graph has it at the end
        traj = np.array([slam.grid_frame.to_map(p) for p in optimised])
    runtime = time.perf_counter() - t0

    files = {"trajectory": write_trajectory_tsv(out / "trajectory.tsv", traj)}
    from platoon_env.maps.ros import save_probability_map

    em = slam.rendered_map()
    files["map_pgm"], files["map_yaml"] = _save_map(em, cfg.cell_size_m, out / "map.yaml", save_probability_map)
    slam_err = odo_err = None
    if reference is not None:
        slam_err = compare_trajectories(traj, reference)
        odo_err = compare_trajectories(log.odom_poses, reference)
    duration, how = log_duration_s(log.scan_times_s, log.odom_poses)
    result = LogRunResult(log_path, out, preset, cfg, traj, log.odom_poses.copy(), slam.grid_frame.yaw_rad,
                          accepted / max(1, log.n_scans - 1), runtime, reference, slam_err, odo_err, files,
                          log.skipped_lines, geometry.max_range_m, duration, how)
    if write_png:
        files["map_png"] = _save_png(out / "map.png", result, em)
    files["summary"] = _save_summary(out / "summary.yaml", result)
    return result


def _save_map(em, cell_size_m: float, yaml_path: Path, save) -> tuple[Path, Path]:
    """``map.pgm`` and ``map.yaml`` written in a temporary folder beside them, the image renamed into
    place before the YAML that names it."""
    import os
    import shutil
    import tempfile

    tmp = Path(tempfile.mkdtemp(prefix=f".{yaml_path.stem}.tmp-", dir=yaml_path.parent))
    try:
        save(em.probability(), cell_size_m, em.origin_xy_m, tmp / yaml_path.name)
        pgm = yaml_path.with_suffix(".pgm")
        os.replace(tmp / pgm.name, pgm)
        os.replace(tmp / yaml_path.name, yaml_path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return pgm, yaml_path


def _save_png(path: Path, result: LogRunResult, em) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 9))
    try:
        ax.imshow(em.probability(), origin="lower", extent=em.extent_m, cmap="gray_r", vmin=0.0, vmax=1.0,
                  interpolation="nearest")
        tr = result.trajectory
        if result.reference is not None:  # reference aligned on the first estimated pose
            from platoon_env.util.geometry import compose

            ref = compose(tr[0], relative(result.reference[0], result.reference))
            ax.plot(ref[:, 0], ref[:, 1], "--", color="tab:green", lw=1.0, label="reference")
        ax.plot(tr[:, 0], tr[:, 1], "-", color="tab:red", lw=1.0, label=f"SLAM ({result.preset})")
        ax.plot(tr[0, 0], tr[0, 1], "o", color="tab:blue", label="start")
        title = f"{result.log_path.name} — preset {result.preset}"
        if result.slam_errors is not None:
            title += (f"\nmax position error {result.slam_errors.max_position_m:.2f} m "
                      f"(dead reckoning {result.odometry_errors.max_position_m:.1f} m)")
        ax.set_title(title)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal")
        ax.legend(loc="best")
        fig.tight_layout()
        from platoon_env.util.files import atomic_path

        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
    return path


def _save_summary(path: Path, result: LogRunResult) -> Path:
    import yaml

    data = {
        "log": str(result.log_path), "preset": result.preset, "scans": int(result.trajectory.shape[0]),
        "runtime_s": round(result.runtime_s, 3), "accepted_fraction": round(result.accepted_fraction, 4),
        "log_duration_s": round(result.log_duration_s, 1), "log_duration_from": result.duration_from,
        "realtime_factor": round(result.realtime_factor, 1), "no_return_m": result.no_return_m,
        "map_frame_yaw_rad": result.map_frame_yaw_rad,
        "config": {k: (float(v) if isinstance(v, float) else v) for k, v in asdict(result.config).items()},
    }
    if result.slam_errors is not None:
        data["slam_errors"] = asdict(result.slam_errors)
        data["dead_reckoning_errors"] = asdict(result.odometry_errors)
    if result.skipped_lines:
        data["skipped_log_lines"] = [{"line": n, "reason": why} for n, why in result.skipped_lines]
    from platoon_env.util.files import atomic_write_text

    atomic_write_text(path, yaml.safe_dump(data, sort_keys=False))
    return path


# ---------------------------------------------------------------------------------------------- CLI
def register_cli(subparsers) -> argparse.ArgumentParser:
    """Add ``slam-log LOG --out DIR [--preset paper|improved] [--cell M] [--seed N] [--overwrite]`` to an
    argparse subparsers object; the handler (``args.func``) returns the exit code."""
    from platoon_cli.support import EXIT_STATUS_HELP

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
    p.set_defaults(func=_cmd_slam_log)
    return p


PROG = "platoon slam-log"


def _fail(message: str) -> int:
    from platoon_cli.support import fail

    return fail(PROG, message)


def _cmd_slam_log(args) -> int:
    import sys
    import warnings

    from platoon_cli.support import OutputDir, run_command
    from platoon_env.slam.carmen import CarmenLogWarning

    if args.preset not in PRESETS:
        return _fail(f"--preset must be one of {', '.join(PRESETS)}, got {args.preset!r}")
    cell = None
    if args.cell is not None:
        try:
            cell = float(args.cell)
        except ValueError:
            cell = float("nan")
        if not (math.isfinite(cell) and cell > 0):
            return _fail(f"--cell must be a positive number of metres, got {args.cell!r}")
        try:
            preset(args.preset).with_cell_size(cell)
        except ConfigError as exc:
            return _fail(f"--cell {args.cell}: {exc}")
    try:
        seed = int(args.seed)
        if seed < 0:
            raise ValueError
    except ValueError:
        return _fail(f"--seed must be a non-negative integer, got {args.seed!r}")
    max_range = None
    if getattr(args, "max_range", None) is not None:
        try:
            max_range = float(args.max_range)
        except ValueError:
            max_range = float("nan")
        if not (math.isfinite(max_range) and 0.0 < max_range <= 1000.0):
            return _fail(f"--max-range must be a number of metres in (0, 1000], got {args.max_range!r}")
    try:
        fov = float(getattr(args, "fov", "180"))
    except ValueError:
        fov = float("nan")
    if not (math.isfinite(fov) and 0.0 < fov <= 360.0):
        return _fail(f"--fov must be a number of degrees in (0, 360], got {getattr(args, 'fov', None)!r}")
    if not Path(args.log).is_file():
        return _fail(f"no such log file: {args.log}")

    def work(_args) -> int:
        guard = OutputDir(args.out, overwrite=getattr(args, "overwrite", False), signature=OUTPUT_FILES,
                          command=PROG)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", CarmenLogWarning)
            with guard as folder:
                result = run_log(args.log, folder, preset=args.preset, cell_m=cell, seed=seed, max_range_m=max_range,
                                 fov_deg=fov)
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
