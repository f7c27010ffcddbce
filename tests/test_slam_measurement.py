"""Eq. (1): measurement-map cell values on tiny hand-checked grids, reading classification."""

from __future__ import annotations

import math

import numpy as np
import pytest

from platoon_env.slam.config import SlamConfig
from platoon_env.slam.measurement import build_measurement_map, effective_p_add
from platoon_env.slam.scan import ScanGeometry, scan_hits, scan_points

# 1 m cells, 10 x 10 window, p_add used as is, free space exactly up to the return
CFG = SlamConfig(cell_size_m=1.0, window_cells=10).replace(
    maps={"p_add_beam_spacing_rad": 0.0, "p_add_cell_size_m": 0.0, "free_surface_cells": 0.0})
POSE = (5.5, 5.5, 0.0)  # centre of global cell (5, 5): window rows/cols 0..9


def _mm(angles, ranges, cfg=CFG, max_range=8.0, min_range=0.1, pose=POSE):
    g = ScanGeometry(np.asarray(angles, dtype=float), max_range, min_range)
    return build_measurement_map(scan_points(np.asarray(ranges, dtype=float), g, cfg), pose, cfg)


def test_window_is_centred_on_the_pose_cell():
    mm = _mm([0.0], [3.0])
    assert (mm.row0, mm.col0) == (0, 0) and mm.shape == (10, 10)
    mm2 = _mm([0.0], [3.0], pose=(-0.3, 12.7, 0.0))  # global cell (12, -1)
    assert (mm2.row0, mm2.col0) == (12 - 5, -1 - 5)


def test_single_beam_hit_free_and_unknown_cells():
    p = _mm([0.0], [3.0]).probability  # return at (8.5, 5.5): cell (row 5, col 8)
    assert p[5, 8] == pytest.approx(0.5 + 0.05)
    for col in (5, 6, 7):
        assert p[5, col] == pytest.approx(0.0001)
    others = np.ones_like(p, dtype=bool)
    others[5, 5:9] = False
    assert np.all(p[others] == 0.5)


def test_counts_add_up_and_are_capped():
    # two beams ending in the same cell: n = 2
    p = _mm([0.0, 0.05], [3.0, 3.0]).probability
    assert p[5, 8] == pytest.approx(0.5 + 2 * 0.05)
    # 15 returns in one cell: 0.5 + 0.75 capped at p_hit_max
    mm = _mm(np.linspace(-0.01, 0.01, 15), np.full(15, 3.0))
    assert mm.hits[5, 8] == 15
    assert mm.probability[5, 8] == pytest.approx(CFG.maps.p_hit_max)
    assert mm.binary[5, 8] and mm.binary.sum() == 1  # eq. (3): only the hit cell


def test_hit_overrides_free_in_the_same_scan():
    # beam 1 passes through (5, 7) to a return in (5, 8); beam 2 returns inside (5, 7)
    p = _mm([0.0, 0.0], [3.0, 2.0]).probability
    assert p[5, 7] == pytest.approx(0.55) and p[5, 8] == pytest.approx(0.55)
    assert p[5, 6] == pytest.approx(0.0001)


def test_diagonal_beam_traverses_the_right_cells():
    # from the centre of (5,5) at 45 deg, 2*sqrt(2) m: through (5,5),(6,6) corner-adjacent cells to (7,7)
    mm = _mm([math.pi / 4], [2.0 * math.sqrt(2.0) + 1e-9])
    assert mm.hits[7, 7] == 1
    assert mm.free[5, 5] and not mm.free[7, 7]
    assert mm.free.sum() >= 2


@pytest.mark.parametrize("bad", [float("nan"), -1.0, 0.0, 0.05])
def test_invalid_readings_are_ignored(bad):
    mm = _mm([0.0], [bad])
    assert mm.hits.sum() == 0 and mm.free.sum() == 0
    assert np.all(mm.probability == 0.5)


@pytest.mark.parametrize("no_return", [8.0, 9.0, float("inf")])
def test_no_return_marks_free_space_only_with_the_flag(no_return):
    mm = _mm([0.0], [no_return])
    assert mm.hits.sum() == 0
    assert mm.free[5, 5:].all()  # free up to max range, cut at the window edge
    no_free = SlamConfig(cell_size_m=1.0, window_cells=10).replace(**{"maps.free_on_no_return": False})
    off = _mm([0.0], [no_return], cfg=no_free)
    assert off.free.sum() == 0 and off.hits.sum() == 0


def test_returns_outside_the_window_are_not_hits_but_clear_free_space():
    mm = _mm([0.0], [7.0], max_range=20.0)  # return at x = 12.5, past the window (x < 10)
    assert mm.hits.sum() == 0
    assert mm.free[5, 5:].all()


def test_mount_offset_moves_the_returns():
    g = ScanGeometry(np.array([0.0]), 8.0, 0.0, mount_xy_m=(1.0, 0.0))
    mm = build_measurement_map(scan_points(np.array([2.0]), g, CFG), POSE, CFG)
    assert mm.hits[5, 8] == 1  # 5.5 + 1 + 2 = 8.5
    assert not mm.free[5, 5] and mm.free[5, 6]  # the beam starts at the sensor, in cell (5, 6)


def test_hit_cells_come_from_continuous_points():
    # a return 0.49 m past a cell boundary lands in the next cell only when the pose moves 0.02 m
    base = _mm([0.0], [3.49]).hits
    moved = _mm([0.0], [3.49], pose=(5.52, 5.5, 0.0)).hits
    assert base[5, 8] == 1 and moved[5, 9] == 1


def test_grazing_returns_do_not_clear_their_own_surface():
    # a wall along y = 6.9 seen at a grazing angle: with the incidence margin the last
    # cell/sin(alpha) metres of each ray stay unmarked, so the wall row is not cleared
    angles = np.radians(np.linspace(5.0, 20.0, 200))
    ranges = (6.9 - 5.5) / np.sin(angles)
    graze = SlamConfig(cell_size_m=0.2, window_cells=100).replace(**{"maps.free_surface_cells": 1.0})
    exact = SlamConfig(cell_size_m=0.2, window_cells=100).replace(**{"maps.free_surface_cells": 0.0})
    g = ScanGeometry(angles, 30.0, 0.0)
    wall_row = int(math.floor(6.9 / 0.2))
    mm_g = build_measurement_map(scan_points(ranges, g, graze), POSE, graze)
    mm_e = build_measurement_map(scan_points(ranges, g, exact), POSE, exact)
    r = wall_row - mm_g.row0
    cleared_g = (mm_g.free[r] & (mm_g.hits[r] == 0)).sum()
    cleared_e = (mm_e.free[r] & (mm_e.hits[r] == 0)).sum()
    assert cleared_e > 0 and cleared_g < cleared_e


def test_effective_p_add_scales_with_beam_spacing_and_cell():
    paper = SlamConfig()
    g025 = ScanGeometry.uniform(1081, math.radians(270), 30.0)
    g1 = ScanGeometry(np.radians(np.arange(-90.0, 90.0, 1.0)), 50.0)
    assert effective_p_add(paper, g025) == pytest.approx(0.05)
    assert effective_p_add(paper, g1) == pytest.approx(0.2)
    assert effective_p_add(paper.with_cell_size(0.1), g025) == pytest.approx(0.1)
    assert effective_p_add(CFG, g1) == 0.05  # references off


def test_ranges_length_is_checked():
    g = ScanGeometry(np.zeros(3), 8.0)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        scan_points(np.zeros(4), g)


def test_scan_hits_are_the_returns_of_scan_points():
    g = ScanGeometry.uniform(181, math.radians(180.0), 10.0, min_range_m=0.05, mount_xy_m=(0.1, 0.02))
    rng = np.random.default_rng(0)
    r = rng.uniform(0.0, 12.0, g.n_beams)
    r[::7] = np.nan
    r[3::11] = np.inf
    hits = scan_hits(r, g)
    np.testing.assert_array_equal(hits, scan_points(r, g, SlamConfig()).hits_xy_m)
    with pytest.raises(ValueError, match="shape"):
        scan_hits(np.ones(5), g)
