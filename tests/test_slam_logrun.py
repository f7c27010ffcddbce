"""run_log on a real CARMEN log (the 1/10-of-dead-reckoning criterion), trajectory comparison, CLI."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pytest

from platoon_env.slam.logrun import compare_trajectories, read_trajectory_tsv, reference_path_for, register_cli, run_log
from platoon_env.util.geometry import compose

DATA = Path("/work/shared/data")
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
    assert (tmp_path / "out" / "trajectory.tsv").read_text().splitlines()[0] == "index\tx\ty\ttheta"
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
