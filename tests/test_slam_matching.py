"""Eqs. (2)-(5): λ by hand, the fast sums against the dense formula, candidates, matching."""

from __future__ import annotations

import math

import numpy as np
import pytest

from platoon_env.slam.config import SlamConfig
from platoon_env.slam.envmap import EnvironmentalMap
from platoon_env.slam.kernels import measurement_window
from platoon_env.slam.matching import (
    candidate_spread,
    correlation,
    correlation_from_sums,
    match_scan,
    sample_candidates,
    score_candidates,
)
from platoon_env.slam.measurement import build_measurement_map
from platoon_env.slam.scan import ScanGeometry, scan_points
from platoon_env.slam.synthetic import box_world, cast_scan


def test_lambda_by_hand_on_four_cells():
    # b_M = [1,0,0,0], b_E = [1,1,0,0]: b̄ = 3/8; num = 28/64, Σ(bM-b̄)² = 52/64, Σ(bE-b̄)² = 68/64
    b_m = np.array([[1, 0], [0, 0]])
    b_e = np.array([[1, 1], [0, 0]])
    expected = 28.0 / math.sqrt(52.0 * 68.0)
    assert correlation(b_m, b_e) == pytest.approx(expected, rel=1e-12)
    assert correlation_from_sums(1, 2, 1, 4) == pytest.approx(expected, rel=1e-12)


def test_lambda_identical_maps_and_disjoint_maps():
    b = np.zeros((10, 10), dtype=bool)
    b[3, :] = True
    assert correlation(b, b) == pytest.approx(1.0)
    other = np.zeros_like(b)
    other[7, :] = True
    # disjoint rows of 10 cells in N=100: b̄ = 0.1, num = 0 - 0.1*20 + 100*0.01 = -1, var = 10*0.8 + 1 = 9
    assert correlation(b, other) == pytest.approx(-1.0 / 9.0)
    assert correlation_from_sums(10, 10, 0, 100) == pytest.approx(-1.0 / 9.0)


@pytest.mark.parametrize("s_m, s_e, n", [(0, 0, 100), (100, 100, 100)])
def test_degenerate_windows_give_zero(s_m, s_e, n):
    assert correlation_from_sums(s_m, s_e, min(s_m, s_e), n) == 0.0
    full = np.full((10, 10), s_m == n)
    assert correlation(full, full) == 0.0


def _random_em(rng, cfg, shape=(160, 170), origin=(-30, -40)):
    em = EnvironmentalMap(cfg)
    em.ensure(origin[0], origin[1], shape[0], shape[1])
    lo = em.logodds
    lo[...] = rng.choice([-5.0, 0.0, 1.0, 3.0, 5.0], size=lo.shape, p=[0.4, 0.2, 0.1, 0.15, 0.15])
    return em


def test_fast_lambda_equals_dense_formula_on_random_grids():
    rng = np.random.default_rng(123)
    for case in range(25):
        cfg = SlamConfig(cell_size_m=float(rng.choice([0.1, 0.2, 0.25])), window_cells=int(rng.choice([20, 41, 60])))
        em = _random_em(rng, cfg)
        n_pts = int(rng.integers(1, 400))
        pts = rng.normal(0.0, 0.3 * cfg.window_m, size=(n_pts, 2))
        centre = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-np.pi, np.pi)])
        cand = sample_candidates(centre, 0.5, 0.3, 8, rng)
        fast = score_candidates(em, pts, cand, cfg)
        for k in range(cand.shape[0]):
            x, y, th = cand[k]
            r0, c0, hits, _ = measurement_window(x, y, th, pts, np.ones(n_pts, dtype=np.bool_),
                                                 np.zeros(n_pts), 0.0, 0.0, cfg.cell_size_m, cfg.window_cells)
            b_m = hits > 0
            b_e = em.window_probability(r0, c0, cfg.window_cells) > cfg.occupied_threshold
            assert fast.s_m[k] == b_m.sum() and fast.s_e[k] == b_e.sum() and fast.s_me[k] == (b_m & b_e).sum()
            assert fast.lam[k] == pytest.approx(correlation(b_m, b_e), abs=1e-12), (case, k)


def test_score_on_an_empty_em_is_finite_and_not_positive():
    cfg = SlamConfig()
    em = EnvironmentalMap(cfg)
    s = score_candidates(em, np.array([[1.0, 0.0], [2.0, 0.5]]), np.zeros((3, 3)), cfg)
    assert np.all(np.isfinite(s.lam)) and np.all(s.lam <= 0.0) and np.all(s.s_e == 0)
    s0 = score_candidates(em, np.zeros((0, 2)), np.zeros((2, 3)), cfg)  # nothing at all: degenerate
    assert np.all(s0.lam == 0.0)


def test_candidates_include_the_prediction_and_use_the_given_generator():
    state = np.random.get_state()
    c1 = sample_candidates(np.array([1.0, 2.0, 3.0]), 0.1, 0.05, 50, np.random.default_rng(7))
    c2 = sample_candidates(np.array([1.0, 2.0, 3.0]), 0.1, 0.05, 50, np.random.default_rng(7))
    assert np.array_equal(c1, c2) and c1.shape == (50, 3)
    assert np.array_equal(c1[0], [1.0, 2.0, 3.0])
    assert np.std(c1[1:, 0]) == pytest.approx(0.1, rel=0.4)
    assert np.random.get_state()[1].tolist() == state[1].tolist()  # global RNG untouched


def test_spread_grows_with_the_odometry_increment():
    cfg = SlamConfig()
    s0 = candidate_spread((0.0, 0.0, 0.0), cfg)
    s1 = candidate_spread((1.0, 0.0, 0.0), cfg)
    s2 = candidate_spread((0.0, 0.0, 0.5), cfg)
    assert s0 == (cfg.spread_xy_base_m, cfg.spread_theta_base_rad)
    assert s1[0] > s0[0] and s1[1] > s0[1] and s2[1] > s0[1]


ROOM = box_world(8.0, 6.0) + np.array([0.37, 0.23, 0.37, 0.23])  # walls off the cell boundaries
GEOM = ScanGeometry.uniform(541, math.radians(270.0), 30.0, mount_xy_m=(0.12, 0.0))


def _room_em(cfg, pose):
    em = EnvironmentalMap(cfg)
    pts = scan_points(cast_scan(ROOM, pose, GEOM), GEOM, cfg)
    for _ in range(3):
        em.merge(build_measurement_map(pts, pose, cfg))
    return em


def test_match_recovers_a_perturbed_pose():
    cfg = SlamConfig(rounds=3, n_candidates=60)
    truth = np.array([3.1, 2.7, 0.3])
    em = _room_em(cfg, truth)
    hits = scan_points(cast_scan(ROOM, truth, GEOM), GEOM, cfg).hits_xy_m
    pred = truth + np.array([0.12, -0.08, math.radians(2.0)])
    res = match_scan(em, hits, pred, np.array([0.5, 0.0, 0.1]), cfg, np.random.default_rng(0))
    assert res.accepted and res.lam > res.lam_prediction
    # λ is flat within about half a 0.2 m cell around the truth: that is the resolution
    assert np.hypot(*(res.pose[:2] - truth[:2])) < 0.11
    assert abs(res.pose[2] - truth[2]) < math.radians(1.0)


def test_match_keeps_the_prediction_when_uninformative():
    cfg = SlamConfig()
    pred = np.array([1.0, 1.0, 0.2])
    rng = np.random.default_rng(0)
    # empty EM
    res = match_scan(EnvironmentalMap(cfg), np.ones((50, 2)), pred, np.zeros(3), cfg, rng)
    assert not res.accepted and np.array_equal(res.pose, pred)
    # too few returns
    em = _room_em(cfg, np.array([3.0, 3.0, 0.0]))
    res = match_scan(em, np.ones((cfg.min_valid_points - 1, 2)), pred, np.zeros(3), cfg, rng)
    assert not res.accepted and np.array_equal(res.pose, pred)
    # returns far from anything occupied: every λ equal -> no strict winner, prediction kept
    far = np.full((40, 2), 9.0)
    res = match_scan(em, far, pred, np.zeros(3), cfg, rng)
    assert np.array_equal(res.pose, pred)
