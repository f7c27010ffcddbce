"""The one-call-per-update kernel (platoon_env.slam.fused): its exact scalar helpers, bit-for-bit
parity with the test oracle (tests/_slam_oracle.py) over many configurations, scratch-counter
wrap-around, EM changes made from Python, and concurrent updates of two followers in two threads."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from _slam_oracle import FollowerOracle, ScanMatcherOracle, top_k_centroid
from numba import njit
from scipy.special import ndtri

from platoon_env.slam import fused
from platoon_env.slam._se2 import wrap
from platoon_env.slam.config import SlamConfig, preset
from platoon_env.slam.estimators import FollowerSLAM, ScanMatcherSLAM
from platoon_env.slam.fused import exact, search
from platoon_env.slam.measurement import build_measurement_map
from platoon_env.slam.scan import scan_points
from platoon_env.slam.synthetic import cast_scan, corridor_loop_world, loop_trajectory, noisy_odometry, sim_geometry

GEOM = sim_geometry()


# ---------------------------------------------------------------- exact scalar helpers
@njit(cache=True)
def _wrap_all(a):
    out = np.empty_like(a)
    for i in range(a.shape[0]):
        out[i] = exact.wrap(a[i])
    return out


@njit(cache=True)
def _hypot_all(a, b):
    out = np.empty_like(a)
    for i in range(a.shape[0]):
        out[i] = exact.py_hypot(a[i], b[i])
    return out


@njit(cache=True)
def _ndtri_all(fn, u):
    out = np.empty_like(u)
    for i in range(u.shape[0]):
        out[i] = exact.call_double_of_double(fn, u[i])
    return out


@njit(cache=True)
def _draws(fn, state, n):
    out = np.empty(n)
    for i in range(n):
        out[i] = exact.call_double_of_ptr(fn, state)
    return out


def test_wrap_is_the_python_wrap_bit_for_bit():
    rng = np.random.default_rng(0)
    a = np.concatenate([rng.normal(0.0, s, 20000) for s in (1e-6, 0.5, 3.0, 10.0, 1e4)])
    pi = math.pi
    a = np.concatenate([a, [0.0, -0.0, pi, -pi, 2 * pi, -2 * pi, 3 * pi, -3 * pi, 5 * pi, np.nextafter(pi, 4),
                            np.nextafter(-pi, -4), 1e-300, -1e-300, 7.0, -7.0]])
    assert np.array_equal(_wrap_all(a), np.array([wrap(float(v)) for v in a]))


def test_hypot_is_cpythons_bit_for_bit():
    # numba's math.hypot (the C library's) differs from CPython's in about one pair in 170
    rng = np.random.default_rng(1)
    a = np.concatenate([rng.normal(0.0, s, 50000) for s in (1e-3, 0.05, 1.0, 100.0)])
    b = np.concatenate([rng.normal(0.0, s, 50000) for s in (1e-3, 0.05, 1.0, 100.0)])
    a[:100] = 0.0
    b[100:200] = 0.0
    assert np.array_equal(_hypot_all(a, b), np.array([math.hypot(x, y) for x, y in zip(a.tolist(), b.tolist())]))


def test_ndtri_by_address_is_scipys():
    u = np.concatenate([np.random.default_rng(2).random(100000), [1e-12, 1.0 - 1e-12, 0.5, 1e-300]])
    assert np.array_equal(_ndtri_all(fused.NDTRI_ADDRESS, u), ndtri(u))


@pytest.mark.parametrize("bitgen", [np.random.PCG64, np.random.MT19937, np.random.Philox, np.random.SFC64])
def test_bit_generator_draws_are_generator_random(bitgen):
    a, b = np.random.Generator(bitgen(5)), np.random.Generator(bitgen(5))
    fn, state = fused.rng_addresses(b)
    assert np.array_equal(_draws(fn, state, 1000), a.random(1000))
    assert np.array_equal(a.random(7), b.random(7))  # and the generator continues in step


# ---------------------------------------------------------------- parity with the oracle
def _scenario(n, seed=0, off=0.0):
    world = corridor_loop_world() + off
    rng = np.random.default_rng(seed)
    path = loop_trajectory(0.045, 0.2) + np.array([off, off, 0.0])
    gap = int(round(1.5 / 0.045))
    lead, fol = path[gap:gap + n], path[:n]
    lodo = noisy_odometry(lead, rng, 0.02, 0.03, 0.01, 0.002, -0.03)
    fodo = noisy_odometry(fol, rng, 0.02, 0.03, 0.01, -0.002, 0.02)
    ls = [cast_scan(world, p, GEOM, rng, 0.01) for p in lead]
    fs = [cast_scan(world, p, GEOM, rng, 0.01) for p in fol]
    return lead, fol, lodo, fodo, ls, fs


def _outputs(res):
    out = [res.leader_pose, res.own_pose]
    for m in (res.leader_match, res.own_match):
        if m is not None:
            out += [m.pose, m.prediction, [m.lam, m.lam_prediction, m.accepted, m.n_points, m.n_scored, m.recovered,
                                           m.refined]]
    return np.concatenate([np.asarray(v, dtype=np.float64).ravel() for v in out])


def _run_follower(cfg, scen, seed, oracle, lost=()):
    lead, fol, lodo, fodo, ls, fs = scen
    f = (FollowerOracle if oracle else FollowerSLAM)(cfg, GEOM, rng=np.random.default_rng(seed))
    f.reset(fol[0], lead[0])
    rows = []
    for k in range(len(ls)):
        gone = k in lost
        res = f.update(None if gone else ls[k], None if gone else lodo[k], fs[k], fodo[k])
        em = f.env_map
        rows.append((_outputs(res), em.row0, em.col0, em.logodds.copy(),
                     None if em.hit_sums is None else em.hit_sums.copy()))
    return rows, f


def _assert_same_runs(a, b):
    for k, (x, y) in enumerate(zip(a, b)):
        assert np.array_equal(x[0], y[0]), f"update {k}: outputs differ"
        assert (x[1], x[2]) == (y[1], y[2]) and np.array_equal(x[3], y[3]), f"update {k}: EM differs"
        assert (x[4] is None) == (y[4] is None) and (x[4] is None or np.array_equal(x[4], y[4])), \
            f"update {k}: hit sums differ"


#: the oracle has neither the guard nor the own-scan seeding: compared with them off
_OFF = {"guard.enabled": False, "seed_own_scan": False}
_BASE = SlamConfig().replace(**_OFF)
CONFIGS = {
    "paper": _BASE,
    "improved": SlamConfig.improved().replace(**_OFF),
    "recovery_often": _BASE.replace(recovery={"lambda_ratio": 0.97, "min_history": 2, "history": 3,
                                              "candidates_factor": 2}),
    "refine_paper_cells": _BASE.replace(refine={"iterations": 6, "search_cells": 1, "min_pairs": 5}),
    "argmax_3_rounds": _BASE.replace(search={"readout": "argmax", "rounds": 3, "n_candidates": 20}),
    "readout_k2_small_window": _BASE.replace(window_cells=37, em_margin_cells=3, search={"readout_k": 2}),
    "range_and_known": _BASE.replace(search={"match_range_m": 6.0, "match_known_only": True, "min_valid_points": 30}),
    "aligned_no_free": _BASE.replace(align_grid=True, maps={"free_on_no_return": False, "free_margin_m": 0.1,
                                                            "free_surface_cells": 0.0}),
    "one_candidate": _BASE.replace(**{"search.n_candidates": 1}),
    "coarse_cells": _BASE.replace(cell_size_m=0.3, window_cells=65, grid_offset_m=0.0, **{"maps.p_add": 0.2}),
}


@pytest.mark.parametrize("name", list(CONFIGS))
def test_fused_follower_equals_the_oracle(name):
    cfg = CONFIGS[name]
    scen = _scenario(70, seed=3, off=cfg.grid_offset_m)
    lost = {5, 17, 18, 40}
    a, fa = _run_follower(cfg, scen, 11, oracle=True, lost=lost)
    b, fb = _run_follower(cfg, scen, 11, oracle=False, lost=lost)
    _assert_same_runs(a, b)
    assert np.array_equal(fa.leader_track, fb.leader_track)
    # the same draws from the generator: its state afterwards is the same
    assert fa._rng.bit_generator.state == fb._rng.bit_generator.state


@pytest.mark.parametrize("name", ["paper", "improved", "aligned_no_free"])
def test_fused_scan_matcher_equals_the_oracle(name):
    cfg = CONFIGS[name]
    lead, _, lodo, _, ls, _ = _scenario(60, seed=4, off=cfg.grid_offset_m)
    runs = []
    for oracle in (True, False):
        s = (ScanMatcherOracle if oracle else ScanMatcherSLAM)(cfg, GEOM, rng=np.random.default_rng(2))
        s.reset(lead[0])
        rows = []
        for r, o in zip(ls, lodo):
            step = s.update(r, o)
            m = step.match
            rows.append(np.concatenate([step.pose] + ([] if m is None else [
                m.pose, m.prediction, [m.lam, m.lam_prediction, m.accepted, m.n_points, m.n_scored, m.recovered,
                                       m.refined]])))
        runs.append((rows, s.env_map.logodds.copy(), s.pose))
    assert all(np.array_equal(x, y) for x, y in zip(runs[0][0], runs[1][0]))
    assert np.array_equal(runs[0][1], runs[1][1]) and np.array_equal(runs[0][2], runs[1][2])


def test_scratch_counters_wrapping_around_change_nothing():
    cfg = SlamConfig.improved().replace(**_OFF)
    scen = _scenario(30, seed=5, off=cfg.grid_offset_m)
    a, _ = _run_follower(cfg, scen, 1, oracle=False)
    lead, fol, lodo, fodo, ls, fs = scen
    f = FollowerSLAM(cfg, GEOM, rng=np.random.default_rng(1))
    f.reset(fol[0], lead[0])
    b = []
    for k in range(len(ls)):
        if k == 5:
            f._core.counters["tag"] = fused.TAG_BORDER - 400  # the tags wrap within a few rounds ...
            f._core.counters["stamp"] = 2**31 - 5  # ... the free-cell stamps within a few merges
        res = f.update(ls[k], lodo[k], fs[k], fodo[k])
        em = f.env_map
        b.append((_outputs(res), em.row0, em.col0, em.logodds.copy(), em.hit_sums.copy()))
    assert f._core.counters["tag"][0] < fused.TAG_BORDER - 400 and f._core.counters["stamp"][0] < 100
    _assert_same_runs(a, b)


def test_em_changed_from_python_is_seen_by_the_kernel():
    # merging a scan by hand between updates (EnvironmentalMap.merge) must reach the bitmap of
    # occupied cells the kernel keeps: same results as the oracle doing the same
    cfg = _BASE
    lead, fol, lodo, fodo, ls, fs = _scenario(20, seed=6, off=cfg.grid_offset_m)
    runs = []
    for oracle in (True, False):
        f = (FollowerOracle if oracle else FollowerSLAM)(cfg, GEOM, rng=np.random.default_rng(3))
        f.reset(fol[0], lead[0])
        outs = []
        for k in range(len(ls)):
            if k == 10:  # a phantom wall 1 m ahead of the follower, seen three times
                pts = scan_points(np.full(GEOM.n_beams, 1.0), GEOM, cfg)
                for _ in range(3):
                    f.env_map.merge(build_measurement_map(pts, f.grid_frame.to_grid(f.own_pose), cfg))
            outs.append(_outputs(f.update(ls[k], lodo[k], fs[k], fodo[k])))
        runs.append((outs, f.env_map.logodds.copy()))
    assert all(np.array_equal(x, y) for x, y in zip(runs[0][0], runs[1][0]))
    assert np.array_equal(runs[0][1], runs[1][1])


# ---------------------------------------------------------------- threads
def test_the_kernel_releases_the_gil():
    assert fused.slam_update.targetoptions.get("nogil") is True


@pytest.mark.parametrize("preset_name", ["paper", "improved"])
def test_two_followers_in_two_threads_equal_sequential_runs(preset_name):
    cfg = preset(preset_name)
    scens = [_scenario(50, seed=s, off=cfg.grid_offset_m) for s in (7, 8)]
    sequential = [_run_follower(cfg, sc, 20 + i, oracle=False)[0] for i, sc in enumerate(scens)]
    results: list = [None, None]
    errors: list = []
    barrier = threading.Barrier(2)

    def work(i):
        try:
            barrier.wait()
            results[i] = _run_follower(cfg, scens[i], 20 + i, oracle=False)[0]
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    for i in range(2):
        _assert_same_runs(sequential[i], results[i])


def test_top_k_centroid_equals_the_oracles():
    rng = np.random.default_rng(9)
    for case in range(3000):
        n = int(rng.integers(1, 60))
        cand = rng.normal(0.0, 1.0, (n, 3)) * [1.0, 1.0, 3.0]
        lam = rng.choice([0.1, 0.2, 0.3, 0.5], n) if case % 3 == 0 else rng.random(n)  # ties too
        lam[rng.random(n) < 0.2] = -np.inf
        k = int(rng.integers(1, 15))
        pose, ok = top_k_centroid(cand, lam, k)
        ok2, x, y, th = search.top_k_centroid(cand, lam, k, np.empty(n, dtype=np.int64))
        assert ok == ok2 and np.array_equal(pose, [x, y, th]), case


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copied_follower_draws_from_its_own_generator(how):
    import copy
    import pickle

    cfg = SlamConfig.improved()
    lead, fol, lodo, fodo, ls, fs = _scenario(24, seed=12, off=cfg.grid_offset_m)
    f = FollowerSLAM(cfg, GEOM, rng=np.random.default_rng(4))
    f.reset(fol[0], lead[0])
    for k in range(12):
        f.update(ls[k], lodo[k], fs[k], fodo[k])
    g = copy.deepcopy(f) if how == "deepcopy" else pickle.loads(pickle.dumps(f))
    assert g._rng is not f._rng and g._core.rng is g._rng
    for k in range(12, 24):
        a, b = f.update(ls[k], lodo[k], fs[k], fodo[k]), g.update(ls[k], lodo[k], fs[k], fodo[k])
        assert np.array_equal(_outputs(a), _outputs(b))
    assert np.array_equal(f.env_map.logodds, g.env_map.logodds)
    assert f._rng.bit_generator.state == g._rng.bit_generator.state


def test_read_only_inputs_do_not_compile_the_kernel_again():
    cfg = SlamConfig()
    lead, fol, lodo, fodo, ls, fs = _scenario(4, seed=13, off=cfg.grid_offset_m)
    f = FollowerSLAM(cfg, GEOM, rng=np.random.default_rng(4))
    f.reset(fol[0], lead[0])
    f.update(ls[0], lodo[0], fs[0], fodo[0])
    n_sigs = len(fused.slam_update.signatures)
    for k in range(1, 4):
        r1, r2, o1, o2 = (np.array(v) for v in (ls[k], fs[k], lodo[k], fodo[k]))
        for v in (r1, r2, o1, o2):
            v.setflags(write=False)
        f.update(r1, o1, r2, o2)
    f.update_own(fs[3][::-1][::-1], list(fodo[3]))
    assert len(fused.slam_update.signatures) == n_sigs
