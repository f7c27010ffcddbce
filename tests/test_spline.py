"""The compiled smoothing spline fit against FITPACK through scipy, and the batched path update.

:func:`platoon_env.control.smoothing.parcur` runs FITPACK's ``parcur`` algorithm operation for
operation, so on every input here the knots, coefficients, residual and return code equal those of
``scipy.interpolate._fitpack._parcur`` (what ``splprep(u=..., s=...)`` calls) exactly; the sampled
path agrees with ``scipy.interpolate.splev`` of scipy's fit to 1e-9 m.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from _boundscheck import run_checked
from scipy.interpolate import _fitpack, splev

from platoon_env.config import ObservationConfig, PathConfig
from platoon_env.control.navigator import FollowerNavigator, PathBatch
from platoon_env.control.smoothing import IER_INVALID
from platoon_env.control.spline import fit_curve, parcur_fit, sample_spline

SAMPLE_ATOL_M = 1e-9


def _scipy_parcur(xy, u, s, k, w=None):
    """FITPACK's parcur as scipy calls it from ``splprep`` (given parameters, a new fit)."""
    m = xy.shape[0]
    w = np.ones(m) if w is None else w
    nest = max(m + 2 * k, 2 * k + 3)
    t, c, out = _fitpack._parcur(np.ravel(xy), w, u.copy(), float(u[0]), float(u[-1]), k, 0, 1, float(s),
                                 np.zeros(0), nest, np.zeros(0), np.zeros(0, dtype=np.int32), 0)
    n = t.shape[0]
    return t, c.reshape(xy.shape[1], n - k - 1).T, out["fp"], out["ier"]


def _chord(xy):
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])


def _shape(rng, kind, m):
    a = np.cumsum(rng.uniform(0.05, 0.5, m))
    if kind == "straight":
        ang = rng.uniform(-math.pi, math.pi)
        return np.column_stack([a * math.cos(ang), a * math.sin(ang)]) + rng.uniform(-5, 5, 2)
    if kind == "nearly_collinear":
        return np.column_stack([a, 1e-7 * rng.normal(size=m)])
    if kind == "curved":
        r = rng.uniform(0.5, 10.0)
        return r * np.column_stack([np.sin(a / r), 1 - np.cos(a / r)])
    if kind == "loop":  # more than a full turn, crossing itself
        th = np.linspace(0, rng.uniform(2.2, 4.0) * math.pi, m)
        return np.column_stack([np.cos(th) + 0.3 * th, np.sin(th)]) * rng.uniform(0.3, 3.0)
    return rng.normal(size=(m, 2)).cumsum(0)  # random walk


def _cases(n_cases, seed):
    rng = np.random.default_rng(seed)
    kinds = ("straight", "nearly_collinear", "curved", "loop", "walk")
    for i in range(n_cases):
        m = int(rng.choice([4, 5, 6, 8, 12, 20, 40, 80, 200]))
        xy = _shape(rng, kinds[i % len(kinds)], m)
        xy = xy + rng.normal(0, float(rng.choice([0.0, 1e-4, 0.02, 0.1])), xy.shape)
        u = _chord(xy)
        if np.any(np.diff(u) <= 0):
            continue
        s = m * float(rng.choice([0.0, 1e-12, 1e-6, 4e-4, 1e-2, 1.0, 1e4]))
        k = int(rng.choice([3, 3, 3, 2, 1, 5])) if m > 6 else min(3, m - 1)
        yield xy, u, s, k


def test_fit_equals_fitpack_bit_for_bit_and_samples_agree():
    seen_ier = set()
    n = 0
    for xy, u, s, k in _cases(600, seed=20):
        t_ref, c_ref, fp_ref, ier_ref = _scipy_parcur(xy, u, s, k)
        t, c, fp, ier = fit_curve(xy, u, np.ones(xy.shape[0]), s, k)
        where = f"m={xy.shape[0]} k={k} s={s}"
        assert ier == ier_ref, where
        np.testing.assert_array_equal(t, t_ref, err_msg=where)
        np.testing.assert_array_equal(c, c_ref, err_msg=where)
        assert fp == fp_ref, where
        seen_ier.add(ier)
        n += 1
        if k >= 2:  # the sampled path against scipy's evaluation of scipy's fit
            ns = max(int(math.ceil(u[-1] / 0.05)) + 1, 2)
            out = [np.empty(ns) for _ in range(4)]
            sample_spline(t, c, k, u[-1], ns, 1e9, *out)
            ref = splev(np.linspace(0.0, u[-1], ns), (t_ref, [c_ref[:, 0], c_ref[:, 1]], k))
            assert np.abs(out[0] - ref[0]).max() <= SAMPLE_ATOL_M and np.abs(out[1] - ref[1]).max() <= SAMPLE_ATOL_M
    assert n > 500
    assert {0, -1, -2, 3} <= seen_ier  # converged, interpolating, polynomial, iteration limit


def test_weights_match_fitpack():
    rng = np.random.default_rng(3)
    for _ in range(40):
        m = int(rng.integers(8, 60))
        xy = rng.normal(size=(m, 2)).cumsum(0)
        u = np.cumsum(rng.uniform(0.1, 1.0, m))
        w = rng.uniform(0.2, 3.0, m)
        s = float(m * rng.choice([1e-3, 0.1, 1.0]))
        t_ref, c_ref, fp_ref, ier_ref = _scipy_parcur(xy, u, s, 3, w)
        t, c, fp, ier = fit_curve(xy, u, w, s, 3)
        assert (ier, fp) == (ier_ref, fp_ref)
        np.testing.assert_array_equal(t, t_ref)
        np.testing.assert_array_equal(c, c_ref)


@pytest.mark.parametrize("xy, k", [
    ([[0.0, 0.0], [1.0, 1.0]], 1),  # two points: a straight segment
    ([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]], 2),  # three points: the quadratic through them
    ([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0], [3.0, 3.0]], 3),  # four: the cubic through them
    ([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0]], 3),  # collinear: the line itself
])
@pytest.mark.parametrize("s", [0.0, 1e-3, float("nan")])
def test_few_points_match_fitpack(xy, k, s):
    xy = np.array(xy)
    u = _chord(xy)
    t_ref, c_ref, _, ier_ref = _scipy_parcur(xy, u, s, k)
    t, c, _, ier = fit_curve(xy, u, np.ones(xy.shape[0]), s, k)
    assert ier == ier_ref
    np.testing.assert_array_equal(t, t_ref)
    np.testing.assert_array_equal(c, c_ref)


@pytest.mark.parametrize("case", ["nan point", "inf point", "all points equal", "tiny parameters",
                                  "huge parameters", "tiny coordinates"])
@pytest.mark.parametrize("s", [0.0, 0.1, 1e3])
def test_degenerate_numbers_give_what_fitpack_gives(case, s):
    """IEEE arithmetic throughout (no exception on a division by zero): NaN, inf and extreme scales
    come out as FITPACK's."""
    rng = np.random.default_rng(0)
    xy = rng.normal(size=(12, 2)).cumsum(0)
    u = np.arange(12.0)
    if case == "nan point":
        xy[5, 0] = np.nan
    elif case == "inf point":
        xy[3] = np.inf
    elif case == "all points equal":
        xy[:] = 1.0
    elif case == "tiny parameters":
        u *= 1e-300
    elif case == "huge parameters":
        u *= 1e300
    else:
        xy *= 1e-300
    t_ref, c_ref, fp_ref, ier_ref = _scipy_parcur(xy, u, s, 3)
    t, c, fp, ier = fit_curve(xy, u, np.ones(12), s, 3)
    assert ier == ier_ref
    np.testing.assert_array_equal(t, t_ref)
    np.testing.assert_array_equal(c, c_ref)
    assert fp == fp_ref or (math.isnan(fp) and math.isnan(fp_ref))


@pytest.mark.parametrize("xy, u, s, k", [
    ([[0.0, 0.0], [1.0, 1.0]], [0.0, 1.4], 1e-3, 2),  # fewer points than degree + 1
    ([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0], [3.0, 3.0]], [0.0, 1.4, 1.4, 4.0], 1e-2, 3),  # repeated parameter
    ([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0], [3.0, 3.0]], [0.0, 1.4, 2.0, 4.0], -1e-2, 3),  # negative smoothing
    ([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0], [3.0, 3.0]], [0.0, 1.4, 2.0, 4.0], 1e-2, 6),  # degree above 5
])
def test_invalid_input_is_rejected_as_fitpack_rejects_it(xy, u, s, k):
    xy, u = np.array(xy), np.array(u)
    with pytest.raises(ValueError, match="Invalid inputs"):
        _scipy_parcur(xy, u, s, k)
    assert fit_curve(xy, u, np.ones(xy.shape[0]), s, k)[3] == IER_INVALID
    with pytest.raises(ValueError, match="invalid input"):
        parcur_fit(xy, u, s, k)


def test_parcur_fit_checks_shapes():
    with pytest.raises(ValueError, match="chord"):
        parcur_fit(np.zeros((5, 3)), np.arange(5.0), 0.1, 3)  # planar curves only
    with pytest.raises(ValueError, match="chord"):
        parcur_fit(np.zeros((5, 2)), np.arange(4.0), 0.1, 3)
    with pytest.raises(ValueError, match="weights"):
        parcur_fit(np.zeros((5, 2)), np.arange(5.0), 0.1, 3, np.ones(4))


# ------------------------------------------------------------------ the batched path update
def _track(rng, n, kind):
    """A leader track ``(3, n)`` (x, y, heading) every ~1 cm and its arc lengths."""
    ds = rng.uniform(0.008, 0.012, n)
    if kind == "straight":
        curv = np.zeros(n)
    elif kind == "wiggle":
        curv = 1.5 * np.sin(np.cumsum(ds) * rng.uniform(0.5, 2.0))
    else:  # tight turns and noise
        curv = rng.uniform(-3.0, 3.0) + rng.normal(0, 0.5, n)
    th = np.cumsum(curv * ds) + rng.uniform(-math.pi, math.pi)
    x = np.cumsum(ds * np.cos(th)) + rng.normal(0, 0.002, n)
    y = np.cumsum(ds * np.sin(th)) + rng.normal(0, 0.002, n)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    return np.stack([x, y, th]), s


def _random_batch(rng, e_n, f_n, t_max):
    track = np.zeros((e_n, f_n, 3, t_max))
    track_s = np.zeros((e_n, f_n, t_max))
    track_n = np.zeros((e_n, f_n), dtype=np.int64)
    own = np.zeros((e_n, f_n, 2))
    for e in range(e_n):
        for f in range(f_n):
            n = int(rng.integers(1, t_max + 1)) if rng.random() < 0.9 else int(rng.integers(1, 4))
            tr, s = _track(rng, n, ("straight", "wiggle", "turns")[(e + f) % 3])
            track[e, f, :, :n], track_s[e, f, :n], track_n[e, f] = tr, s, n
            own[e, f] = tr[:2, int(rng.integers(0, n))] + rng.normal(0, 0.05, 2)
    d1 = rng.choice([0.0, 0.3, -0.5], (e_n, f_n))
    return track, track_s, track_n, own, d1


def _expected_row(batch, e, f, p, t_knots, coeffs, degree, cfg):
    m = int(batch._counts[e, f, p])
    total = batch._chord[e, f, p, m - 1]
    ns = max(int(math.ceil(total / cfg.sample_spacing_m)) + 1, 2)
    out = [np.empty(ns) for _ in range(4)]
    sample_spline(t_knots, coeffs, degree, total, ns, cfg.max_curvature_per_m, *out)
    return ns, out


def test_path_batch_fits_every_path_as_fitpack():
    """Each path of a batch update is the FITPACK fit of its knots, sampled; followers with too few
    knots keep their paths; one build of the kernel equals the other."""
    rng = np.random.default_rng(11)
    cfg, obs = PathConfig(behind_m=3.0), ObservationConfig()
    track, track_s, track_n, own, d1 = _random_batch(rng, 6, 3, 900)
    runs = []
    for parallel in (False, True):
        b = PathBatch(6, 3, cfg, obs, capacity=16)  # small: the update grows it
        process = np.ones((6, 3), dtype=bool)
        process[2, 1] = False
        b.update(parallel, process, track, track_s, track_n, own, d1)
        runs.append(b)
    a, b = runs
    for name in ("target", "leader", "n_target", "n_leader", "same", "has_path", "hint"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    checked = 0
    for e in range(6):
        for f in range(3):
            counts = b._counts[e, f]
            if e == 2 and f == 1 or counts[0] < 2 or (d1[e, f] != 0 and counts[1] < 2):
                assert not b.has_path[e, f]
                continue
            assert b.has_path[e, f] and b.same[e, f] == (d1[e, f] == 0)
            for p in range(1 if d1[e, f] == 0 else 2):
                m = int(counts[p])
                if m < 3:
                    continue
                knots = b._knots[e, f, p, :m]
                k = min(3, m - 1)
                t_ref, c_ref, _, _ = _scipy_parcur(knots, b._chord[e, f, p, :m], m * cfg.smoothing_std_m ** 2, k)
                ns, want = _expected_row(b, e, f, p, t_ref, c_ref, k, cfg)
                row, n_have = (b.leader, b.n_leader) if p == 0 else (b.target, b.n_target)
                assert n_have[e, f] == ns
                for q, w in zip((0, 1, 3, 4), want):
                    np.testing.assert_array_equal(row[e, f, q, :ns], w)
                checked += 1
    assert checked >= 10
    assert b.target.shape[3] > 16


def test_follower_navigator_is_a_batch_of_one():
    rng = np.random.default_rng(4)
    cfg, obs = PathConfig(), ObservationConfig()
    track, track_s, track_n, own, d1 = _random_batch(rng, 3, 1, 600)
    batch = PathBatch(3, 1, cfg, obs)
    batch.update(False, np.ones((3, 1), dtype=bool), track, track_s, track_n, own, d1)
    for e in range(3):
        nav = FollowerNavigator(cfg, obs)
        n = int(track_n[e, 0])
        ok = nav.update_path(track[e, 0, :, :n].T, track_s[e, 0, :n], own[e, 0], float(d1[e, 0]))
        assert ok == bool(batch.has_path[e, 0])
        if ok:
            got = nav.target_path
            want = batch.path_samples(e, 0)
            np.testing.assert_array_equal(got.x, want.x)
            np.testing.assert_array_equal(got.curvature, want.curvature)


BOUNDS_CODE = r"""
import numpy as np
from platoon_env.control.spline import fit_curve
rng = np.random.default_rng(1)
count = 0
for i in range(400):
    m = int(rng.integers(2, 60))
    k = int(rng.integers(1, 6))
    xy = rng.normal(size=(m, 2)).cumsum(0) * rng.choice([1e-3, 1.0, 1e3])
    u = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    s = m * float(rng.choice([0.0, 1e-9, 1e-4, 1e-2, 1.0, 1e6]))
    t, c, fp, ier = fit_curve(xy, u, np.ones(m), s, k)
    count += ier != 10
print("fits", count)
"""


def test_fit_stays_in_bounds():
    """Every index of the fit checked (numba bounds checking in a child process) on fits of every
    degree and size, from interpolation to the polynomial."""
    out = run_checked(BOUNDS_CODE)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "IndexError" not in out.stderr, out.stderr[-3000:]
    assert int(out.stdout.split()[-1]) > 300
