"""CARMEN log and reference-pose readers."""

from __future__ import annotations

import gzip
import math

import numpy as np
import pytest
from _data import SHARED_DATA

from platoon_env.slam.carmen import (
    CarmenLogWarning,
    carmen_scan_geometry,
    implausible_steps,
    read_carmen_log,
    read_reference_poses,
    scan_clock,
)
from platoon_env.util.geometry import compose, relative

DATA = SHARED_DATA


def _flaser(ranges, pose=(0.0, 0.0, 0.0), odom=(0.0, 0.0, 0.0), t=1.0):
    r = " ".join(str(v) for v in ranges)
    return f"FLASER {len(ranges)} {r} {' '.join(map(str, pose))} {' '.join(map(str, odom))} {t} host {t}\n"


LOG = ("# a comment\n"
       "PARAM robot_width 0.5\n"
       "ODOM 0.0 0.0 0.0 0 0 0 1.0 host 1.0\n"
       + _flaser([1.0, 2.0, 50.0, 81.91], (0.1, 0.2, 0.3), (1.0, 2.0, 0.5), 1.5)
       + "ROBOTLASER1 0 -1.57 3.14 0.0174 81.9 0.01 0 2 1.0 1.0 0 0 0 0 0 0 0 0 0 0 0 0 host 2.0\n"
       + "ODOM 0.5 0.0 0.1 0.2 0 0 2.0 host 2.0\n"
       + _flaser([3.0, 4.0, 5.0, 6.0], odom=(1.5, 2.0, 0.6), t=2.5)
       + "\n")


@pytest.mark.parametrize("gz", [False, True])
def test_reads_plain_and_gzip_logs(tmp_path, gz):
    path = tmp_path / ("x.log.gz" if gz else "x.log")
    if gz:
        with gzip.open(path, "wt") as fh:
            fh.write(LOG)
    else:
        path.write_text(LOG)
    log = read_carmen_log(path)
    assert log.n_scans == 2 and log.n_beams == 4
    np.testing.assert_array_equal(log.ranges_m[0], [1.0, 2.0, 50.0, 81.91])
    np.testing.assert_array_equal(log.laser_poses[0], [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(log.odom_poses[1], [1.5, 2.0, 0.6])
    np.testing.assert_array_equal(log.scan_times_s, [1.5, 2.5])
    assert log.odom_records.shape == (2, 7) and log.odom_records[1, 3] == 0.2


@pytest.mark.parametrize("line, message", [
    ("FLASER 3 1.0 2.0\n", r"x\.log:2: FLASER with 3 readings needs at least 12 fields"),
    ("FLASER three 1 2 3 0 0 0 0 0 0 1.0\n", r"x\.log:2: FLASER reading count 'three' is not an integer"),
    ("FLASER 0 0 0 0 0 0 0 1.0\n", r"x\.log:2: FLASER reading count must be >= 1"),
    ("FLASER 2 1.0 abc 0 0 0 0 0 0 1.0 h 1.0\n", r"x\.log:2: FLASER has a non-numeric range reading"),
    ("FLASER 2 1.0 2.0 0 0 inf 0 0 0 1.0 h 1.0\n", r"x\.log:2: FLASER has a non-finite pose value"),
    ("ODOM 1 2 3\n", r"x\.log:2: ODOM needs x y theta tv rv accel ipc_timestamp"),
    ("ODOM 1 2 x 0 0 0 1.0 h 1.0\n", r"x\.log:2: ODOM has a non-numeric field"),
])
def test_malformed_lines_name_file_line_and_problem(tmp_path, line, message):
    path = tmp_path / "x.log"
    path.write_text("# header\n" + line)
    with pytest.raises(ValueError, match=message):
        read_carmen_log(path)


def test_inconsistent_beam_counts_and_empty_logs(tmp_path):
    path = tmp_path / "x.log"
    path.write_text(_flaser([1.0, 2.0]) + _flaser([1.0, 2.0, 3.0]))
    with pytest.raises(ValueError, match=r"x\.log:2: FLASER has 3 readings, earlier scans have 2"):
        read_carmen_log(path)
    path.write_text("ODOM 0 0 0 0 0 0 1.0 h 1.0\n")
    with pytest.raises(ValueError, match="no FLASER records"):
        read_carmen_log(path)


def test_scan_clock_from_timestamps_or_the_nominal_period():
    # usable stamps: seconds since the first scan; a zero step counts as the median, a jump at most 10 x it
    clock, how = scan_clock([5.0, 6.0, 6.0, 7.0, 1e9, 1e9 + 1.0])
    assert how == "timestamps"
    np.testing.assert_allclose(clock, [0.0, 1.0, 2.0, 3.0, 13.0, 14.0])
    # a reversed clock counts forward
    np.testing.assert_allclose(scan_clock([-0.4, -0.9, -1.4])[0], [0.0, 0.5, 1.0])
    # fewer than half the steps usable: scan k at k x period
    clock, how = scan_clock(np.zeros(4), period_s=0.25)
    assert how == "nominal period 0.25 s" and clock.tolist() == [0.0, 0.25, 0.5, 0.75]
    assert scan_clock(np.zeros(3))[1] == "nominal period 0.3 s"
    for bad in (0.0, -1.0, math.nan, "x", True):
        with pytest.raises(ValueError, match="period_s must be a number of seconds"):
            scan_clock([0.0, 0.0], period_s=bad)


def test_implausible_steps_closed_form():
    xy = [[0.0, 0.0], [4.4, 0.0], [4.4, 4.6], [4.4, 4.6]]
    flag, moved, allowed = implausible_steps(xy, [0.0, 0.3, 0.6, 100.0])
    np.testing.assert_allclose(moved, [0.0, 4.4, 4.6, 0.0])
    np.testing.assert_allclose(allowed, [3.0, 4.5, 4.5, 53.0])  # 3 m + 5 m/s x min(dt, 10 s)
    assert flag.tolist() == [False, False, True, False]


def _zero_time_walk(n: int, jumps: dict[int, float]) -> tuple[str, np.ndarray]:
    """``n`` scans 1 m apart along x, every timestamp 0; odometry step k is ``jumps[k]`` metres
    instead. Returns the log text and the odometry poses."""
    steps = np.array([0.0] + [jumps.get(k, 1.0) for k in range(1, n)])
    x = np.cumsum(steps)
    text = "".join(_flaser([1.0 + 0.1 * k, 2.0], (x[k], 0.0, 0.0), (x[k], 0.0, 0.0), t=0.0) for k in range(n))
    return text, np.stack([x, np.zeros(n), np.zeros(n)], axis=1)


def test_a_log_without_timestamps_keeps_every_scan(tmp_path):
    # all timestamps 0, two real 3.2 m steps: under the bound of the nominal period (4.5 m)
    text, odom = _zero_time_walk(12, {4: 3.2, 8: 3.2})
    path = tmp_path / "x.log"
    path.write_text(text)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = read_carmen_log(path)
    assert log.n_scans == 12 and log.clock_from == "nominal period 0.3 s"
    np.testing.assert_allclose(log.scan_clock_s, 0.3 * np.arange(12))
    assert log.duration_s == pytest.approx(3.3) and not log.odometry_unknown.any()
    np.testing.assert_array_equal(log.dead_reckoning, odom)
    # with --period 0.1 the bound is 3.5 m; 5 m jumps are beyond it either way: flagged, kept
    text, odom = _zero_time_walk(12, {4: 5.0, 8: 5.0})
    path.write_text(text)
    with pytest.warns(CarmenLogWarning, match=r"every scan kept; 2 of 11 odometry steps implausible"):
        log = read_carmen_log(path, period_s=0.1)
    assert log.n_scans == 12 and np.flatnonzero(log.odometry_unknown).tolist() == [4, 8]
    assert log.reader_counts()["scans_with_unknown_odometry"] == [4, 8]
    # the dead reckoning drops the two unknown steps and keeps every other increment
    np.testing.assert_allclose(log.dead_reckoning[:, 0], [0, 1, 2, 3, 3, 4, 5, 6, 6, 7, 8, 9])


def test_dead_reckoning_continues_after_an_unknown_step_in_any_heading(tmp_path):
    rng = np.random.default_rng(3)
    inc = np.column_stack([rng.uniform(0.5, 1.0, 9), rng.normal(0, 0.1, 9), rng.normal(0, 0.3, 9)])
    odom = [np.zeros(3)]
    for d in inc:
        odom.append(compose(odom[-1], d))
    odom = np.array(odom)
    odom[5:] = compose(np.array([40.0, -30.0, 2.0]), odom[5:])  # the odometry frame jumps before scan 5
    path = tmp_path / "x.log"
    path.write_text("".join(_flaser([1.0, 2.0], tuple(p), tuple(p), t=float(k)) for k, p in enumerate(odom)))
    with pytest.warns(CarmenLogWarning):
        log = read_carmen_log(path)
    assert np.flatnonzero(log.odometry_unknown).tolist() == [5]
    dr = log.dead_reckoning
    np.testing.assert_allclose(dr[:5], odom[:5])
    np.testing.assert_allclose(dr[5], dr[4])  # no motion over the unknown step
    np.testing.assert_allclose(relative(dr[5:-1], dr[6:]), relative(odom[5:-1], odom[6:]), atol=1e-12)


def test_scan_geometry_of_the_front_laser():
    g180 = carmen_scan_geometry(180)
    assert g180.beam_angles_rad[0] == pytest.approx(-math.pi / 2)
    assert g180.beam_angles_rad[1] - g180.beam_angles_rad[0] == pytest.approx(math.radians(1.0))
    assert g180.beam_angles_rad[-1] == pytest.approx(math.radians(89.0))
    g361 = carmen_scan_geometry(361)
    assert g361.beam_angles_rad[-1] == pytest.approx(math.pi / 2)
    assert g361.beam_spacing_rad == pytest.approx(math.radians(0.5))
    assert g180.max_range_m == 50.0


def test_reference_reader(tmp_path):
    path = tmp_path / "x.gt.tsv"
    path.write_text("# index\tx\ty\ttheta\n0\t1.0\t2.0\t0.1\n1\t1.5\t2.5\t0.2\n")
    np.testing.assert_array_equal(read_reference_poses(path), [[1.0, 2.0, 0.1], [1.5, 2.5, 0.2]])
    path.write_text("0\t1.0\t2.0\t0.1\n2\t1.5\t2.5\t0.2\n")
    with pytest.raises(ValueError, match=r"x\.gt\.tsv:2: expected index 1"):
        read_reference_poses(path)
    path.write_text("0\t1.0\t2.0\n")
    with pytest.raises(ValueError, match=r"x\.gt\.tsv:1: expected 'index x y theta'"):
        read_reference_poses(path)


@pytest.mark.skipif(not DATA.is_dir(), reason="shared data sets not available")
@pytest.mark.parametrize("name, scans, beams", [("aces", 440, 180), ("csail", 406, 361), ("fhw", 488, 180)])
def test_reads_the_shared_logs(name, scans, beams):
    log = read_carmen_log(DATA / f"{name}.log.gz")
    assert log.n_scans == scans and log.n_beams == beams
    assert np.array_equal(log.odom_poses[0], [0.0, 0.0, 0.0])
    assert read_reference_poses(DATA / f"{name}.gt.tsv").shape == (scans, 3)
