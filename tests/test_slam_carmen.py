"""CARMEN log and reference-pose readers."""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
import pytest

from platoon_env.slam.carmen import carmen_scan_geometry, read_carmen_log, read_reference_poses

DATA = Path("/work/shared/data")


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
    ("FLASER 2 1.0 nan 0 0 0 0 0 0 1.0 h 1.0\n", r"x\.log:2: FLASER has a NaN range reading"),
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
