"""Eqs. (2)-(5): λ by hand, the oracle's fast sums against the dense formula, candidates, matching
(the oracle's match, which the compiled update equals bit for bit: tests/test_slam_fused.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _slam_oracle import candidate_spread, match_scan, sample_candidates, score_candidates, top_k_centroid

from platoon_env.slam.config import SlamConfig
from platoon_env.slam.envmap import EnvironmentalMap
from platoon_env.slam.kernels import measurement_window
from platoon_env.slam.matching import correlation, correlation_from_sums, halton_points
from platoon_env.slam.measurement import build_measurement_map
from platoon_env.slam.scan import ScanGeometry, scan_points
from platoon_env.slam.synthetic import box_world, cast_scan, sim_geometry

GEOM_SIM = sim_geometry()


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
            b_e = em.window_probability(r0, c0, cfg.window_cells) > cfg.maps.occupied_threshold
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
    s0 = candidate_spread((0.0, 0.0, 0.0), cfg.search)
    s1 = candidate_spread((1.0, 0.0, 0.0), cfg.search)
    s2 = candidate_spread((0.0, 0.0, 0.5), cfg.search)
    assert s0 == (cfg.search.spread_xy_base_m, cfg.search.spread_theta_base_rad)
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
    cfg = SlamConfig().replace(search={"rounds": 3, "n_candidates": 60})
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
    res = match_scan(em, np.ones((cfg.search.min_valid_points - 1, 2)), pred, np.zeros(3), cfg, rng)
    assert not res.accepted and np.array_equal(res.pose, pred)
    # returns far from anything occupied: every λ equal -> no strict winner, prediction kept
    far = np.full((40, 2), 9.0)
    res = match_scan(em, far, pred, np.zeros(3), cfg, rng)
    assert np.array_equal(res.pose, pred)


# ---------------------------------------------------------------- sampling, read-out, grid offset
def test_halton_candidates_are_gaussian_draws_that_cover_evenly():
    centre = np.array([1.0, 2.0, 3.0])
    a = sample_candidates(centre, 0.1, 0.05, 50, np.random.default_rng(7), "halton")
    b = sample_candidates(centre, 0.1, 0.05, 50, np.random.default_rng(7), "halton")
    assert np.array_equal(a, b) and a.shape == (50, 3) and np.array_equal(a[0], centre)
    assert np.std(a[1:, 0]) == pytest.approx(0.1, rel=0.25)
    assert np.std(a[1:, 2]) == pytest.approx(0.05, rel=0.25)
    assert halton_points(49).shape == (49, 3) and np.all((halton_points(49) > 0) & (halton_points(49) < 1))
    # even cover: the distance from a random target to the nearest candidate is smaller on average
    rng = np.random.default_rng(0)
    gaps = {"halton": [], "gaussian": []}
    for _ in range(200):
        target = rng.standard_normal(3)
        for m in gaps:
            c = sample_candidates(np.zeros(3), 1.0, 1.0, 50, rng, m)
            gaps[m].append(np.min(np.linalg.norm(c - target, axis=1)))
    assert np.mean(gaps["halton"]) < 0.95 * np.mean(gaps["gaussian"])
    with pytest.raises(ValueError, match="sampling method"):
        sample_candidates(centre, 0.1, 0.05, 5, np.random.default_rng(0), "sobol")


def test_top_k_centroid_by_hand():
    cand = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.1], [2.0, 0.0, 3.1], [3.0, 0.0, -3.1]])
    # k = 2: candidates 1 and 2 (λ 0.7), floor = third best 0.5 -> equal weights; headings wrap
    pose, ok = top_k_centroid(cand, np.array([0.5, 0.7, 0.7, 0.1]), 2)
    assert ok and np.allclose(pose, [1.5, 0.0, 1.6])
    # k = 3: weights 0.6, 0.6, 0.4 (floor 0.1)
    pose, ok = top_k_centroid(cand, np.array([0.5, 0.7, 0.7, 0.1]), 3)
    assert ok and np.allclose(pose, [1.125, 0.0, 1.2])
    # heading mean across the ±pi seam
    pose, ok = top_k_centroid(cand, np.array([0.0, 0.0, 0.7, 0.7]), 2)
    assert ok and abs(math.remainder(pose[2] - math.pi, 2 * math.pi)) < 1e-12
    # a flat top (the k + 1 best tie) carries no information: the best candidate is kept
    pose, ok = top_k_centroid(cand, np.array([0.7, 0.7, 0.7, 0.1]), 2)
    assert not ok and np.array_equal(pose, cand[0])
    pose, ok = top_k_centroid(cand, np.full(4, 0.3), 3)
    assert not ok and np.array_equal(pose, cand[0])
    # unscored candidates (-inf) are ignored
    pose, ok = top_k_centroid(cand, np.array([0.5, 0.7, 0.7, -np.inf]), 3)
    assert ok and np.allclose(pose, [1.5, 0.0, 1.6])


def test_argmax_readout_returns_a_candidate():
    cfg = SlamConfig().replace(search={"readout": "argmax", "rounds": 1})
    truth = np.array([3.1, 2.7, 0.3])
    em = _room_em(cfg, truth)
    hits = scan_points(cast_scan(ROOM, truth, GEOM), GEOM, cfg).hits_xy_m
    pred = truth + np.array([0.03, -0.02, 0.01])
    res = match_scan(em, hits, pred, np.array([0.05, 0.0, 0.0]), cfg, np.random.default_rng(3))
    cand = sample_candidates(pred, *candidate_spread(np.array([0.05, 0.0, 0.0]), cfg.search),
                             cfg.search.n_candidates, np.random.default_rng(3), "halton")
    assert np.min(np.linalg.norm(cand - res.pose, axis=1)) < 1e-12
    lam = score_candidates(em, hits, cand, cfg).lam
    assert res.lam == pytest.approx(lam.max())


@pytest.mark.parametrize("shift, truth_is_max", [(0.0, False), (0.125, True)])
def test_a_wall_on_a_cell_boundary_makes_the_true_pose_lose(shift, truth_is_max):
    # A room with walls on whole metres, i.e. on 0.2 m cell boundaries unless shifted: range noise
    # splits each wall's returns between two cells, which inflates Σb_M exactly at the true pose, so
    # a slightly rotated pose scores higher. Off the boundaries (SlamConfig.grid_offset_m shifts
    # the grid the same way) the true pose is the maximum of λ.
    cfg = SlamConfig()
    room = box_world(12.0, 4.0) + shift
    truth = np.array([4.0 + shift, 2.0 + shift, 0.0])
    rng = np.random.default_rng(1)
    em = EnvironmentalMap(cfg)
    for _ in range(3):
        em.merge(build_measurement_map(scan_points(cast_scan(room, truth, GEOM_SIM, rng, 0.01), GEOM_SIM, cfg),
                                       truth, cfg))
    hits = scan_points(cast_scan(room, truth, GEOM_SIM, rng, 0.01), GEOM_SIM, cfg).hits_xy_m
    cand = np.repeat(truth[None], 21, axis=0)
    cand[:, 2] += np.radians(np.linspace(-2.0, 2.0, 21))
    lam = score_candidates(em, hits, cand, cfg).lam
    if truth_is_max:
        assert lam[10] == pytest.approx(lam.max())
    else:
        assert lam[10] < lam.max() - 0.01
