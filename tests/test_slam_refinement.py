"""Beyond the paper, improved preset only: sub-cell ICP refinement against the EM's hit centroids,
and the wider recovery search after a poor match (run by the test oracle, tests/_slam_oracle.py,
which the compiled update equals bit for bit: tests/test_slam_fused.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _slam_oracle import PoseTracker, accumulate_hit_sums, add_hits, match_scan, refine_pose

from platoon_env.slam.config import SearchConfig, SlamConfig
from platoon_env.slam.envmap import EnvironmentalMap
from platoon_env.slam.measurement import build_measurement_map
from platoon_env.slam.scan import ScanGeometry, scan_points
from platoon_env.slam.synthetic import box_world, cast_scan

GEOM = ScanGeometry.uniform(541, math.radians(270.0), 30.0, mount_xy_m=(0.12, 0.0))
WORLD = np.vstack([box_world(8.0, 6.0) + np.array([0.37, 0.23, 0.37, 0.23]),  # walls off the cell lines
                   [[2.5, 4.0, 3.6, 4.9]]])  # and a slanted cabinet, so no symmetry
TRUTH = np.array([3.1, 2.7, 0.3])


def _em(cfg: SlamConfig, poses) -> EnvironmentalMap:
    em = EnvironmentalMap(cfg)
    for pose in poses:
        pts = scan_points(cast_scan(WORLD, pose, GEOM), GEOM, cfg)
        em.merge(build_measurement_map(pts, pose, cfg))
        add_hits(em, pts.hits_xy_m, pose)
    return em


def _hits(pose) -> np.ndarray:
    return scan_points(cast_scan(WORLD, pose, GEOM), GEOM).hits_xy_m


def test_hit_sums_by_hand():
    sums = np.zeros((2, 3, 3))
    pts = np.array([[0.25, 0.05], [0.05, 0.15], [0.01, 0.11]])  # robot at (0, 0, 0) ...
    accumulate_hit_sums(sums, 10, 20, pts, 2.0, 1.0, 0.0, 0.1)  # ... placed at (2, 1): global cell (10, 20) = (0, 0)
    # (2.25, 1.05) -> cell (10, 22); (2.05, 1.15) and (2.01, 1.11) -> cell (11, 20); nothing else
    assert sums[0, 2] == pytest.approx([2.25, 1.05, 1.0])
    assert sums[1, 0] == pytest.approx([4.06, 2.26, 2.0])
    assert sums.sum() == pytest.approx(2.25 + 1.05 + 1 + 4.06 + 2.26 + 2)
    # rotated by 90°: (0.25, 0.05) -> (-0.05, 0.25) from (2, 1): (1.95, 1.25) is outside the array
    sums2 = np.zeros((2, 3, 3))
    accumulate_hit_sums(sums2, 10, 20, pts[:1], 2.0, 1.0, math.pi / 2, 0.1)
    assert not sums2.any()


def test_hit_sums_are_kept_only_with_refinement_and_grow_with_the_map():
    assert EnvironmentalMap(SlamConfig()).hit_sums is None
    paper = _em(SlamConfig(), [TRUTH])
    assert paper.hit_sums is None  # add_hits is a no-op for the paper's preset
    cfg = SlamConfig.improved()
    em = _em(cfg, [TRUTH])
    sums = em.hit_sums
    assert sums.shape == em.logodds.shape + (3,)
    assert sums[..., 2].sum() == _hits(TRUTH).shape[0]
    # every counted cell's centroid lies inside that cell
    i, j = np.nonzero(sums[..., 2])
    cx, cy = sums[i, j, 0] / sums[i, j, 2], sums[i, j, 1] / sums[i, j, 2]
    assert np.all(np.floor(cx / cfg.cell_size_m) == em.col0 + j)
    assert np.all(np.floor(cy / cfg.cell_size_m) == em.row0 + i)
    before = (em.row0, em.col0, sums[..., 2].sum())
    add_hits(em, np.array([[0.0, 0.0]]), np.array([-60.0, -70.0, 0.0]))  # far outside: the map grows
    assert em.row0 < before[0] and em.col0 < before[1] and em.hit_sums.shape == em.logodds.shape + (3,)
    assert em.hit_sums[..., 2].sum() == before[2] + 1


OFFSETS = [(0.0, 0.0, 0.0), (0.04, -0.03, math.radians(0.8)), (-0.06, 0.02, math.radians(-1.2)),
           (0.03, 0.05, math.radians(2.0))]


def _errors(pose) -> tuple[float, float]:
    return float(np.hypot(*(pose[:2] - TRUTH[:2]))), abs(float(pose[2] - TRUTH[2]))


def test_refinement_is_local_and_improves_the_match():
    cfg = SlamConfig.improved()  # 0.1 m cells
    em = _em(cfg, [TRUTH, TRUTH + [0.3, 0.2, 0.0]])
    rng = np.random.default_rng(0)
    worst_lam, worst_refined = np.zeros(2), np.zeros(2)
    for offset in OFFSETS:
        start = TRUTH + np.array(offset)
        # alone, from up to half a cell and 2° away, ICP lands within 1.5 cm and 0.7° (it is a local
        # method: it has local minima there) ...
        pose, refined = refine_pose(em, _hits(TRUTH), start, cfg)
        d, a = _errors(pose)
        assert refined and d < 0.015 and a < math.radians(0.7)
        # ... after λ's candidates (what the tracker does) it lands within 1 cm and 0.2°, where λ's
        # read-out alone is off by up to 2 cm and 0.5°
        match = match_scan(em, _hits(TRUTH), start, np.array([0.3, 0.0, 0.03]), cfg, rng)
        pose, refined = refine_pose(em, _hits(TRUTH), match.pose, cfg)
        assert refined
        worst_lam = np.maximum(worst_lam, _errors(match.pose))
        worst_refined = np.maximum(worst_refined, _errors(pose))
    assert worst_refined[0] < 0.01 and worst_refined[1] < math.radians(0.2)
    assert np.all(worst_refined < worst_lam)


def test_refinement_keeps_the_pose_when_it_cannot_help():
    cfg = SlamConfig.improved()
    em = _em(cfg, [TRUTH])
    start = TRUTH + np.array([0.05, 0.0, 0.0])
    # off in the configuration
    pose, refined = refine_pose(em, _hits(TRUTH), start, cfg.replace(**{"refine.iterations": 0}))
    assert not refined and np.array_equal(pose, start)
    # returns far from any occupied cell: no pairs
    pose, refined = refine_pose(em, np.full((50, 2), 40.0), start, cfg)
    assert not refined and np.array_equal(pose, start)
    # too few pairs
    pose, refined = refine_pose(em, _hits(TRUTH)[:5], start, cfg)
    assert not refined and np.array_equal(pose, start)
    # the refined pose would move more than allowed
    pose, refined = refine_pose(em, _hits(TRUTH), start, cfg.replace(**{"refine.max_shift_cells": 0.1}))
    assert not refined and np.array_equal(pose, start)
    # an empty map
    pose, refined = refine_pose(EnvironmentalMap(cfg), _hits(TRUTH), start, cfg)
    assert not refined and np.array_equal(pose, start)


def _track(cfg: SlamConfig, slip_rad: float) -> tuple[np.ndarray, object]:
    """Turn on the spot in 10° steps with perfect odometry, then one step whose odometry misreports
    the turn by ``slip_rad``; return the last estimate's error and match."""
    poses = [TRUTH + [0.02 * k, 0.0, math.radians(10.0 * k)] for k in range(8)]
    em = _em(cfg, poses[:1])
    tracker = PoseTracker(poses[0], poses[0])
    rng = np.random.default_rng(3)
    for pose in poses[1:-1]:
        res = tracker.step(pose, _hits(pose), em, cfg, rng)
        em.merge(build_measurement_map(scan_points(cast_scan(WORLD, pose, GEOM), GEOM, cfg), tracker.pose, cfg))
        add_hits(em, _hits(pose), tracker.pose)
        assert res.accepted and not res.recovered
    odom = poses[-1] + [0.0, 0.0, slip_rad]
    res = tracker.step(odom, _hits(poses[-1]), em, cfg, rng)
    return tracker.pose - poses[-1], res


def test_recovery_search_finds_a_wheel_slip_far_outside_the_spread():
    cfg = SlamConfig.improved()
    slip = math.radians(25.0)  # the candidates' heading spread for a 10° turn is about 1.4°
    err, res = _track(cfg, slip)
    assert res.recovered and res.accepted
    assert abs(err[2]) < math.radians(1.0) and np.hypot(*err[:2]) < 0.05
    err_off, res_off = _track(cfg.replace(**{"recovery.lambda_ratio": 0.0}), slip)
    assert not res_off.recovered and abs(err_off[2]) > math.radians(5.0)


def test_recovery_search_configuration():
    cfg = SlamConfig.improved()
    wide = cfg.recovery_search
    assert isinstance(wide, SearchConfig)
    assert wide.n_candidates == cfg.search.n_candidates * cfg.recovery.candidates_factor
    assert wide.spread_theta_base_rad == pytest.approx(cfg.search.spread_theta_base_rad + cfg.recovery.spread_theta_rad)
    assert wide.spread_xy_base_m == pytest.approx(cfg.search.spread_xy_base_m + cfg.recovery.spread_xy_m)
    assert cfg.recovery_search is wide  # cached
    paper = SlamConfig()
    assert not paper.recovery.enabled and paper.refine.iterations == 0  # the paper's method
