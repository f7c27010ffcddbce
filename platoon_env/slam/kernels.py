"""Compiled (numba) hot loops of the SLAM estimator. Pure functions on arrays; no classes.

Grid convention shared by every kernel: the world is tiled by square cells of ``res`` metres
anchored at the world origin; the *global* cell of a point ``(x, y)`` is
``(row, col) = (floor(y / res), floor(x / res))``. Maps store a rectangle of global cells by the
global index of their cell ``(0, 0)`` (``row0``, ``col0``), so the EM and every measurement map are
aligned cell for cell. Points are scaled to cell units *before* rotation, with the same arithmetic
in every kernel, so a point falls in the same cell whichever kernel maps it (the λ of the compiled
update, :mod:`platoon_env.slam.fused`, and the measurement map of :func:`measurement_window` agree).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "scan_to_points",
    "window_origin",
    "measurement_window",
    "merge_window",
    "lambda_from_sums",
    "candidates_region",
    "known_points_mask",
    "scan_hits",
]


@njit(cache=True, inline="always")
def _floor_int(u):
    return int(math.floor(u))


@njit(cache=True)
def scan_to_points(ranges, cos_b, sin_b, mount_x, mount_y, min_range, max_range, free_on_no_return,
                   free_margin, surface_margin):
    """Classify readings and project them into the robot frame.

    Returns ``(rays, is_hit, free_frac, n_hits)``: ``rays`` is ``(n_rays, 2)`` end points [m] in the
    robot frame, returns first (``rays[:n_hits]``), then (if ``free_on_no_return``) the no-return
    beams cut at ``max_range``; NaN, negative and ``<= min_range`` readings are dropped.
    ``free_frac[k]`` is the fraction of the sensor → end segment of ray k that counts as passed
    through (free): 1 for no-returns; for a return at range r, ``1 - margin / r`` (at least 0) with

        margin = free_margin + surface_margin / max(sin(alpha), 0.01)

    where alpha is the incidence angle between the beam and the surface it hits, estimated from the
    neighbouring returns (beams b-1, b+1). Near grazing incidence the last ``cell / sin(alpha)``
    metres of a beam run inside the cells of the very surface it hits; with ``surface_margin`` =
    one cell [m] those cells are not cleared. ``surface_margin = 0`` disables the estimate.
    """
    n = ranges.shape[0]
    rays = np.empty((n, 2), dtype=np.float64)
    is_hit = np.zeros(n, dtype=np.bool_)
    frac = np.ones(n, dtype=np.float64)
    valid = np.empty(n, dtype=np.bool_)
    for b in range(n):
        r = ranges[b]
        valid[b] = r > min_range and r < max_range  # False for NaN
    k = 0
    for b in range(n):
        if not valid[b]:
            continue
        r = ranges[b]
        ex = mount_x + r * cos_b[b]
        ey = mount_y + r * sin_b[b]
        rays[k, 0] = ex
        rays[k, 1] = ey
        is_hit[k] = True
        margin = free_margin
        if surface_margin > 0.0:
            lo = b - 1 if b > 0 and valid[b - 1] else b
            hi = b + 1 if b + 1 < n and valid[b + 1] else b
            # 1 / sin(alpha) = |t| / |d x t| for the beam direction d and the surface tangent t
            inv_sin = 1.0
            if hi != lo:
                tx = ranges[hi] * cos_b[hi] - ranges[lo] * cos_b[lo]
                ty = ranges[hi] * sin_b[hi] - ranges[lo] * sin_b[lo]
                cross = abs(cos_b[b] * ty - sin_b[b] * tx)
                tn = math.sqrt(tx * tx + ty * ty)
                inv_sin = tn / cross if cross > 0.01 * tn else 100.0
            margin += surface_margin * inv_sin
        f = 1.0 - margin / r
        frac[k] = f if f > 0.0 else 0.0
        k += 1
    n_hits = k
    if free_on_no_return:
        for b in range(n):
            r = ranges[b]
            if r >= max_range:  # +inf included, NaN excluded
                rays[k, 0] = mount_x + max_range * cos_b[b]
                rays[k, 1] = mount_y + max_range * sin_b[b]
                k += 1
    return rays[:k].copy(), is_hit[:k].copy(), frac[:k].copy(), n_hits


@njit(cache=True)
def window_origin(x, y, res, half):
    """Global ``(row0, col0)`` of the window whose cell ``(half, half)`` holds the point ``(x, y)``."""
    return _floor_int(y / res) - half, _floor_int(x / res) - half


@njit(cache=True)
def _clip_segment(u0, v0, u1, v1, size):
    """Liang-Barsky clip of the segment (u0,v0)->(u1,v1) to [0, size)^2. Returns (ok, t0, t1)."""
    t0 = 0.0
    t1 = 1.0
    du = u1 - u0
    dv = v1 - v0
    hi = size - 1e-9
    for p, q in ((-du, u0), (du, hi - u0), (-dv, v0), (dv, hi - v0)):
        if p == 0.0:
            if q < 0.0:
                return False, 0.0, 0.0
        else:
            t = q / p
            if p < 0.0:
                if t > t1:
                    return False, 0.0, 0.0
                if t > t0:
                    t0 = t
            else:
                if t < t0:
                    return False, 0.0, 0.0
                if t < t1:
                    t1 = t
    return True, t0, t1


@njit(cache=True)
def measurement_window(x, y, theta, rays, is_hit, free_frac, sensor_x, sensor_y, res, size):
    """Eq. (1) counts of one scan at pose ``(x, y, theta)`` on a ``size x size`` window.

    The window is centred on the pose's cell (global origin from :func:`window_origin` with
    ``half = size // 2``). Returns ``(row0, col0, hits, free)``: ``hits[i, j]`` = number n of returns
    in the cell, ``free[i, j]`` = some beam passed through the cell (Amanatides-Woo traversal of
    the continuous segment sensor → end point, clipped to the window; a return's own cell is not
    marked). Only the first ``free_frac[k]`` of each segment is traversed (see
    :func:`scan_to_points`). Eq. (1) then reads p = 0.5 + p_add·n where n > 0, p_min where free, 0.5 elsewhere.
    """
    half = size // 2
    row0, col0 = window_origin(x, y, res, half)
    hits = np.zeros((size, size), dtype=np.int32)
    free = np.zeros((size, size), dtype=np.bool_)
    c = math.cos(theta)
    s = math.sin(theta)
    xs = x / res - col0
    ys = y / res - row0
    su = xs + (c * sensor_x - s * sensor_y) / res
    sv = ys + (s * sensor_x + c * sensor_y) / res
    for k in range(rays.shape[0]):
        px = rays[k, 0] / res
        py = rays[k, 1] / res
        eu = xs + c * px - s * py
        ev = ys + s * px + c * py
        f = free_frac[k]
        if f <= 0.0:
            continue
        if f < 1.0:
            eu = su + f * (eu - su)
            ev = sv + f * (ev - sv)
        ok, t0, t1 = _clip_segment(su, sv, eu, ev, float(size))
        if not ok:
            continue
        du = eu - su
        dv = ev - sv
        au = su + t0 * du
        av = sv + t0 * dv
        bu = su + t1 * du
        bv = sv + t1 * dv
        end_inside = t1 >= 1.0
        ends_in_return = is_hit[k] and f >= 1.0
        j = _floor_int(au)
        i = _floor_int(av)
        je = _floor_int(bu)
        ie = _floor_int(bv)
        n_steps = abs(je - j) + abs(ie - i)
        step_j = 1 if du > 0.0 else -1
        step_i = 1 if dv > 0.0 else -1
        if du != 0.0:
            t_delta_u = abs(1.0 / du)
            t_max_u = ((j + 1 - su) / du) if du > 0.0 else ((j - su) / du)
        else:
            t_delta_u = np.inf
            t_max_u = np.inf
        if dv != 0.0:
            t_delta_v = abs(1.0 / dv)
            t_max_v = ((i + 1 - sv) / dv) if dv > 0.0 else ((i - sv) / dv)
        else:
            t_delta_v = np.inf
            t_max_v = np.inf
        for _ in range(n_steps):
            if 0 <= i < size and 0 <= j < size:
                free[i, j] = True
            if t_max_u < t_max_v:
                j += step_j
                t_max_u += t_delta_u
            else:
                i += step_i
                t_max_v += t_delta_v
        # last cell: free unless the ray ends there in a return
        if not (end_inside and ends_in_return) and 0 <= i < size and 0 <= j < size:
            free[i, j] = True
    for k in range(rays.shape[0]):
        if not is_hit[k]:
            continue
        px = rays[k, 0] / res
        py = rays[k, 1] / res
        j = _floor_int(xs + c * px - s * py)
        i = _floor_int(ys + s * px + c * py)
        if 0 <= i < size and 0 <= j < size:
            hits[i, j] += 1
    return row0, col0, hits, free


@njit(cache=True)
def merge_window(logodds, em_row0, em_col0, win_row0, win_col0, hits, free, p_add, p_hit_max, p_min,
                 lo, hi):
    """Eqs. (6)-(7) on the cells of a measurement map, in log-odds, in place.

    ``S = pM/(1-pM) · pE/(1-pE)`` and ``p_new = S/(1+S)`` is ``l_new = logit(pM) + l_E``; cells with
    p_M = 0.5 (outside the sensed area) have logit 0 and are left alone. The result is clamped to
    ``[lo, hi]``. The window must lie inside the EM array (the caller grows the EM first).
    """
    size_i, size_j = hits.shape
    oi = win_row0 - em_row0
    oj = win_col0 - em_col0
    l_free = math.log(p_min / (1.0 - p_min))
    for i in range(size_i):
        for j in range(size_j):
            n = hits[i, j]
            if n > 0:
                p = 0.5 + p_add * n
                if p > p_hit_max:
                    p = p_hit_max
                d = math.log(p / (1.0 - p))
            elif free[i, j]:
                d = l_free
            else:
                continue
            v = logodds[oi + i, oj + j] + d
            if v < lo:
                v = lo
            elif v > hi:
                v = hi
            logodds[oi + i, oj + j] = v


@njit(cache=True)
def lambda_from_sums(s_m, s_e, s_me, n):
    """Eq. (2) from sums over the N window cells of binary maps (eqs. 3-5).

    With ``S_M = Σb_M``, ``S_E = Σb_E``, ``S_ME = Σb_M b_E`` and ``b̄ = (S_M + S_E)/(2N)``:
    numerator ``S_ME - b̄(S_M + S_E) + N b̄²`` and, for binary b, ``Σ(b - b̄)² = S(1 - 2b̄) + N b̄²``.
    Returns 0 when either variance vanishes (degenerate window).
    """
    nf = float(n)
    b = (s_m + s_e) / (2.0 * nf)
    nb2 = nf * b * b
    num = s_me - b * (s_m + s_e) + nb2
    vm = s_m * (1.0 - 2.0 * b) + nb2
    ve = s_e * (1.0 - 2.0 * b) + nb2
    if vm <= 1e-12 * nf or ve <= 1e-12 * nf:
        return 0.0
    return num / math.sqrt(vm * ve)


@njit(cache=True)
def candidates_region(candidates, res, size, margin):
    """``(rmin, cmin, hr, wr)``: bounding box of the candidates' windows grown by ``margin`` cells."""
    half = size // 2
    rmin = 1 << 62
    cmin = 1 << 62
    rmax = -(1 << 62)
    cmax = -(1 << 62)
    for k in range(candidates.shape[0]):
        r0, c0 = window_origin(candidates[k, 0], candidates[k, 1], res, half)
        rmin = min(rmin, r0)
        cmin = min(cmin, c0)
        rmax = max(rmax, r0)
        cmax = max(cmax, c0)
    return rmin - margin, cmin - margin, rmax - rmin + size + 2 * margin, cmax - cmin + size + 2 * margin


@njit(cache=True)
def known_points_mask(logodds, em_row0, em_col0, points, x, y, theta, res, l_free, l_occ):
    """True for the points (robot frame) that land, at pose (x, y, theta), on an EM cell that is
    decided: occupied (``logodds > l_occ``) or free (``logodds < l_free``)."""
    n = points.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    h, w = logodds.shape
    c = math.cos(theta)
    s = math.sin(theta)
    xs = x / res
    ys = y / res
    for p in range(n):
        px = points[p, 0] / res
        py = points[p, 1] / res
        j = _floor_int(xs + c * px - s * py) - em_col0
        i = _floor_int(ys + s * px + c * py) - em_row0
        if 0 <= i < h and 0 <= j < w and (logodds[i, j] > l_occ or logodds[i, j] < l_free):
            out[p] = True
    return out


@njit(cache=True)
def scan_hits(ranges, cos_b, sin_b, mount_x, mount_y, min_range, max_range):
    """The returns of a scan (``min_range < r < max_range``), ``(n, 2)`` in the robot frame, in
    beam order: the ``hits`` part of :func:`scan_to_points` without the free-space rays."""
    n = ranges.shape[0]
    out = np.empty((n, 2), dtype=np.float64)
    k = 0
    for b in range(n):
        r = ranges[b]
        if r > min_range and r < max_range:  # False for NaN
            out[k, 0] = mount_x + r * cos_b[b]
            out[k, 1] = mount_y + r * sin_b[b]
            k += 1
    return out[:k].copy()
