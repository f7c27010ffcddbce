"""Run the SLAM estimator over a real CARMEN laser log and compare it with the reference trajectory.

:func:`run_log` drives :class:`~platoon_env.slam.estimators.ScanMatcherSLAM` (the same code path the
environment uses) over every FLASER scan of the log, with the scan's wheel odometry as dead
reckoning, and writes into ``out_dir``:

* ``trajectory.tsv`` — one row per scan of the log, ``index x y theta sigma_xy`` (tab-separated, one
  header line): ``index`` is the scan's position among the log's FLASER lines (the reader keeps
  every one, :mod:`platoon_env.slam.carmen`), the pose is in the map frame of ``map.yaml``,
  ``sigma_xy`` the estimator's 1-sigma position uncertainty [m] (NaN without ``SlamConfig.guard``);
* ``trajectory.tum`` — the same poses in the TUM format ``timestamp x y z qx qy qz qw`` (z = 0, the
  heading as a quaternion about z; the timestamp is the reader's clock, seconds since the first
  scan), for ``evo`` and other trajectory tools;
* ``map.yaml`` + ``map.pgm`` — the EM as a ROS map_server map (``maps.ros.save_probability_map``);
* ``map.png`` — the map with the trajectory (and the aligned reference, if any) drawn;
* ``summary.yaml`` — preset, configuration, frame, what the reader repaired (``reader``) and the
  error summary (:class:`TrajectoryErrors`, the position NEES).

An odometry step the reader flags as implausible (a corrupt value, a reset, a robot carried) is
unknown to the estimator (``ScanMatcherSLAM.update(..., odometry_known=False)``: the previous pose
as prediction, the recovery search's spread); the dead reckoning it is compared with replaces the
step by no motion (:attr:`~platoon_env.slam.carmen.CarmenLog.dead_reckoning`).

Map frame: the odometry frame (the log's first pose is the origin). With ``SlamConfig.align_grid``
the EM grid is rotated by ``map_frame_yaw_rad``; ROS maps cannot be rotated, so the trajectory is
always written in the map's frame (it then starts at ``(0, 0, -yaw)``).

A reference ``NAME.gt.tsv`` (row ``k``: the pose of scan ``k``) must have one row per scan. The
errors follow the definitions of the ``evo`` package (:class:`TrajectoryErrors`); the default preset
is the paper's, on real logs ``full`` (loop closure, needs gtsam) or ``improved`` are the accurate
ones (``benchmarks/bench_slam_logs.py`` has the table). A map that would exceed ``MAX_MAP_CELLS``
cells (the dead reckoning's extent plus the window, at the cell size) is refused before the run.
Every file is written under a temporary name and renamed into place when complete (the map's
``.pgm`` before the ``.yaml`` that names it). The command line is ``platoon slam-log``
(:mod:`platoon_cli.slam_log`).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from platoon_env.config._validate import ConfigError
from platoon_env.slam.carmen import CARMEN_NOMINAL_PERIOD_S, CarmenLog, read_carmen_log, read_reference_poses
from platoon_env.slam.config import PRESETS, SlamConfig, preset
from platoon_env.util.geometry import compose, relative, wrap_angle

__all__ = ["TrajectoryErrors", "LogRunResult", "compare_trajectories", "align_se2", "position_nees",
           "reference_path_for", "run_log", "write_trajectory_tsv", "read_trajectory_tsv", "write_trajectory_tum",
           "preset_config", "MAX_MAP_CELLS", "OUTPUT_FILES"]

#: largest EM run_log builds [cells] (the paper preset stores 4 bytes a cell, the improved one 28):
#: freiburg-campus, the largest shared log (283 m x 381 m), needs 1.5e7 at 0.1 m cells
MAX_MAP_CELLS = 20_000_000
#: files of a slam-log output (an existing --out holding one of them may be replaced with --overwrite)
OUTPUT_FILES = ("summary.yaml", "trajectory.tsv", "trajectory.tum", "map.yaml", "map.pgm", "map.png")
#: notes of the reader written to summary.yaml at most (their counts are always complete)
MAX_SUMMARY_NOTES = 100


# ---------------------------------------------------------------------------------------- metrics
@dataclass(frozen=True)
class TrajectoryErrors:
    """Errors of a trajectory against a reference of the same scans, as the ``evo`` package defines
    them.

    * ``mean/max/rms_position_m``, ``mean/max_heading_rad``: after aligning on the first pose (both
      trajectories expressed relative to their own first pose: evo's ``align_origin``);
    * ``ate_rmse_m``: absolute trajectory error, RMSE of the position error (evo's APE, translation
      part) after an SE(2) Umeyama alignment without scale (:func:`align_se2`; what evo's
      ``align=True, correct_scale=False`` gives for planar trajectories, unless evo's 3-D rotation
      turns the plane over — it does for a diverged trajectory whose mirror image fits better);
    * ``rpe_translation_rmse_m``, ``rpe_rotation_rmse_rad``: relative pose error over ``rpe_delta``
      scans (evo's RPE with ``delta_unit=frames``, consecutive pairs ``(0, Δ), (Δ, 2Δ), ...``): RMSE
      of the translation and of the rotation angle of ``(Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j)``, ``Q`` the
      reference, ``P`` the estimate.
    """

    mean_position_m: float
    max_position_m: float
    mean_heading_rad: float
    max_heading_rad: float
    n_poses: int
    rms_position_m: float = math.nan
    ate_rmse_m: float = math.nan
    rpe_delta: int = 1
    rpe_translation_rmse_m: float = math.nan
    rpe_rotation_rmse_rad: float = math.nan

    def line(self) -> str:
        mean_h, max_h = math.degrees(self.mean_heading_rad), math.degrees(self.max_heading_rad)
        return (f"position mean {self.mean_position_m:7.3f} m  max {self.max_position_m:7.3f} m | heading "
                f"mean {mean_h:6.2f} deg  max {max_h:6.2f} deg")

    def evo_line(self) -> str:
        return (f"ATE (SE(2)-aligned) RMSE {self.ate_rmse_m:7.3f} m | RPE over {self.rpe_delta} scan(s) RMSE "
                f"{self.rpe_translation_rmse_m:.3f} m, {math.degrees(self.rpe_rotation_rmse_rad):.2f} deg")


def _poses(value, what: str) -> np.ndarray:
    p = np.asarray(value, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] == 0:
        raise ValueError(f"{what} must be a non-empty (n, 3) array of poses, got shape {p.shape}")
    return p


def align_se2(estimate_xy, reference_xy) -> tuple[float, np.ndarray]:
    """``(yaw, t)`` of the rigid motion (no scale) that best maps the estimate's positions onto the
    reference's in least squares, ``reference ≈ R(yaw) estimate + t`` (Umeyama / Kabsch in 2-D)."""
    a = np.asarray(estimate_xy, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(reference_xy, dtype=np.float64).reshape(-1, 2)
    ma, mb = a.mean(axis=0), b.mean(axis=0)
    ca, cb = a - ma, b - mb
    yaw = math.atan2(float(np.sum(ca[:, 0] * cb[:, 1] - ca[:, 1] * cb[:, 0])), float(np.sum(ca * cb)))
    c, s = math.cos(yaw), math.sin(yaw)
    return yaw, mb - np.array([c * ma[0] - s * ma[1], s * ma[0] + c * ma[1]])


def _rpe(est: np.ndarray, ref: np.ndarray, delta: int) -> tuple[float, float]:
    ids = np.arange(0, est.shape[0], delta)
    if ids.size < 2:
        return math.nan, math.nan
    i, j = ids[:-1], ids[1:]
    err = relative(relative(ref[i], ref[j]), relative(est[i], est[j]))
    return (float(np.sqrt(np.mean(err[:, 0] ** 2 + err[:, 1] ** 2))),
            float(np.sqrt(np.mean(np.asarray(wrap_angle(err[:, 2])) ** 2))))


def compare_trajectories(estimate, reference, rpe_delta: int = 1) -> TrajectoryErrors:
    """:class:`TrajectoryErrors` of ``estimate`` against ``reference`` (``(n, 3)`` each, row ``k``
    the same scan)."""
    est, ref = _poses(estimate, "estimate"), _poses(reference, "reference")
    if est.shape != ref.shape:
        raise ValueError(f"estimate and reference must have the same non-empty (n, 3) shape, got "
                         f"{est.shape} and {ref.shape}")
    if isinstance(rpe_delta, bool) or not isinstance(rpe_delta, (int, np.integer)) or rpe_delta < 1:
        raise ValueError(f"rpe_delta must be a positive number of scans, got {rpe_delta!r}")
    a, b = relative(est[0], est), relative(ref[0], ref)
    pos = np.hypot(a[:, 0] - b[:, 0], a[:, 1] - b[:, 1])
    head = np.abs(np.asarray(wrap_angle(a[:, 2] - b[:, 2]), dtype=np.float64))
    yaw, t = align_se2(est[:, :2], ref[:, :2])
    moved = compose(np.array([t[0], t[1], yaw]), est)
    ate = float(np.sqrt(np.mean((moved[:, 0] - ref[:, 0]) ** 2 + (moved[:, 1] - ref[:, 1]) ** 2)))
    rpe_t, rpe_r = _rpe(est, ref, int(rpe_delta))
    return TrajectoryErrors(float(pos.mean()), float(pos.max()), float(head.mean()), float(head.max()),
                            int(est.shape[0]), float(np.sqrt(np.mean(pos ** 2))), ate, int(rpe_delta), rpe_t, rpe_r)


def position_nees(estimate, reference, sigma_xy_m) -> tuple[float, int]:
    """``(mean NEES, scans)`` of the position: ``e_kᵀ Σ_k⁻¹ e_k = |e_k|² / σ_k²`` with ``e_k`` the
    position error after aligning on the first pose and ``Σ_k = σ_k² I`` the estimator's reported
    position covariance, averaged over the scans with ``0 < σ_k < inf``. A consistent estimator
    gives 2 (the dimension); more: it is overconfident."""
    est, ref = _poses(estimate, "estimate"), _poses(reference, "reference")
    sigma = np.asarray(sigma_xy_m, dtype=np.float64).reshape(-1)
    if est.shape != ref.shape or sigma.shape != (est.shape[0],):
        raise ValueError(f"estimate {est.shape}, reference {ref.shape} and sigma {sigma.shape} must cover the "
                         f"same scans")
    a, b = relative(est[0], est), relative(ref[0], ref)
    use = np.isfinite(sigma) & (sigma > 0.0)
    if not use.any():
        return math.nan, 0
    e2 = (a[use, 0] - b[use, 0]) ** 2 + (a[use, 1] - b[use, 1]) ** 2
    return float(np.mean(e2 / sigma[use] ** 2)), int(use.sum())


# ---------------------------------------------------------------------------------------- files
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


def write_trajectory_tsv(path, poses, sigma_xy_m=None) -> Path:
    """Write ``(n, 3)`` poses as ``index x y theta sigma_xy`` rows (index = row) with a header line
    (``sigma_xy`` NaN when not given)."""
    from platoon_env.util.files import atomic_path

    path = Path(path)
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    sigma = np.full(poses.shape[0], np.nan) if sigma_xy_m is None else np.asarray(sigma_xy_m, dtype=np.float64)
    with atomic_path(path) as tmp, open(tmp, "w", encoding="ascii") as fh:
        fh.write("index\tx\ty\ttheta\tsigma_xy\n")
        for k, ((x, y, th), s) in enumerate(zip(poses, sigma)):
            fh.write(f"{k}\t{x:.6f}\t{y:.6f}\t{th:.6f}\t{s:.6f}\n")
    return path


def read_trajectory_tsv(path) -> np.ndarray:
    """``(n, 3)`` poses of a file written by :func:`write_trajectory_tsv` (header line skipped)."""
    path = Path(path)
    rows = []
    with open(path, encoding="ascii") as fh:
        for lineno, line in enumerate(fh, start=1):
            tok = line.split()
            if not tok or tok[0] == "index" or tok[0].startswith("#"):
                continue
            if len(tok) < 4:
                raise ValueError(f"{path}:{lineno}: expected 'index x y theta', got {len(tok)} fields")
            try:
                rows.append([float(t) for t in tok[1:4]])
            except ValueError:
                raise ValueError(f"{path}:{lineno}: non-numeric pose {tok[1:4]}") from None
    return np.array(rows, dtype=np.float64).reshape(-1, 3)


def write_trajectory_tum(path, times_s, poses) -> Path:
    """Write ``(n, 3)`` poses at ``times_s`` in the TUM format ``timestamp x y z qx qy qz qw`` (z = 0,
    the heading as a rotation about z), one ``#`` header line."""
    from platoon_env.util.files import atomic_path

    path = Path(path)
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    t = np.asarray(times_s, dtype=np.float64).reshape(-1)
    if t.shape[0] != poses.shape[0]:
        raise ValueError(f"{t.shape[0]} timestamps for {poses.shape[0]} poses")
    with atomic_path(path) as tmp, open(tmp, "w", encoding="ascii") as fh:
        fh.write("# timestamp x y z qx qy qz qw\n")
        for tk, (x, y, th) in zip(t, poses):
            fh.write(f"{tk:.6f} {x:.6f} {y:.6f} 0 0 0 {math.sin(th / 2):.9f} {math.cos(th / 2):.9f}\n")
    return path


# ---------------------------------------------------------------------------------------- run
@dataclass(frozen=True, eq=False)
class LogRunResult:
    """What :func:`run_log` computed and wrote (row ``k`` of every array: scan ``k`` of the log)."""

    log_path: Path
    out_dir: Path
    preset: str
    config: SlamConfig
    trajectory: np.ndarray  # (n, 3) estimate, map frame
    odometry: np.ndarray  # (n, 3) dead reckoning (implausible steps as no motion), odometry frame
    uncertainty_m: np.ndarray  # (n,) the estimator's 1-sigma position uncertainty (NaN without the guard)
    scan_clock_s: np.ndarray  # (n,) seconds since the first scan (carmen.scan_clock)
    map_frame_yaw_rad: float
    accepted_fraction: float
    runtime_s: float
    reader: dict = field(default_factory=dict)  # CarmenLog.reader_counts()
    reference: np.ndarray | None = None
    slam_errors: TrajectoryErrors | None = None
    odometry_errors: TrajectoryErrors | None = None
    nees: tuple[float, int] = (math.nan, 0)  # position_nees of the estimate: (mean, scans)
    files: dict[str, Path] = field(default_factory=dict)
    no_return_m: float = math.nan  # [m] readings at or above this were no-returns
    log_duration_s: float = math.nan  # [s] how long the robot took (the reader's clock)
    duration_from: str = ""  # "timestamps" or "nominal period P s"

    @property
    def realtime_factor(self) -> float:
        """The log's duration over the run time (>= 10: ten times faster than the robot)."""
        return self.log_duration_s / max(self.runtime_s, 1e-9)

    def summary_lines(self) -> list[str]:
        n = self.trajectory.shape[0]
        lines = [f"{self.log_path.name}: {n} scans, preset {self.preset}, {self.runtime_s:.1f} s "
                 f"({1000 * self.runtime_s / max(1, n):.1f} ms a scan, {self.realtime_factor:.0f}x the log's "
                 f"{self.log_duration_s:.0f} s from {self.duration_from}), {100 * self.accepted_fraction:.0f}% "
                 f"matches accepted, no-return readings >= {self.no_return_m:.2f} m"]
        if self.reader.get("implausible_odometry_steps"):
            lines[0] += f", {self.reader['implausible_odometry_steps']} odometry steps unknown"
        if self.reader.get("cleaned_readings"):
            lines[0] += f", {self.reader['cleaned_readings']} readings cleaned"
        if self.slam_errors is not None and self.odometry_errors is not None:
            lines.append(f"  SLAM           {self.slam_errors.line()}")
            lines.append(f"  dead reckoning {self.odometry_errors.line()}")
            lines.append(f"  SLAM           {self.slam_errors.evo_line()}")
            if self.nees[1]:
                lines.append(f"  SLAM position NEES {self.nees[0]:.3g} over {self.nees[1]} scans (2 if its "
                             f"uncertainty is consistent)")
            ratio = self.slam_errors.max_position_m / max(self.odometry_errors.max_position_m, 1e-12)
            lines.append(f"  max position error SLAM / dead reckoning = {ratio:.3f}")
        return lines


def preset_config(preset_name: str, cell_m) -> SlamConfig:
    """The preset's configuration, on ``cell_m`` cells if given; ConfigError naming the value."""
    if not isinstance(preset_name, str) or preset_name not in PRESETS:
        raise ConfigError(f"preset must be one of {PRESETS}, got {preset_name!r}")
    cfg = preset(preset_name)
    if cell_m is None:
        return cfg
    if isinstance(cell_m, bool) or not isinstance(cell_m, (int, float)) or not math.isfinite(cell_m) or cell_m <= 0:
        raise ConfigError(f"cell_m must be a positive number of metres, got {cell_m!r}")
    return cfg.with_cell_size(float(cell_m))


def _check_map_size(log_path: Path, odometry: np.ndarray, cfg: SlamConfig) -> None:
    span = np.ptp(odometry[:, :2], axis=0) + cfg.window_m
    cells = float(np.prod(span / cfg.cell_size_m + 2 * cfg.em_margin_cells))
    if cells > MAX_MAP_CELLS:
        raise ConfigError(f"{log_path.name} spans {span[0] - cfg.window_m:.0f} m x {span[1] - cfg.window_m:.0f} m: "
                          f"its map at cell_size_m={cfg.cell_size_m:g} would have {cells:.3g} cells, more than "
                          f"{MAX_MAP_CELLS:.3g}; use larger cells")


def _load_reference(log_path: Path, reference_path, n_scans: int) -> np.ndarray | None:
    ref_path = reference_path_for(log_path) if reference_path == "auto" else reference_path
    if ref_path is None:
        return None
    reference = read_reference_poses(ref_path)
    if reference.shape[0] != n_scans:
        raise ValueError(f"{ref_path}: {reference.shape[0]} reference poses (indexes 0..{reference.shape[0] - 1}) "
                         f"for the {n_scans} scans of {log_path}")
    return reference


def _run_slam(cfg: SlamConfig, geometry, log: CarmenLog, odometry: np.ndarray, seed: int):
    """``(estimator, trajectory, uncertainty, accepted matches, run time)`` of the SLAM over every scan."""
    from platoon_env.slam.estimators import ScanMatcherSLAM  # (compiled kernels: not at `platoon --help`)

    slam = ScanMatcherSLAM(cfg, geometry, rng=np.random.default_rng(seed))
    slam.reset(odometry[0])
    n = log.n_scans
    traj, sigma = np.empty((n, 3)), np.empty(n)
    accepted = 0
    t0 = time.perf_counter()
    for k in range(n):
        step = slam.update(log.ranges_m[k], odometry[k], odometry_known=not log.odometry_unknown[k])
        traj[k] = slam.grid_frame.to_map(step.pose)
        sigma[k] = step.uncertainty_m
        accepted += step.accepted
    optimised = slam.trajectory()
    if optimised is not None:  # with loop closure: every pose as the pose graph has it at the end
        traj = np.array([slam.grid_frame.to_map(p) for p in optimised])
    return slam, traj, sigma, accepted, time.perf_counter() - t0


def run_log(log_path, out_dir, preset: str = "paper", cell_m: float | None = None, *, seed: int = 0,
            reference_path="auto", write_png: bool = True, max_range_m: float | None = None,
            fov_deg: float = 180.0, period_s: float = CARMEN_NOMINAL_PERIOD_S) -> LogRunResult:
    """Run :class:`ScanMatcherSLAM` over a CARMEN log and write the outputs (see the module docstring).

    Args:
        log_path: ``.log`` or ``.log.gz`` CARMEN file.
        out_dir: output folder (created).
        preset: one of ``PRESETS`` (``"paper"``, ``"improved"``, ``"full"``).
        cell_m: override the cell size [m] (the window keeps its size in metres).
        seed: seed of the candidate generator.
        reference_path: ``"auto"`` (``NAME.gt.tsv`` beside the log), a path, or None.
        write_png: also draw ``map.png``.
        max_range_m: readings at or above this are no-returns [m] (None: read off the log,
            :func:`~platoon_env.slam.carmen.no_return_threshold`).
        fov_deg: the scanner's field of view [deg], centred ahead, beam 0 at its right edge.
        period_s: time between two scans of a log without usable timestamps [s].
    """
    cfg = preset_config(preset, cell_m)
    log_path = Path(log_path)
    log = read_carmen_log(log_path, period_s)
    odometry = log.dead_reckoning
    _check_map_size(log_path, odometry, cfg)
    reference = _load_reference(log_path, reference_path, log.n_scans)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    geometry = log.scan_geometry(max_range_m, math.radians(fov_deg))
    slam, traj, sigma, accepted, runtime = _run_slam(cfg, geometry, log, odometry, seed)

    files = {"trajectory": write_trajectory_tsv(out / "trajectory.tsv", traj, sigma),
             "trajectory_tum": write_trajectory_tum(out / "trajectory.tum", log.scan_clock_s, traj)}
    from platoon_env.maps.ros import save_probability_map

    em = slam.rendered_map()
    files["map_pgm"], files["map_yaml"] = _save_map(em, cfg.cell_size_m, out / "map.yaml", save_probability_map)
    errors = {}
    if reference is not None:
        errors = {"slam_errors": compare_trajectories(traj, reference),
                  "odometry_errors": compare_trajectories(odometry, reference),
                  "nees": position_nees(traj, reference, sigma)}
    result = LogRunResult(log_path, out, preset, cfg, traj, odometry, sigma, log.scan_clock_s.copy(),
                          slam.grid_frame.yaw_rad, accepted / max(1, log.n_scans - 1), runtime, log.reader_counts(),
                          reference, files=files, no_return_m=geometry.max_range_m, log_duration_s=log.duration_s,
                          duration_from=log.clock_from, **errors)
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


def _summary(result: LogRunResult) -> dict:
    reader = dict(result.reader)
    notes = reader.get("notes", [])
    if len(notes) > MAX_SUMMARY_NOTES:
        reader["notes"] = notes[:MAX_SUMMARY_NOTES]
        reader["notes_left_out"] = len(notes) - MAX_SUMMARY_NOTES
    data = {
        "log": str(result.log_path), "preset": result.preset, "scans": int(result.trajectory.shape[0]),
        "runtime_s": round(result.runtime_s, 3), "accepted_fraction": round(result.accepted_fraction, 4),
        "log_duration_s": round(result.log_duration_s, 1), "log_duration_from": result.duration_from,
        "realtime_factor": round(result.realtime_factor, 1), "no_return_m": result.no_return_m,
        "map_frame_yaw_rad": result.map_frame_yaw_rad, "reader": reader,
        "config": {k: (float(v) if isinstance(v, float) else v) for k, v in asdict(result.config).items()},
    }
    if result.slam_errors is not None:
        data["slam_errors"] = asdict(result.slam_errors)
        data["dead_reckoning_errors"] = asdict(result.odometry_errors)
        data["position_nees"] = {"mean": result.nees[0], "scans": result.nees[1], "expected": 2}
    return data


def _save_summary(path: Path, result: LogRunResult) -> Path:
    import yaml

    from platoon_env.util.files import atomic_write_text

    atomic_write_text(path, yaml.safe_dump(_summary(result), sort_keys=False))
    return path
