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
from collections import namedtuple

import numpy as np
from numba import njit

__all__ = [
    "scan_to_points",
    "window_origin",
    "WindowPose",
    "window_pose",
    "cell_units",
    "free_cells",
    "hit_cells",
    "stride_shift",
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


#: a pose in a window's continuous cell coordinates: cos and sin of its heading, its position and
#: its sensor's (the window's cell (0, 0) spans [0, 1)²)
WindowPose = namedtuple("WindowPose", ["c", "s", "xs", "ys", "su", "sv"])


@njit(cache=True)
def window_pose(x, y, theta, sensor_x, sensor_y, res, row0, col0):
    """The pose ``(x, y, theta)`` [m] with its sensor at ``(sensor_x, sensor_y)`` (robot frame) in the
    cell coordinates of the window whose cell (0, 0) is global cell ``(row0, col0)``."""
    c = math.cos(theta)
    s = math.sin(theta)
    xs = x / res - col0
    ys = y / res - row0
    return WindowPose(c, s, xs, ys, xs + (c * sensor_x - s * sensor_y) / res, ys + (s * sensor_x + c * sensor_y) / res)


@njit(cache=True)
def cell_units(points, res):
    """``(xs, ys)``: the points ``(n, 2)`` [m] in cell units, scaled before any rotation."""
    n = points.shape[0]
    px = np.empty(n)
    py = np.empty(n)
    for k in range(n):
        px[k] = points[k, 0] / res
        py[k] = points[k, 1] / res
    return px, py


@njit(cache=True)
def _mark(stamps, free_list, n_free, idx, stamp):
    if stamps[idx] != stamp:
        stamps[idx] = stamp
        free_list[n_free] = idx
        return n_free + 1
    return n_free


@njit(cache=True)
def free_cells(wp, pxs, pys, is_hit, free_frac, size, shift, stamps, stamp, free_list):
    """The window cells (index ``(i << shift) | j``) a beam passed through, each listed once in
    ``free_list`` (``stamps[idx] == stamp`` marks a listed cell); returns their number. The ray of
    return k runs from the sensor to its end point ``(pxs[k], pys[k])`` (robot frame, cell units),
    of which only the first ``free_frac[k]`` is traversed (see :func:`scan_to_points`), clipped to the
    window (Amanatides-Woo traversal); a return's own cell is not free."""
    hi_edge = size - 1e-9  # _clip_segment's window edge
    c, s, xs, ys, su, sv = wp
    n_free = 0
    for k in range(pxs.shape[0]):
        eu = xs + c * pxs[k] - s * pys[k]
        ev = ys + s * pxs[k] + c * pys[k]
        f = free_frac[k]
        if f <= 0.0:
            continue
        if f < 1.0:
            eu = su + f * (eu - su)
            ev = sv + f * (ev - sv)
        if 0.0 <= su <= hi_edge and 0.0 <= eu <= hi_edge and 0.0 <= sv <= hi_edge and 0.0 <= ev <= hi_edge:
            t0 = 0.0  # the segment lies inside the window: what _clip_segment returns, without its divisions
            t1 = 1.0
        else:
            ok, t0, t1 = _clip_segment(su, sv, eu, ev, float(size))
            if not ok:
                continue
        du = eu - su
        dv = ev - sv
        j = _floor_int(su + t0 * du)
        i = _floor_int(sv + t0 * dv)
        n_steps = abs(_floor_int(su + t1 * du) - j) + abs(_floor_int(sv + t1 * dv) - i)
        step_j = 1 if du > 0.0 else -1
        step_i = 1 if dv > 0.0 else -1
        t_delta_u = abs(1.0 / du) if du != 0.0 else np.inf
        t_max_u = (((j + 1 - su) / du) if du > 0.0 else ((j - su) / du)) if du != 0.0 else np.inf
        t_delta_v = abs(1.0 / dv) if dv != 0.0 else np.inf
        t_max_v = (((i + 1 - sv) / dv) if dv > 0.0 else ((i - sv) / dv)) if dv != 0.0 else np.inf
        for _ in range(n_steps):
            if 0 <= i < size and 0 <= j < size:
                n_free = _mark(stamps, free_list, n_free, (i << shift) | j, stamp)
            if t_max_u < t_max_v:
                j += step_j
                t_max_u += t_delta_u
            else:
                i += step_i
                t_max_v += t_delta_v
        # the last cell: free unless the ray ends there in a return
        if not (t1 >= 1.0 and is_hit[k] and f >= 1.0) and 0 <= i < size and 0 <= j < size:
            n_free = _mark(stamps, free_list, n_free, (i << shift) | j, stamp)
    return n_free


@njit(cache=True)
def hit_cells(wp, pxs, pys, is_hit, size, shift, counts, hit_list):
    """The window cells (index ``(i << shift) | j``) holding returns: their counts added to
    ``counts`` (all 0 on entry), each listed once in ``hit_list``; returns their number."""
    n_hit = 0
    for k in range(pxs.shape[0]):
        if not is_hit[k]:
            continue
        j = _floor_int(wp.xs + wp.c * pxs[k] - wp.s * pys[k])
        i = _floor_int(wp.ys + wp.s * pxs[k] + wp.c * pys[k])
        if 0 <= i < size and 0 <= j < size:
            idx = (i << shift) | j
            if counts[idx] == 0:
                hit_list[n_hit] = idx
                n_hit += 1
            counts[idx] += 1
    return n_hit


@njit(cache=True)
def stride_shift(size):
    """Smallest ``s`` with ``2**s >= size``: the row stride of window cell indices."""
    s = 0
    while (1 << s) < size:
        s += 1
    return s


@njit(cache=True)
def measurement_window(x, y, theta, rays, is_hit, free_frac, sensor_x, sensor_y, res, size):
    """Eq. (1) counts of one scan at pose ``(x, y, theta)`` on a ``size x size`` window.

    The window is centred on the pose's cell (global origin from :func:`window_origin` with
    ``half = size // 2``). Returns ``(row0, col0, hits, free)``: ``hits[i, j]`` = number n of returns
    in the cell, ``free[i, j]`` = some beam passed through the cell (:func:`free_cells`: the
    Amanatides-Woo traversal of the continuous segment sensor → end point, clipped to the window; a
    return's own cell is not marked). Eq. (1) then reads p = 0.5 + p_add·n where n > 0, p_min where
    free, 0.5 elsewhere.
    """
    row0, col0 = window_origin(x, y, res, size // 2)
    wp = window_pose(x, y, theta, sensor_x, sensor_y, res, row0, col0)
    pxs, pys = cell_units(rays, res)
    shift = stride_shift(size)
    mask = (1 << shift) - 1
    cells = np.empty(size * size, dtype=np.int32)
    n_free = free_cells(wp, pxs, pys, is_hit, free_frac, size, shift, np.zeros(size << shift, dtype=np.int32), 1,
                        cells)
    free = np.zeros((size, size), dtype=np.bool_)
    for t in range(n_free):
        free[cells[t] >> shift, cells[t] & mask] = True
    counts = np.zeros(size << shift, dtype=np.int32)
    n_hit = hit_cells(wp, pxs, pys, is_hit, size, shift, counts, cells)
    hits = np.zeros((size, size), dtype=np.int32)
    for t in range(n_hit):
        hits[cells[t] >> shift, cells[t] & mask] = counts[cells[t]]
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
