"""One match (§3.3, Fig. 4): the candidates around the prediction, their λ, the pose read off them.

Round 0 scores the prediction plus ``n_candidates - 1`` Halton candidates spread by the odometry
increment (:mod:`platoon_env.slam.config`: candidate spread); the pose is read off the scores (the
best, or the λ-weighted mean of the ``readout_k`` best: :func:`top_k_centroid`); each further
round redraws around that pose with the spread times ``round_shrink``. A flat λ keeps the
prediction: the best candidate replaces it only if its λ is strictly larger. The match is not
accepted (the prediction is kept) with fewer than ``min_valid`` returns or no positive λ. With the
guard the match also reports its landscape (:class:`Landscape`).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from platoon_env.slam.fused.exact import call_double_of_double, call_double_of_ptr, py_hypot, wrap
from platoon_env.slam.fused.score import ColumnSums, Points, Scores, next_tags, score
from platoon_env.slam.kernels import candidates_region, known_points_mask

__all__ = ["Motion", "Draws", "Landscape", "Match", "match", "top_k_centroid", "landscape_var"]

#: a prediction (grid frame) and the odometry increment it was made with (robot frame)
Motion = namedtuple("Motion", ["x", "y", "th", "dx", "dy", "dth"])
#: the generator's ``next_double`` and state addresses, and ``ndtri``'s
Draws = namedtuple("Draws", ["next_double", "state", "ndtri"])
#: a match's score landscape (guard only, zeros otherwise): the larger and smaller eigenvalue [m²]
#: of its position spread and the larger one's direction [rad], S_ME and its excess over a random
#: placement at the best candidate and at the prediction, the candidates scored
Landscape = namedtuple("Landscape", ["var", "var_minor", "direction", "s_me", "excess", "s_me_pred", "excess_pred",
                                     "scored"])
#: a match: best λ, λ of the prediction, accepted, returns used, candidates scored, the pose (the
#: prediction unless accepted), its landscape
Match = namedtuple("Match", ["lam", "lam_pred", "accepted", "n_points", "n_scored", "x", "y", "th", "landscape"])


@njit(cache=True, inline="always")
def _no_landscape():
    return Landscape(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@njit(cache=True, inline="always")
def _selected(em, hits, motion, search, grid):
    """``(keep, n_pts, n_known)``: the returns scored, those within ``match_range`` of the robot
    (``n_pts`` of them) and, with ``known_only``, on decided EM cells at the prediction (``n_known``;
    ``n_pts`` without it). Fewer than ``min_valid`` of either (or an empty EM): no match."""
    n_in = hits.shape[0]
    keep = np.empty(n_in, dtype=np.bool_)
    for p in range(n_in):
        keep[p] = True
    mr = search.match_range
    n_pts = n_in
    if mr > 0.0:
        r2 = mr * mr
        n_pts = 0
        for p in range(n_in):
            keep[p] = hits[p, 0] * hits[p, 0] + hits[p, 1] * hits[p, 1] <= r2
            n_pts += keep[p]
    if n_pts < search.min_valid or em.logodds.size == 0 or not search.known_only:
        return keep, n_pts, n_pts
    sel = np.empty((n_pts, 2))
    m = 0
    for p in range(n_in):
        if keep[p]:
            sel[m, 0] = hits[p, 0]
            sel[m, 1] = hits[p, 1]
            m += 1
    known = known_points_mask(em.logodds, em.origin[0], em.origin[1], sel, motion.x, motion.y, motion.th, grid.res,
                              np.float32(search.known_free), np.float32(grid.l_occ))
    n_known = 0
    m = 0
    for p in range(n_in):
        if keep[p]:
            keep[p] = known[m]
            n_known += known[m]
            m += 1
    return keep, n_pts, n_known


@njit(cache=True, inline="always")
def _cell_points(hits, keep, res, size):
    """The kept returns in cell units that can fall in some window (within its half-diagonal + 1
    cell), with room for their window cells."""
    r_max = (size // 2 + 1.0) * 1.4142135623730951
    n_in = hits.shape[0]
    px = np.empty(n_in)
    py = np.empty(n_in)
    n = 0
    for p in range(n_in):
        if keep[p]:
            ux = hits[p, 0] / res
            uy = hits[p, 1] / res
            if ux * ux + uy * uy <= r_max * r_max:
                px[n] = ux
                py[n] = uy
                n += 1
    return Points(px[:n], py[:n], np.empty(n, dtype=np.int32))


@njit(cache=True, inline="always")
def _draw(cand, bx, by, bth, sx, sth, halton, draws):
    """Candidate 0 = ``(bx, by, bth)``, the others the Halton points shifted by one uniform random
    vector modulo 1 (three ``rng.random()``), through the Gaussian quantile, times the spreads."""
    cand[0, 0] = bx
    cand[0, 1] = by
    cand[0, 2] = bth
    if cand.shape[0] == 1:
        return
    sh0 = call_double_of_ptr(draws.next_double, draws.state)
    sh1 = call_double_of_ptr(draws.next_double, draws.state)
    sh2 = call_double_of_ptr(draws.next_double, draws.state)
    lo_u = 1e-12
    hi_u = 1.0 - 1e-12
    for i in range(halton.shape[0]):
        u0 = halton[i, 0] + sh0
        u1 = halton[i, 1] + sh1
        u2 = halton[i, 2] + sh2
        u0 -= math.floor(u0)
        u1 -= math.floor(u1)
        u2 -= math.floor(u2)
        u0 = min(max(u0, lo_u), hi_u)
        u1 = min(max(u1, lo_u), hi_u)
        u2 = min(max(u2, lo_u), hi_u)
        cand[i + 1, 0] = bx + call_double_of_double(draws.ndtri, u0) * sx
        cand[i + 1, 1] = by + call_double_of_double(draws.ndtri, u1) * sx
        cand[i + 1, 2] = bth + call_double_of_double(draws.ndtri, u2) * sth


@njit(cache=True, inline="always")
def _first_max(order, lam, r):
    """The position in ``order[r:]`` of the first of its largest scores (strict: a tie keeps the
    lower position)."""
    best = r
    for i in range(r + 1, lam.shape[0]):
        if lam[order[i]] > lam[order[best]]:
            best = i
    return best


@njit(cache=True, inline="always")
def _select_best(order, lam, first, n_sel):
    """``order[first .. n_sel)``: the next best scores by repeated selection of the first maximum,
    the unselected tail kept in index order (a stable descending order, built only this far)."""
    for r in range(first, n_sel):
        best = _first_max(order, lam, r)
        v = order[best]
        for i in range(best, r, -1):
            order[i] = order[i - 1]
        order[r] = v


@njit(cache=True)
def top_k_centroid(cand, lam, k, order):
    """``(ok, x, y, theta)``: the λ-weighted mean of the ``k`` best candidates, weights ``λ_i -
    λ_(k+1)`` (the lowest finite score if fewer than ``k + 1`` were scored), offsets from the best
    candidate, headings wrapped; ``ok`` False (the best candidate) when all weights are 0: a flat top
    carries no information about where its centre is. ``order`` is scratch."""
    n = lam.shape[0]
    m = 0
    fmin = np.inf
    for i in range(n):
        if np.isfinite(lam[i]):
            m += 1
            fmin = min(fmin, lam[i])
    for i in range(n):
        order[i] = i
    _select_best(order, lam, 0, min(k + 1, n))
    first = order[0]
    ox, oy, oth = cand[first, 0], cand[first, 1], cand[first, 2]
    kk = min(k, m)
    if not np.isfinite(lam[first]) or kk < 2:
        return False, ox, oy, oth
    floor = lam[order[kk]] if kk < m else fmin
    sw = 0.0
    sx = 0.0
    sy = 0.0
    st = 0.0
    for i in range(kk):
        j = order[i]
        w = lam[j] - floor
        if w <= 0.0:
            break
        sw += w
        sx += w * (cand[j, 0] - ox)
        sy += w * (cand[j, 1] - oy)
        dth = cand[j, 2] - oth
        dth -= 2.0 * math.pi * math.floor((dth + math.pi) / (2.0 * math.pi))
        st += w * dth
    if not sw > 0.0:
        return False, ox, oy, oth
    return True, ox + sx / sw, oy + sy / sw, oth + st / sw


@njit(cache=True, inline="always")
def _weighted_cov(cand, lam, order, kk, x, y):
    """``(Σw, Σw dx², Σw dy², Σw dx dy)`` about ``(x, y)`` of the ``kk`` best candidates, weights
    ``λ_i - λ_(kk+1)``; of every candidate, unweighted, when all weights are 0."""
    floor = lam[order[kk]]
    sw = 0.0
    sxx = 0.0
    syy = 0.0
    sxy = 0.0
    for i in range(kk):
        j = order[i]
        w = lam[j] - floor
        if not w > 0.0:
            continue
        dx = cand[j, 0] - x
        dy = cand[j, 1] - y
        sw += w
        sxx += w * dx * dx
        syy += w * dy * dy
        sxy += w * dx * dy
    if not sw > 0.0:  # every candidate ties: the spread of all of them
        for j in range(lam.shape[0]):
            dx = cand[j, 0] - x
            dy = cand[j, 1] - y
            sxx += dx * dx
            syy += dy * dy
            sxy += dx * dy
        sw = lam.shape[0]
    return sw, sxx, syy, sxy


@njit(cache=True)
def landscape_var(cand, lam, k, order, x, y, res):
    """``(var, var_minor, direction)``: the position variance [m²] of a match read off its score
    landscape, the larger eigenvalue of the covariance about the read-out ``(x, y)`` of the ``k``
    best candidates of the last round (weighted as the top-mean read-out), plus the variance of a
    uniform error over a cell (``res² / 12``, the resolution of λ); the smaller eigenvalue and the
    larger one's direction [rad, grid frame]. A sharp peak gives the cell's floor; a flat top (a
    corridor, a featureless room) the spread of the candidates themselves."""
    n = lam.shape[0]
    kk = min(k, n - 1)
    for i in range(n):
        order[i] = i
    for r in range(kk + 1):  # partial selection of the kk + 1 best
        best = _first_max(order, lam, r)
        v = order[best]
        order[best] = order[r]
        order[r] = v
    sw, sxx, syy, sxy = _weighted_cov(cand, lam, order, kk, x, y)
    floor_var = res * res / 12.0
    a = sxx / sw
    b = syy / sw
    c = sxy / sw
    root = math.sqrt(0.25 * (a - b) * (a - b) + c * c)
    return (0.5 * (a + b) + root + floor_var, max(0.5 * (a + b) - root, 0.0) + floor_var,
            0.5 * math.atan2(2.0 * c, a - b))


@njit(cache=True, inline="always")
def _spread(motion, search):
    """``(σ_xy, σ_θ)`` of the candidates for the odometry increment (module docstring)."""
    d = py_hypot(motion.dx, motion.dy)
    a = abs(motion.dth)
    return (search.xy_base + search.xy_per_m * d + search.xy_per_rad * a,
            search.th_base + search.th_per_rad * a + search.th_per_m * d)


@njit(cache=True, inline="always")
def _region(motion, s_xy, grid):
    """The search region (global cells): the prediction's window grown by 4 sigma (candidates
    whose window falls outside, farther than ~4 sigma, are not scored), and its S_E scratch."""
    margin = int(math.ceil(4.0 * s_xy / grid.res)) + 1
    pred = np.empty((1, 3))
    pred[0, 0] = motion.x
    pred[0, 1] = motion.y
    pred[0, 2] = motion.th
    region = candidates_region(pred, grid.res, grid.size, margin)
    n_off = region[3] - grid.size + 1
    return region, ColumnSums(np.empty((n_off, region[2] + 1), dtype=np.int64), np.zeros(n_off, dtype=np.bool_))


@njit(cache=True)
def match(em, hits, motion, search, grid, scratch, counters, draws, guard):
    """The match of the returns ``hits`` (robot frame) around the prediction ``motion`` (module
    docstring) as a :class:`Match`; with ``guard`` its :class:`Landscape`."""
    keep, n_pts, n_known = _selected(em, hits, motion, search, grid)
    if n_pts < search.min_valid or em.logodds.size == 0:
        return Match(0.0, 0.0, False, n_pts, 0, motion.x, motion.y, motion.th, _no_landscape())
    if n_known < search.min_valid:
        return Match(0.0, 0.0, False, n_known, 0, motion.x, motion.y, motion.th, _no_landscape())
    s_xy, s_th = _spread(motion, search)
    pts = _cell_points(hits, keep, grid.res, grid.size)
    region, col = _region(motion, s_xy, grid)
    n_cand = search.n_candidates
    cand = np.empty((n_cand, 3))
    out = Scores(np.empty(n_cand), np.empty(n_cand), np.empty(n_cand))
    order = np.empty(n_cand, dtype=np.int64)
    bx, by, bth = motion.x, motion.y, motion.th
    best_lam = -np.inf
    lam_pred = c_pred = x_pred = c_best = x_best = 0.0
    scale = 1.0
    for r in range(search.rounds):
        _draw(cand, bx, by, bth, s_xy * scale, s_th * scale, search.halton, draws)
        tag0 = next_tags(scratch.tags, counters, grid.size, n_cand)
        score(em, region, pts, cand, grid, scratch.tags, tag0, col, out)
        lam = out.lam
        if r == 0:
            lam_pred = best_lam = lam[0]
            c_pred = c_best = out.s_me[0]
            x_pred = x_best = out.excess[0]
        k = 0
        for i in range(1, n_cand):
            if lam[i] > lam[k]:
                k = i
        if lam[k] > best_lam:
            best_lam, c_best, x_best = lam[k], out.s_me[k], out.excess[k]
            bx, by, bth = cand[k, 0], cand[k, 1], cand[k, 2]
        if search.top_mean:
            ok, tx, ty, tth = top_k_centroid(cand, lam, search.readout_k, order)
            if ok:
                bx, by, bth = tx, ty, tth
        bth = wrap(bth)
        scale *= search.round_shrink
    scored = search.rounds * n_cand
    land = _no_landscape()
    if guard:
        var, var_minor, direction = landscape_var(cand, out.lam, search.readout_k, order, bx, by, grid.res)
        land = Landscape(var, var_minor, direction, c_best, x_best, c_pred, x_pred, float(scored))
    if not best_lam > 0.0:
        return Match(best_lam, lam_pred, False, n_pts, scored, motion.x, motion.y, motion.th, land)
    return Match(best_lam, lam_pred, True, n_pts, scored, bx, by, bth, land)
