"""Implausible inputs are handled early, naming what is wrong: CARMEN log values (repaired with a
warning and a count, or a one-line error) and config values that would exhaust memory or time."""

from __future__ import annotations

import gzip
import math
import warnings

import numpy as np
import pytest
from _data import SHARED_DATA

from platoon_env.config import EnvConfig, LaserSpec, ObservationConfig, PathConfig
from platoon_env.config._validate import ConfigError
from platoon_env.slam.carmen import CARMEN_JUMP_FLOOR_M, CARMEN_MAX_SPEED_MPS, CarmenLogWarning, read_carmen_log
from platoon_env.slam.config import RecoveryConfig, SearchConfig, SlamConfig

DATA = SHARED_DATA
LOGS = sorted(DATA.glob("*.log.gz")) if DATA.is_dir() else []


def _flaser(ranges, odom=(0.0, 0.0, 0.0), t=1.0, pose=None):
    pose = odom if pose is None else pose
    r = " ".join(str(v) for v in ranges)
    return f"FLASER {len(ranges)} {r} {' '.join(map(str, pose))} {' '.join(map(str, odom))} {t} host {t}\n"


def _walk(n=20, step_m=0.5, dt_s=0.5, corrupt=None):
    """A log of ``n`` scans driving along x; ``corrupt``: {index: odom x} to overwrite."""
    lines = []
    for k in range(n):
        x = (corrupt or {}).get(k, k * step_m)
        lines.append(_flaser([1.0, 2.0, 3.0], (x, 0.0, 0.0), t=100.0 + k * dt_s))
        lines.append(f"ODOM {x} 0.0 0.0 0.5 0 0 {100.0 + k * dt_s} host 0\n")
    return "".join(lines)


# ---------------------------------------------------------------------- CARMEN reader
@pytest.mark.parametrize("bad_x", [1e4, 1e6, -3e3])
def test_one_corrupt_odometry_value_is_flagged_with_a_warning(tmp_path, bad_x):
    path = tmp_path / "x.log"
    text = _walk()
    lines = text.splitlines(True)
    lines[10] = _flaser([1.0, 2.0, 3.0], (bad_x, 0.0, 0.0), t=102.5)  # scan 5
    lines[13] = f"ODOM {bad_x} 0.0 0.0 0.5 0 0 103.0 host 0\n"  # odometry record 6
    path.write_text("".join(lines))
    with pytest.warns(CarmenLogWarning, match=r"every scan kept; 2 of 19 odometry steps implausible .* 2 of 19 "
                                              r"ODOM steps implausible") as rec:
        log = read_carmen_log(path)
    assert len(rec) == 1 and "line 11" in str(rec[0].message)
    assert log.n_scans == 20 and len(log.odom_records) == 20
    assert np.flatnonzero(log.odometry_unknown).tolist() == [5, 6]  # the steps into and out of scan 5
    assert np.flatnonzero(log.odom_record_jumps).tolist() == [6, 7]
    assert [n for n, _ in log.notes] == [11, 11, 13, 13, 14, 16]  # odometry and laser pose of scans 5, 6
    assert np.abs(log.dead_reckoning[:, 0]).max() <= 9.5  # the map stays the size of the walk


def test_the_bound_follows_the_timestamps_and_has_a_floor(tmp_path):
    path = tmp_path / "x.log"
    # 7.9 m in 1 s: under 5 m/s x 1 s + 3 m
    path.write_text(_flaser([1.0], (0.0, 0.0, 0.0), t=1.0) + _flaser([1.0], (7.9, 0.0, 0.0), t=2.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert not read_carmen_log(path).odometry_unknown.any()
    # no usable timestamps: a scan every 0.3 s (nominal period), so 5 m/s x 0.3 s + 3 m = 4.5 m
    path.write_text(_flaser([1.0], (0.0, 0.0, 0.0), t=1.0) + _flaser([1.0], (7.9, 0.0, 0.0), t=1.0))
    with pytest.warns(CarmenLogWarning, match=f"more than the 4.5 m .*{CARMEN_JUMP_FLOOR_M:g} m"):
        log = read_carmen_log(path)
    assert log.n_scans == 2 and log.odometry_unknown.tolist() == [False, True]
    # a corrupt (wrapped) timestamp does not open the bound: at most 10 s are counted
    path.write_text(_flaser([1.0], (0.0, 0.0, 0.0), t=1.0) + _flaser([1.0], (100.0, 0.0, 0.0), t=4.3e9))
    with pytest.warns(CarmenLogWarning, match=f"{CARMEN_MAX_SPEED_MPS:g} m/s"):
        assert read_carmen_log(path).odometry_unknown.tolist() == [False, True]


def test_the_laser_pose_is_checked_too(tmp_path):
    path = tmp_path / "x.log"
    path.write_text(_flaser([1.0], t=1.0) + _flaser([1.0], (0.1, 0, 0), t=1.1, pose=(1e5, 0.0, 0.0))
                    + _flaser([1.0], (0.2, 0, 0), t=1.2))
    with pytest.warns(CarmenLogWarning, match="2 of 2 laser-pose steps implausible"):
        log = read_carmen_log(path)
    assert log.n_scans == 3 and log.laser_pose_jumps.tolist() == [False, True, True]
    assert not log.odometry_unknown.any()  # the SLAM uses the odometry only


def test_negative_and_non_finite_readings_are_cleaned_per_beam(tmp_path):
    path = tmp_path / "x.log"
    path.write_text(_flaser([1.0, 2.0]) + _flaser([1.0, -0.5]) + _flaser([1.0, 3.0]) + _flaser(["nan", "inf"]))
    with pytest.warns(CarmenLogWarning, match=r"3 readings of 2 scans not finite or negative .* line 2: FLASER "
                                              r"has 1 readings"):
        log = read_carmen_log(path)
    np.testing.assert_array_equal(log.ranges_m, [[1.0, 2.0], [1.0, np.nan], [1.0, 3.0], [np.nan, np.nan]])
    assert log.cleaned_readings.tolist() == [0, 1, 0, 2]


def test_an_odometry_reset_is_one_unknown_step(tmp_path):
    path = tmp_path / "x.log"
    n = 25
    path.write_text(_walk(n, corrupt={k: 1e4 + 0.5 * k for k in range(3, n)}))  # the odometry jumps by 1e4 m
    with pytest.warns(CarmenLogWarning, match="1 of 24 odometry steps implausible"):
        log = read_carmen_log(path)
    assert log.n_scans == n and np.flatnonzero(log.odometry_unknown).tolist() == [3]
    # the steps after the reset keep their own increments: the walk, less the one unknown step
    np.testing.assert_allclose(log.dead_reckoning[:, 0], np.r_[0.5 * np.arange(3), 0.5 * np.arange(2, n - 1)])


def test_structural_errors_are_still_errors(tmp_path):
    path = tmp_path / "x.log"
    path.write_text(_flaser([1.0]) + "FLASER 1 1.0 0 0 inf 0 0 0 1.0 h 1.0\n")
    with pytest.raises(ValueError, match=r"x\.log:2: FLASER has a non-finite pose value"):
        read_carmen_log(path)


@pytest.mark.parametrize("damage", ["truncate", "corrupt", "not_gzip"])
def test_truncated_or_corrupt_gzip_is_a_one_line_error(tmp_path, damage):
    data = gzip.compress(_walk(400).encode())
    if damage == "truncate":
        data = data[: len(data) // 2]
    elif damage == "corrupt":
        data = data[:40] + bytes(200) + data[240:]
    else:
        data = b"this is not gzip" * 10
    path = tmp_path / "x.log.gz"
    path.write_bytes(data)
    with pytest.raises(ValueError, match=r"x\.log\.gz: truncated or corrupt gzip file") as exc:
        read_carmen_log(path)
    assert "\n" not in str(exc.value)


@pytest.mark.skipif(not LOGS, reason="shared data sets not available")
@pytest.mark.parametrize("path", LOGS, ids=[p.name for p in LOGS])
def test_nothing_of_the_shared_logs_is_repaired(path):
    with warnings.catch_warnings():
        warnings.simplefilter("error", CarmenLogWarning)
        log = read_carmen_log(path)
    assert log.notes == () and not log.odometry_unknown.any()
    assert len(log.odom_records) == log.n_scans


# ---------------------------------------------------------------------- config bounds
@pytest.mark.parametrize("make, field, value", [
    (lambda: SlamConfig(cell_size_m=1e-4), "SlamConfig.cell_size_m", "0.0001"),
    (lambda: SlamConfig(cell_size_m=50.0), "SlamConfig.cell_size_m", "50.0"),
    (lambda: SlamConfig().with_cell_size(1e-4), "SlamConfig.cell_size_m", "0.0001"),
    (lambda: SlamConfig(window_cells=100_000), "SlamConfig.window_cells", "100000"),
    (lambda: SearchConfig(n_candidates=10**9), "SlamConfig.search.n_candidates", "1000000000"),
    (lambda: SearchConfig(rounds=1000), "SlamConfig.search.rounds", "1000"),
    (lambda: SearchConfig(spread_xy_base_m=1e9), "SlamConfig.search.spread_xy_base_m", "1000000000.0"),
    (lambda: SearchConfig(spread_xy_per_m=1e9), "SlamConfig.search.spread_xy_per_m", "1000000000.0"),
    (lambda: SearchConfig(spread_theta_base_rad=1e9), "SlamConfig.search.spread_theta_base_rad", "1000000000.0"),
    (lambda: RecoveryConfig(spread_xy_m=1e9), "SlamConfig.recovery.spread_xy_m", "1000000000.0"),
    (lambda: SlamConfig(em_margin_cells=10**6), "SlamConfig.em_margin_cells", "1000000"),
    (lambda: SlamConfig().replace(**{"refine.search_cells": 1000}), "SlamConfig.refine.search_cells", "1000"),
    (lambda: SlamConfig().replace(**{"search.n_candidates": 50_000}),
     "recovery.candidates_factor x search.n_candidates", "4 x 50000"),
    (lambda: SlamConfig().replace(**{"search.spread_xy_base_m": 8.0, "recovery.spread_xy_m": 5.0}),
     "search.spread_xy_base_m + recovery.spread_xy_m", "8.0 + 5.0"),
    (lambda: PathConfig(sample_spacing_m=1e-9), "PathConfig.sample_spacing_m", "1e-09"),
    (lambda: PathConfig(knot_spacing_m=0.01, sample_spacing_m=1e-6), "PathConfig.sample_spacing_m", "1e-06"),
    (lambda: PathConfig(knot_spacing_m=1e4), "PathConfig.knot_spacing_m", "10000.0"),
    (lambda: LaserSpec(n_beams=10**7), "LaserSpec.n_beams", "10000000"),
    (lambda: LaserSpec(max_range_m=1e9), "LaserSpec.max_range_m", "1000000000.0"),
    (lambda: ObservationConfig(lookahead_points=10**6), "ObservationConfig.lookahead_points", "1000000"),
    (lambda: EnvConfig(max_cycles=10**9), "EnvConfig.max_cycles", "1000000000"),
    (lambda: EnvConfig(control_period_s=1e-6, scan_period_s=3e-6), "EnvConfig.control_period_s", "1e-06"),
    (lambda: EnvConfig(physics_substeps=10**6), "EnvConfig.physics_substeps", "1000000"),
])
def test_values_that_would_exhaust_memory_or_time_are_refused(make, field, value):
    with pytest.raises(ConfigError) as exc:
        make()
    msg = str(exc.value)
    assert field in msg and value in msg and ("<=" in msg or ">=" in msg or " in [" in msg), msg


def test_the_bounds_leave_the_presets_and_their_recovery_search_alone():
    for cfg in (SlamConfig.paper(), SlamConfig.improved(), SlamConfig.improved().with_cell_size(0.05)):
        assert cfg.recovery_search.n_candidates <= 100_000
    # the largest values the bounds allow still run (fast): one scan each
    from platoon_env.slam.estimators import ScanMatcherSLAM
    from platoon_env.slam.scan import ScanGeometry

    geom = ScanGeometry(np.linspace(-math.pi / 2, math.pi / 2, 181), 30.0, 0.0)
    ranges = np.full(181, 5.0)
    # (with the guard, on by default, its wide search adds recovery.spread_xy_m to the base spread)
    wide = 10.0 - SlamConfig().recovery.spread_xy_m
    largest = {"spread_xy_per_m": 2.0, "spread_xy_per_rad": 5.0}
    for cfg in (SlamConfig().replace(search={"spread_xy_base_m": 10.0, **largest}, **{"guard.enabled": False}),
                SlamConfig().replace(search={"spread_xy_base_m": wide, **largest}),
                SlamConfig().replace(window_cells=2000)):
        slam = ScanMatcherSLAM(cfg, geom, rng=np.random.default_rng(0))
        slam.reset(np.zeros(3))
        slam.update(ranges, np.zeros(3))
        slam.update(ranges, np.array([0.5, 0.0, 0.1]))
