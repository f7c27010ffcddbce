"""run_log on real and crafted CARMEN logs (the 1/10-of-dead-reckoning criterion, every scan kept),
the trajectory metrics (evo's definitions), the output files, the CLI."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from _data import SHARED_DATA

from platoon_cli.slam_log import register_cli
from platoon_env.slam.carmen import carmen_scan_geometry
from platoon_env.slam.logrun import (
    align_se2,
    compare_trajectories,
    position_nees,
    read_trajectory_tsv,
    reference_path_for,
    run_log,
    write_trajectory_tum,
)
from platoon_env.slam.synthetic import cast_scan, corridor_loop_world, loop_trajectory, noisy_odometry
from platoon_env.util.geometry import compose, relative

DATA = SHARED_DATA
needs_data = pytest.mark.skipif(not (DATA / "fhw.log.gz").is_file(), reason="shared data sets not available")


def test_compare_trajectories_aligns_on_the_first_pose():
    rng = np.random.default_rng(0)
    ref = np.cumsum(rng.normal(0, 0.3, size=(50, 3)), axis=0)
    moved = compose(np.array([5.0, -2.0, 1.0]), ref)  # same trajectory in another frame
    e = compare_trajectories(moved, ref)
    assert e.max_position_m < 1e-9 and e.max_heading_rad < 1e-9 and e.n_poses == 50
    off = ref.copy()
    off[10:, 1] += 0.5  # a 0.5 m lateral jump after pose 10 (first pose unchanged)
    e = compare_trajectories(off, ref)
    assert e.max_position_m == pytest.approx(0.5) and e.mean_position_m == pytest.approx(0.4)
    with pytest.raises(ValueError, match="same non-empty"):
        compare_trajectories(ref[:3], ref[:4])


def test_align_se2_recovers_a_rigid_motion_and_ate_is_zero_then():
    rng = np.random.default_rng(1)
    ref = np.column_stack([rng.uniform(-5, 5, (40, 2)), rng.uniform(-3, 3, 40)])
    motion = np.array([2.0, -7.0, 2.5])
    est = compose(motion, ref)
    yaw, t = align_se2(est[:, :2], ref[:, :2])  # est -> ref is the inverse motion
    inv = relative(motion, np.zeros(3))
    assert yaw == pytest.approx(inv[2]) and t == pytest.approx(inv[:2])
    assert compare_trajectories(est, ref).ate_rmse_m < 1e-9


def test_ate_and_rpe_closed_forms():
    # a square scaled by 1.1 about its centre: no rotation or shift brings it closer, each corner 0.1 m off
    ref = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    est = ref * [1.1, 1.1, 1.0]
    assert compare_trajectories(est, ref).ate_rmse_m == pytest.approx(0.1)
    # a straight line driven 10 % too far per step: RPE 0.1 m per step, 0.2 m per two steps, no rotation
    ref = np.column_stack([np.arange(9.0), np.zeros(9), np.zeros(9)])
    est = ref * [1.1, 1.0, 1.0]
    e1, e2 = compare_trajectories(est, ref), compare_trajectories(est, ref, rpe_delta=2)
    assert e1.rpe_translation_rmse_m == pytest.approx(0.1) and e1.rpe_rotation_rmse_rad == 0.0
    assert e2.rpe_translation_rmse_m == pytest.approx(0.2) and e2.rpe_delta == 2
    assert e1.rms_position_m == pytest.approx(0.1 * math.sqrt(np.mean(np.arange(9.0) ** 2)))
    with pytest.raises(ValueError, match="rpe_delta must be a positive number of scans"):
        compare_trajectories(est, ref, rpe_delta=0)


def test_the_metrics_agree_with_evo():
    evo_traj = pytest.importorskip("evo.core.trajectory")
    from evo.core import metrics

    rng = np.random.default_rng(7)
    ref = np.cumsum(np.column_stack([rng.normal(0.5, 0.3, (60, 2)), rng.normal(0, 0.2, 60)]), axis=0)
    est = compose(np.array([1.0, 2.0, 0.4]), ref) + np.column_stack([rng.normal(0, 0.1, (60, 2)),
                                                                      rng.normal(0, 0.02, 60)])

    def traj(p):
        quat = np.column_stack([np.cos(p[:, 2] / 2), np.zeros((len(p), 2)), np.sin(p[:, 2] / 2)])
        return evo_traj.PoseTrajectory3D(np.column_stack([p[:, :2], np.zeros(len(p))]), quat, np.arange(len(p)))

    ours = compare_trajectories(est, ref, rpe_delta=3)
    t_ref, t_est = traj(ref), traj(est)
    rpe = {}
    for rel in (metrics.PoseRelation.translation_part, metrics.PoseRelation.rotation_angle_rad):
        m = metrics.RPE(rel, delta=3, delta_unit=metrics.Unit.frames)
        m.process_data((t_ref, t_est))
        rpe[rel] = m.get_statistic(metrics.StatisticsType.rmse)
    t_est.align(t_ref, correct_scale=False)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((t_ref, t_est))
    assert ours.ate_rmse_m == pytest.approx(ape.get_statistic(metrics.StatisticsType.rmse), rel=1e-9)
    assert ours.rpe_translation_rmse_m == pytest.approx(rpe[metrics.PoseRelation.translation_part], rel=1e-9)
    assert ours.rpe_rotation_rmse_rad == pytest.approx(rpe[metrics.PoseRelation.rotation_angle_rad], rel=1e-9)


def test_position_nees_closed_form():
    ref = np.zeros((4, 3))
    est = np.array([[0.0, 0.0, 0.0], [0.3, 0.4, 0.0], [0.0, 1.0, 0.0], [2.0, 0.0, 0.0]])
    mean, n = position_nees(est, ref, [0.0, 0.5, 1.0, np.inf])  # scan 0 (known) and inf left out
    assert n == 2 and mean == pytest.approx((1.0 + 1.0) / 2)
    mean, n = position_nees(est, ref, np.full(4, np.nan))  # no uncertainty reported (no guard)
    assert n == 0 and math.isnan(mean)
    with pytest.raises(ValueError, match="same scans"):
        position_nees(est, ref, [1.0, 1.0])


def test_tum_file_format(tmp_path):
    poses = np.array([[1.0, 2.0, 0.0], [1.5, 2.5, math.pi / 2]])
    path = write_trajectory_tum(tmp_path / "t.tum", [0.0, 0.3], poses)
    lines = path.read_text().splitlines()
    assert lines[0] == "# timestamp x y z qx qy qz qw" and len(lines) == 3
    row = np.array(lines[2].split(), dtype=float)
    np.testing.assert_allclose(row, [0.3, 1.5, 2.5, 0, 0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)], atol=1e-6)
    with pytest.raises(ValueError, match="1 timestamps for 2 poses"):
        write_trajectory_tum(tmp_path / "u.tum", [0.0], poses)


def _crafted_log(folder: Path, drop=(), odometry_jumps=None, seed: int = 0) -> tuple[Path, int]:
    """A CARMEN log of a lap of the synthetic corridor loop, a scan a metre, every timestamp 0, with
    its reference ``x.gt.tsv``. ``drop``: scans left out (the robot moves farther between two scans,
    as if carried); ``odometry_jumps``: ``{scan: metres}`` the odometry alone jumps ahead by before it."""
    rng = np.random.default_rng(seed)
    true = loop_trajectory(1.0, 1.0)
    true = np.delete(true, list(drop), axis=0)
    odom = noisy_odometry(true, rng, 0.03, 0.03, 0.01)
    for k, d in (odometry_jumps or {}).items():
        odom[k:] = compose(compose(odom[k - 1], [d, 0.0, 0.0]), relative(odom[k - 1], odom[k:]))
    world, geom = corridor_loop_world(), carmen_scan_geometry(181, 30.0)
    lines = []
    for pose, o in zip(true, odom):
        r = " ".join(f"{v:.3f}" for v in cast_scan(world, pose, geom, rng, 0.01))
        lines.append(f"FLASER 181 {r} {o[0]:.4f} {o[1]:.4f} {o[2]:.5f} {o[0]:.4f} {o[1]:.4f} {o[2]:.5f} 0 h 0\n")
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "x.log").write_text("".join(lines))
    (folder / "x.gt.tsv").write_text("".join(f"{k}\t{p[0]:.5f}\t{p[1]:.5f}\t{p[2]:.6f}\n" for k, p in enumerate(true)))
    return folder / "x.log", true.shape[0]


def _rows(path: Path) -> np.ndarray:
    return np.loadtxt(path, skiprows=1, ndmin=2)


def test_a_log_without_timestamps_and_with_3_m_steps_keeps_every_scan(tmp_path):
    # two places where the robot moves 3 m between scans, every timestamp 0: nothing is dropped
    log, n = _crafted_log(tmp_path / "in", drop=(16, 17, 41, 42))
    steps = np.hypot(*np.diff(np.loadtxt(log, usecols=(186, 187)), axis=0).T)
    assert n == 67 and (steps > 2.8).sum() == 2
    res = run_log(log, tmp_path / "out", preset="paper", write_png=False)
    tsv = _rows(tmp_path / "out" / "trajectory.tsv")
    assert tsv.shape == (n, 5) and np.array_equal(tsv[:, 0], np.arange(n))
    tum = np.loadtxt(tmp_path / "out" / "trajectory.tum")
    assert tum.shape == (n, 8)
    np.testing.assert_allclose(tum[:, 0], 0.3 * np.arange(n), atol=1e-6)  # the nominal period
    np.testing.assert_allclose(tum[:, 1:3], tsv[:, 1:3], atol=1e-6)
    assert res.duration_from == "nominal period 0.3 s" and res.log_duration_s == pytest.approx(0.3 * (n - 1))
    e, dr = res.slam_errors, res.odometry_errors
    assert e.n_poses == n and e.max_position_m < dr.max_position_m, res.summary_lines()
    summary = yaml.safe_load((tmp_path / "out" / "summary.yaml").read_text())
    assert summary["scans"] == n and summary["reader"]["implausible_odometry_steps"] == 0
    assert summary["reader"]["clock"] == "nominal period 0.3 s"
    assert summary["slam_errors"]["ate_rmse_m"] == pytest.approx(e.ate_rmse_m)
    assert summary["position_nees"]["expected"] == 2 and summary["position_nees"]["scans"] == n - 1


def test_an_unknown_odometry_step_is_searched_wide(tmp_path):
    pytest.importorskip("gtsam")
    # the odometry alone jumps 6 m twice (a reset): flagged, the step unknown, the scans kept; the
    # correlative front end finds the robot again with its recovery window
    log, n = _crafted_log(tmp_path / "in", odometry_jumps={15: 6.0, 40: -6.0})
    with pytest.warns(UserWarning, match="2 of 70 odometry steps implausible"):
        res = run_log(log, tmp_path / "out", preset="full", write_png=False)
    assert res.trajectory.shape == (n, 3) and res.reader["scans_with_unknown_odometry"] == [15, 40]
    a, b = relative(res.trajectory[0], res.trajectory), relative(res.reference[0], res.reference)
    err = np.hypot(a[:, 0] - b[:, 0], a[:, 1] - b[:, 1])
    assert err[15:20].max() < 0.2 and res.slam_errors.max_position_m < 0.25 * res.odometry_errors.max_position_m
    summary = yaml.safe_load((tmp_path / "out" / "summary.yaml").read_text())
    assert summary["reader"]["scans_with_unknown_odometry"] == [15, 40]
    assert [note["line"] for note in summary["reader"]["notes"]] == [16, 16, 41, 41]  # odometry, laser pose


def test_a_reference_must_cover_every_scan(tmp_path):
    log, n = _crafted_log(tmp_path / "in")
    ref = tmp_path / "in" / "x.gt.tsv"
    ref.write_text("".join(ref.read_text().splitlines(True)[:-3]))
    with pytest.raises(ValueError, match=f"{n - 3} reference poses .* for the {n} scans"):
        run_log(log, tmp_path / "out", write_png=False)


def test_reference_path_for(tmp_path):
    log = tmp_path / "abc.log.gz"
    log.write_bytes(b"")
    assert reference_path_for(log) is None
    (tmp_path / "abc.gt.tsv").write_text("0\t0\t0\t0\n")
    assert reference_path_for(log) == tmp_path / "abc.gt.tsv"


@needs_data
@pytest.mark.parametrize("name", ["aces", "csail"])
def test_improved_preset_beats_dead_reckoning_tenfold(tmp_path, name):
    # the criterion with the command's defaults (seed 0); benchmarks/bench_slam_logs.py
    # measures it over 16 seeds of the candidate generator
    res = run_log(DATA / f"{name}.log.gz", tmp_path / "out", preset="improved", write_png=False)
    assert res.slam_errors.max_position_m <= 0.1 * res.odometry_errors.max_position_m, res.summary_lines()


@needs_data
def test_run_log_beats_dead_reckoning_tenfold_on_fhw(tmp_path):
    res = run_log(DATA / "fhw.log.gz", tmp_path / "out", preset="improved")
    assert res.slam_errors.max_position_m <= 0.1 * res.odometry_errors.max_position_m, res.summary_lines()
    # outputs
    traj = read_trajectory_tsv(tmp_path / "out" / "trajectory.tsv")
    assert traj.shape == (488, 3) and np.allclose(traj, res.trajectory, atol=1e-6)
    assert (tmp_path / "out" / "trajectory.tsv").read_text().splitlines()[0] == "index\tx\ty\ttheta\tsigma_xy"
    assert np.array_equal(_rows(tmp_path / "out" / "trajectory.tsv")[:, 0], np.arange(488))
    from platoon_env.maps.ros import load_ros_map

    occ = load_ros_map(tmp_path / "out" / "map.yaml")
    assert occ.resolution_m == pytest.approx(res.config.cell_size_m) and occ.occupied.any()
    assert (tmp_path / "out" / "map.png").stat().st_size > 10_000
    assert (tmp_path / "out" / "summary.yaml").is_file()


def _parser():
    ap = argparse.ArgumentParser(prog="platoon")
    register_cli(ap.add_subparsers(dest="command"))
    return ap


@pytest.mark.parametrize("argv, message", [
    (["--cell", "abc"], "--cell must be a positive number of metres, got 'abc'"),
    (["--cell", "-0.1"], "--cell must be a positive number"),
    (["--preset", "fast"], "--preset must be one of paper, improved, full, got 'fast'"),
    (["--seed", "x"], "--seed must be a non-negative integer"),
    (["--period", "0"], "--period must be a number of seconds in (0, 3600], got '0'"),
    (["--period", "abc"], "--period must be a number of seconds"),
])
def test_cli_invalid_options_give_a_one_line_error(tmp_path, capsys, argv, message):
    log = tmp_path / "x.log"
    log.write_text("")
    args = _parser().parse_args(["slam-log", str(log), "--out", str(tmp_path / "o"), *argv])
    assert args.func(args) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_cli_missing_and_malformed_logs(tmp_path, capsys):
    args = _parser().parse_args(["slam-log", str(tmp_path / "nope.log"), "--out", str(tmp_path / "o")])
    assert args.func(args) == 2 and "no such log file" in capsys.readouterr().err
    bad = tmp_path / "bad.log"
    bad.write_text("FLASER 2 1.0\n")
    args = _parser().parse_args(["slam-log", str(bad), "--out", str(tmp_path / "o")])
    assert args.func(args) == 2
    err = capsys.readouterr().err
    assert "bad.log:1: FLASER" in err and err.count("\n") == 1


@needs_data
def test_cli_prints_the_error_summary(tmp_path, capsys):
    args = _parser().parse_args(["slam-log", str(DATA / "fhw.log.gz"), "--out", str(tmp_path / "o"),
                                 "--preset", "paper", "--cell", "0.25"])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "SLAM" in out and "dead reckoning" in out and "SLAM / dead reckoning" in out
    assert (tmp_path / "o" / "map.yaml").is_file()
    assert math.isfinite(float(out.split("= ")[-1].split()[0]))
