"""Multi-resolution correlative scan matching (the ``"full"`` preset's front end and loop-closure search).

The method is Olson's real-time correlative scan matching (ICRA 2009) with the exact branch-and-bound
of Cartographer's loop-closure search (Hess et al., ICRA 2016), written here from the papers:

* **Likelihood field.** A submap is a grid of ``res``-sized cells holding, quantised to 0..255, the
  likelihood ``exp(-d² / 2σ²)`` of a return at distance ``d`` from the nearest return inserted so far
  (each inserted return stamps a Gaussian, cells keep the maximum). A scan's log-likelihood at a pose
  is ``w · Σ_i log(ε + (1 - ε) · q_i / 255)`` over its returns, ``ε`` the probability of a return
  the map does not explain (a person, a door, unmapped structure) and ``w = n_eff / n`` the weight
  of a return when ``n`` returns carry the information of ``n_eff`` independent ones (neighbouring
  beams hit the same wall: they are not independent).
* **Prior.** The odometry prediction enters as a Gaussian prior ``-½ (|Δxy|² / σ_xy² + Δθ² / σ_θ²)``
  with the odometry model's standard deviations; the score is the log-posterior, so along a
  direction the scan does not observe (a featureless corridor) the maximum stays at the prediction
  instead of sliding.
* **Exhaustive search, exactly bounded.** The search window (±``k σ`` of the odometry model, or the
  loop-closure window) is covered at the cell size and at an angular step at which the farthest
  return moves by at most a cell. Level ``W`` grids (``W`` = 4, 16, 64) hold, per cell, the maximum
  of the fine grid over the ``W x W`` cells above and to the right; a score on them bounds the score
  of every one of the ``W²`` translations a node stands for, so the depth-first branch and bound
  returns exactly the best pose of the exhaustive search. Level grids are built at insertion by
  stamping a dilated kernel (``max`` commutes with ``max``).
* **Landscape.** Around the best pose the posterior is evaluated on a local ``(2m + 1)³`` grid;
  its weighted mean is the estimate (sub-cell, between the lattice poses) and its weighted
  covariance the match's uncertainty (Olson §IV-B).

Everything here is a small numba kernel; :mod:`platoon_env.slam.submaps` holds the state.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

__all__ = ["LEVEL_WIDTHS", "Field", "Model", "Window", "Exclusion", "Lattice", "make_kernels", "log_table",
           "stamp_points", "search", "landscape", "score_pose", "angular_step"]

#: translation widths [cells] of the bound grids, finest first (level 0 is the likelihood field)
LEVEL_WIDTHS = (1, 4, 16, 64)


def make_kernels(res_m: float, sigma_m: float, widths=LEVEL_WIDTHS) -> tuple[list[np.ndarray], int]:
    """``(kernels, R)``: per level ``W`` the uint8 stamp ``K_W(d) = max_{o in [0, W)²} K(d + o)`` for
    offsets ``d`` from ``-R - W + 1`` to ``R`` (index 0 = the most negative), ``K`` the quantised
    Gaussian of radius ``R = ceil(3σ / res)`` cells."""
    r = int(math.ceil(3.0 * sigma_m / res_m))
    d = np.arange(-r, r + 1) * res_m
    g = np.exp(-(d[:, None] ** 2 + d[None, :] ** 2) / (2.0 * sigma_m ** 2))
    base = np.rint(255.0 * g).astype(np.uint8)
    base[np.hypot(d[:, None], d[None, :]) > r * res_m] = 0
    out = []
    for w in widths:
        n = 2 * r + 1 + w - 1
        k = np.zeros((n, n), dtype=np.uint8)
        # K_W at index (a, b) stands for offset (a - r - w + 1, b - r - w + 1); max over o of K(d + o)
        for oi in range(w):
            for oj in range(w):
                # K(d + o) defined for d + o in [-r, r]: d in [-r - o, r - o] -> index shift w - 1 - o
                si, sj = w - 1 - oi, w - 1 - oj
                np.maximum(k[si:si + 2 * r + 1, sj:sj + 2 * r + 1], base, out=k[si:si + 2 * r + 1, sj:sj + 2 * r + 1])
        out.append(k)
    return out, r


def log_table(outlier_probability: float) -> np.ndarray:
    """``log(ε + (1 - ε) · q / 255)`` for ``q = 0 .. 255`` (float64)."""
    q = np.arange(256) / 255.0
    return np.log(outlier_probability + (1.0 - outlier_probability) * q)


def angular_step(ranges_m: np.ndarray, res_m: float, lo_rad: float = math.radians(0.05),
                 hi_rad: float = math.radians(1.0)) -> float:
    """Angular step [rad] at which a return at the 90th-percentile range moves by one cell
    (Cartographer's rule, ``acos(1 - res² / 2r²)``), clamped to ``[lo, hi]``."""
    if ranges_m.size == 0:
        return hi_rad
    r = float(np.percentile(ranges_m, 90.0))
    if r <= res_m:
        return hi_rad
    return float(min(max(math.acos(1.0 - res_m * res_m / (2.0 * r * r)), lo_rad), hi_rad))


@njit(cache=True)
def stamp_points(grid, xs, ys, x0, y0, res, kernel, r, w):
    """Stamp ``kernel`` (level of width ``w``, see :func:`make_kernels`) at every point ``(xs, ys)``
    [m, grid frame] into ``grid`` (cell ``(i, j)`` starts at ``(x0 + j·res, y0 + i·res)``), keeping
    the maximum. Points whose stamp leaves the grid are clipped."""
    h, wd = grid.shape
    n = kernel.shape[0]
    lo = r + w - 1
    for p in range(xs.shape[0]):
        ci = int(math.floor((ys[p] - y0) / res))
        cj = int(math.floor((xs[p] - x0) / res))
        i0 = ci - lo
        j0 = cj - lo
        a0 = max(0, -i0)
        a1 = min(n, h - i0)
        b0 = max(0, -j0)
        b1 = min(n, wd - j0)
        for a in range(a0, a1):
            gi = i0 + a
            for b in range(b0, b1):
                v = kernel[a, b]
                if v > grid[gi, j0 + b]:
                    grid[gi, j0 + b] = v


@njit(cache=True)
def _cells(px, py, x, y, th, x0, y0, res, ci, cj):
    c = math.cos(th)
    s = math.sin(th)
    for p in range(px.shape[0]):
        qx = x + c * px[p] - s * py[p]
        qy = y + s * px[p] + c * py[p]
        ci[p] = int(math.floor((qy - y0) / res))
        cj[p] = int(math.floor((qx - x0) / res))


@njit(cache=True)
def _sum(grid, ci, cj, ti, tj, lut):
    h, wd = grid.shape
    s = 0.0
    for p in range(ci.shape[0]):
        i = ci[p] + ti
        j = cj[p] + tj
        if 0 <= i < h and 0 <= j < wd:
            s += lut[grid[i, j]]
        else:
            s += lut[0]
    return s


@njit(cache=True)
def _quality(grid, ci, cj, ti, tj):
    h, wd = grid.shape
    s = 0.0
    for p in range(ci.shape[0]):
        i = ci[p] + ti
        j = cj[p] + tj
        if 0 <= i < h and 0 <= j < wd:
            s += grid[i, j]
    return s / (255.0 * max(1, ci.shape[0]))


@njit(cache=True)
def _prior_bound(t_lo, t_hi, res, inv_var):
    # the largest prior term over translations t_lo .. t_hi cells (nearest to 0)
    if t_lo > 0:
        d = t_lo * res
    elif t_hi < 0:
        d = t_hi * res
    else:
        d = 0.0
    return -0.5 * d * d * inv_var


@njit(cache=True)
def score_pose(grid, px, py, x, y, th, x0, y0, res, lut, weight):
    """``(log-likelihood, quality)`` of the points at pose ``(x, y, th)`` (grid frame): the weighted
    sum of :func:`log_table` values, and the mean likelihood field value (0..1) at the points."""
    n = px.shape[0]
    ci = np.empty(n, dtype=np.int64)
    cj = np.empty(n, dtype=np.int64)
    _cells(px, py, x, y, th, x0, y0, res, ci, cj)
    return weight * _sum(grid, ci, cj, 0, 0, lut), _quality(grid, ci, cj, 0, 0)


#: a stack of likelihood-field levels (``(L, H, W)`` uint8: level 0 the field, level ``l`` the bound
#: grid of width ``4**l``) whose cell ``(i, j)`` starts at ``(x0 + j·res, y0 + i·res)``
Field = namedtuple("Field", ["levels", "x0", "y0", "res"])
#: a scan's score: ``weight · Σ lut[q]`` plus, with ``use_prior``, the Gaussian prior
#: ``-½ (|t|² inv_var_xy + Δθ² inv_var_th)`` about the prediction
Model = namedtuple("Model", ["lut", "weight", "inv_var_xy", "inv_var_th", "use_prior"])
#: a search window: translations ``-cells .. cells`` cells in x and y, angles ``k·dth``, ``|k| <= n_half``
Window = namedtuple("Window", ["cells", "n_half", "dth"])
#: what a search leaves out: poses scoring at most ``min_score`` and, with ``cells >= 0``, those within
#: ``cells`` cells and ``steps`` angle steps of lattice pose ``(k, i, j)`` (is the best one unique?)
Exclusion = namedtuple("Exclusion", ["min_score", "k", "i", "j", "cells", "steps"])
#: the depth-first stack of the branch and bound: score bound, level, angle, translations
_Stack = namedtuple("_Stack", ["s", "l", "k", "i", "j"])


@njit(cache=True)
def _angle_cells(field, px, py, pred, window, model):
    """The points' cells at every angle of the window (translation 0) and the angles' prior terms."""
    n_ang = 2 * window.n_half + 1
    ci = np.empty((n_ang, px.shape[0]), dtype=np.int64)
    cj = np.empty((n_ang, px.shape[0]), dtype=np.int64)
    ang_prior = np.zeros(n_ang)
    for k in range(n_ang):
        da = (k - window.n_half) * window.dth
        _cells(px, py, pred[0], pred[1], pred[2] + da, field.x0, field.y0, field.res, ci[k], cj[k])
        if model.use_prior:
            ang_prior[k] = -0.5 * da * da * model.inv_var_th
    return ci, cj, ang_prior


@njit(cache=True)
def _node_score(grid, ci, cj, ti, tj, width, window, model, res, ang_prior):
    """The bound of the node of translations ``[ti, ti + width) x [tj, tj + width)`` (clipped to the
    window) at one angle, from the bound grid of that width."""
    sc = model.weight * _sum(grid, ci, cj, ti, tj, model.lut)
    if model.use_prior:
        sc += ang_prior + _prior_bound(ti, min(ti + width - 1, window.cells), res, model.inv_var_xy) \
            + _prior_bound(tj, min(tj + width - 1, window.cells), res, model.inv_var_xy)
    return sc


@njit(cache=True)
def _top_nodes(field, ci, cj, ang_prior, window, model):
    """The stack, its top-level nodes scored and in ascending order (the best popped first), and
    their number."""
    n_lv = field.levels.shape[0]
    top = n_lv - 1
    w_top = 1 << (2 * top)
    n_ang = ci.shape[0]
    n_t = (2 * window.cells) // w_top + 1
    cap = n_ang * n_t * n_t + 64 * n_lv * 16
    st = _Stack(np.empty(cap), np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64),
                np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64))
    m = 0
    for k in range(n_ang):
        for a in range(n_t):
            ti = -window.cells + a * w_top
            for b in range(n_t):
                tj = -window.cells + b * w_top
                st.s[m] = _node_score(field.levels[top], ci[k], cj[k], ti, tj, w_top, window, model, field.res,
                                      ang_prior[k])
                st.l[m] = top
                st.k[m] = k
                st.i[m] = ti
                st.j[m] = tj
                m += 1
    order = np.argsort(st.s[:m])
    st.s[:m] = st.s[:m][order]
    st.l[:m] = st.l[:m][order]
    st.k[:m] = st.k[:m][order]
    st.i[:m] = st.i[:m][order]
    st.j[:m] = st.j[:m][order]
    return st, m


@njit(cache=True)
def _push_children(field, ci, cj, ang_prior, window, model, st, m, node, best):
    """Push the children of ``node = (level, k, ti, tj)`` that may beat ``best``, in ascending score
    order so that the best is popped first; returns the stack's new size."""
    lv, k, ti, tj = node
    cw = 1 << (2 * (lv - 1))
    ch_s = np.empty(16)
    ch_i = np.empty(16, dtype=np.int64)
    ch_j = np.empty(16, dtype=np.int64)
    nc = 0
    for a in range(4):
        ci0 = ti + a * cw
        if ci0 > window.cells:
            break
        for b in range(4):
            cj0 = tj + b * cw
            if cj0 > window.cells:
                break
            s2 = _node_score(field.levels[lv - 1], ci[k], cj[k], ci0, cj0, cw, window, model, field.res, ang_prior[k])
            if s2 > best:
                ch_s[nc] = s2
                ch_i[nc] = ci0
                ch_j[nc] = cj0
                nc += 1
    cap = st.s.shape[0]
    for r in range(nc):  # selection sort of the children, ascending
        q = r
        for u in range(r + 1, nc):
            if ch_s[u] < ch_s[q]:
                q = u
        ch_s[r], ch_s[q] = ch_s[q], ch_s[r]
        ch_i[r], ch_i[q] = ch_i[q], ch_i[r]
        ch_j[r], ch_j[q] = ch_j[q], ch_j[r]
        if m >= cap:
            break
        st.s[m] = ch_s[r]
        st.l[m] = lv - 1
        st.k[m] = k
        st.i[m] = ch_i[r]
        st.j[m] = ch_j[r]
        m += 1
    return m


@njit(cache=True)
def search(field, px, py, pred, window, model, excl):
    """Exact branch-and-bound search of the best pose (module docstring) of the points ``(px, py)``
    (robot frame) in ``window`` (:class:`Window`) around the prediction ``pred = (x, y, th)``,
    scored by ``model`` (:class:`Model`), leaving out what ``excl`` says (:class:`Exclusion`).
    Returns ``(found, best_score, x, y, th, k, i, j)`` (found: some pose scored above
    ``excl.min_score``; ``k, i, j`` its lattice indices)."""
    ci, cj, ang_prior = _angle_cells(field, px, py, pred, window, model)
    st, m = _top_nodes(field, ci, cj, ang_prior, window, model)
    best = excl.min_score
    found = False
    bk = window.n_half
    bi = 0
    bj = 0
    while m > 0:
        m -= 1
        if st.s[m] <= best:
            continue
        lv, k, ti, tj = st.l[m], st.k[m], st.i[m], st.j[m]
        if lv > 0:
            m = _push_children(field, ci, cj, ang_prior, window, model, st, m, (lv, k, ti, tj), best)
            continue
        if excl.cells >= 0 and abs(k - excl.k) <= excl.steps and abs(ti - excl.i) <= excl.cells \
                and abs(tj - excl.j) <= excl.cells:
            continue
        best = st.s[m]
        found = True
        bk, bi, bj = k, ti, tj
    res = field.res
    return found, best, pred[0] + bj * res, pred[1] + bi * res, pred[2] + (bk - window.n_half) * window.dth, bk, bi, bj


#: the lattice of a landscape: ``(i·step·res, j·step·res, k·dth)`` about its centre, ``|i|, |j| <=
#: half_xy``, ``|k| <= half_th``
Lattice = namedtuple("Lattice", ["half_xy", "half_th", "dth", "step"])


@njit(cache=True)
def _landscape_scores(field, px, py, centre, lattice, model, pred):
    """The posterior's log of every lattice pose about ``centre`` and its maximum."""
    grid, res = field.levels[0], field.res
    bx, by, bth = centre
    half_xy, half_th, dth, step = lattice
    n = px.shape[0]
    ci = np.empty(n, dtype=np.int64)
    cj = np.empty(n, dtype=np.int64)
    nxy = 2 * half_xy + 1
    sc = np.empty((2 * half_th + 1, nxy, nxy))
    mx = -np.inf
    for k in range(2 * half_th + 1):
        th = bth + (k - half_th) * dth
        _cells(px, py, bx, by, th, field.x0, field.y0, res, ci, cj)
        for a in range(nxy):
            for b in range(nxy):
                v = model.weight * _sum(grid, ci, cj, (a - half_xy) * step, (b - half_xy) * step, model.lut)
                if model.use_prior:
                    dx = bx + (b - half_xy) * step * res - pred[0]
                    dy = by + (a - half_xy) * step * res - pred[1]
                    da = th - pred[2]
                    v += -0.5 * ((dx * dx + dy * dy) * model.inv_var_xy + da * da * model.inv_var_th)
                sc[k, a, b] = v
                if v > mx:
                    mx = v
    return sc, mx


@njit(cache=True)
def _weighted_moments(sc, mx, lattice, res):
    """``(Σw, Σw d, Σw d dᵀ)`` of the lattice offsets ``d``, weights ``exp(score - max)``."""
    half_xy, half_th, dth, step = lattice
    sw = 0.0
    m = np.zeros(3)
    s2 = np.zeros((3, 3))
    for k in range(sc.shape[0]):
        for a in range(sc.shape[1]):
            for b in range(sc.shape[2]):
                wgt = math.exp(sc[k, a, b] - mx)
                d0 = (b - half_xy) * step * res
                d1 = (a - half_xy) * step * res
                d2 = (k - half_th) * dth
                sw += wgt
                m[0] += wgt * d0
                m[1] += wgt * d1
                m[2] += wgt * d2
                s2[0, 0] += wgt * d0 * d0
                s2[0, 1] += wgt * d0 * d1
                s2[0, 2] += wgt * d0 * d2
                s2[1, 1] += wgt * d1 * d1
                s2[1, 2] += wgt * d1 * d2
                s2[2, 2] += wgt * d2 * d2
    return sw, m, s2


@njit(cache=True)
def landscape(field, px, py, centre, lattice, model, pred, out_cov):
    """Posterior over the :class:`Lattice` about ``centre = (bx, by, bth)`` (level 0 of ``field``):
    its weighted mean (returned as ``(x, y, th, quality at the mean)``) and covariance (to ``out_cov``
    ``(3, 3)``: x, y [m], θ [rad]), weights ``exp(score - max)``. ``lattice.step > 1``: a coarse
    lattice over a wide window, to see how far the landscape is flat (a corridor) or has other peaks
    (aliasing)."""
    res = field.res
    sc, mx = _landscape_scores(field, px, py, centre, lattice, model, pred)
    sw, m, s2 = _weighted_moments(sc, mx, lattice, res)
    for u in range(3):
        m[u] /= sw
    for u in range(3):
        for v in range(u, 3):
            c = s2[u, v] / sw - m[u] * m[v]
            out_cov[u, v] = c
            out_cov[v, u] = c
    # a lattice pose stands for a cell: add the variance of a uniform error over one step
    step, dth = lattice.step, lattice.dth
    out_cov[0, 0] += (step * res) ** 2 / 12.0
    out_cov[1, 1] += (step * res) ** 2 / 12.0
    out_cov[2, 2] += dth * dth / 12.0
    x = centre[0] + m[0]
    y = centre[1] + m[1]
    th = centre[2] + m[2]
    n = px.shape[0]
    ci = np.empty(n, dtype=np.int64)
    cj = np.empty(n, dtype=np.int64)
    _cells(px, py, x, y, th, field.x0, field.y0, res, ci, cj)
    return x, y, th, _quality(field.levels[0], ci, cj, 0, 0)


@njit(cache=True)
def dilate4(src, dst, step):
    """``dst(c) = max over o in {0, step, 2 step, 3 step}² of src(c + o)`` (0 outside): the bound grid
    of width ``4 step`` from that of width ``step`` (separable, exact)."""
    h, w = src.shape
    tmp = np.zeros((h, w), dtype=np.uint8)
    for i in range(h):
        for j in range(w):
            m = src[i, j]
            for a in range(1, 4):
                jj = j + a * step
                if jj < w and src[i, jj] > m:
                    m = src[i, jj]
            tmp[i, j] = m
    for i in range(h):
        for j in range(w):
            m = tmp[i, j]
            for a in range(1, 4):
                ii = i + a * step
                if ii < h and tmp[ii, j] > m:
                    m = tmp[ii, j]
            dst[i, j] = m


@njit(cache=True)
def transform_points(pts, x, y, th):
    """``(n, 2)`` robot-frame points at pose ``(x, y, th)``: ``(xs, ys)``."""
    c = math.cos(th)
    s = math.sin(th)
    n = pts.shape[0]
    xs = np.empty(n)
    ys = np.empty(n)
    for p in range(n):
        xs[p] = x + c * pts[p, 0] - s * pts[p, 1]
        ys[p] = y + s * pts[p, 0] + c * pts[p, 1]
    return xs, ys
