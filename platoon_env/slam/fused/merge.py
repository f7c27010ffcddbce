"""EM ← EM ⊕ measurement map of a scan (eqs. 1, 6-7), in place, with its bitmap and hit sums.

The same ray traversal and the same cells as :func:`~platoon_env.slam.kernels.measurement_window`
followed by :meth:`EnvironmentalMap.merge <platoon_env.slam.envmap.EnvironmentalMap.merge>`, but
the window's hit and free cells are collected in lists (:func:`~platoon_env.slam.kernels.free_cells`,
stamped scratch instead of two dense window arrays that would be cleared) so that only they are
visited, and the b_E bitmap is updated with them. With hit sums the returns are added to the sums
of their cells (growing the EM to cover them) and the centroids of the changed cells recomputed.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from platoon_env.slam.fused.emstore import ensure, set_bit, set_centroid
from platoon_env.slam.kernels import cell_units, free_cells, hit_cells, window_origin, window_pose

__all__ = ["Rays", "merge_scan"]

#: one scan as :func:`~platoon_env.slam.kernels.scan_to_points` returns it: the rays' end points
#: (robot frame [m], returns first), whether each ends in a return, the free fraction of each, the
#: number of returns
Rays = namedtuple("Rays", ["ends", "is_hit", "frac", "n_hits"])


@njit(cache=True, inline="always")
def _next_stamp(stamps, counters):
    """A stamp above every one in ``stamps`` (they start over, cleared, before they overflow)."""
    c = counters[0]
    stamp = c.stamp + 1
    if stamp >= 2**31 - 2:
        for q in range(stamps.shape[0]):
            stamps[q] = 0
        stamp = 1
    c.stamp = stamp
    return stamp


@njit(cache=True)
def _bayes(logodds, bits, i, j, d, lo, hi, l_occ):
    # eqs. (6)-(7) in log-odds, clamped (kernels.merge_window), and the cell's b_E bit
    v = logodds[i, j] + d
    if v < lo:
        v = lo
    elif v > hi:
        v = hi
    logodds[i, j] = v
    set_bit(bits, i, j, logodds[i, j] > l_occ)


@njit(cache=True, inline="always")
def _update_cells(em, grid, scanner, scratch, window, n_free, n_hit):
    """Eqs. (6)-(7) on the listed hit cells, then on the free cells without a hit, of the window
    whose cell (0, 0) is global cell ``window = (row0, col0)``; the hit counts are cleared."""
    shift = scratch.stride
    mask = (1 << shift) - 1
    counts = scratch.counts
    hit_list = scratch.hit_list
    free_list = scratch.free_list
    logodds, bits = em.logodds, em.bits
    oi = window[0] - em.origin[0]
    oj = window[1] - em.origin[1]
    lo = grid.lo_min
    hi = grid.lo_max
    l_occ = np.float32(grid.l_occ)
    d_hit = scanner.d_hit
    for t in range(n_hit):
        idx = hit_list[t]
        n = counts[idx]
        if n < d_hit.shape[0]:
            d = d_hit[n]
        else:
            p = 0.5 + scanner.p_add * n
            if p > grid.p_hit_max:
                p = grid.p_hit_max
            d = math.log(p / (1.0 - p))
        _bayes(logodds, bits, oi + (idx >> shift), oj + (idx & mask), d, lo, hi, l_occ)
    l_free = math.log(grid.p_min / (1.0 - grid.p_min))
    for t in range(n_free):
        idx = free_list[t]
        if counts[idx] == 0:
            _bayes(logodds, bits, oi + (idx >> shift), oj + (idx & mask), l_free, lo, hi, l_occ)
    for t in range(n_hit):
        counts[hit_list[t]] = 0


@njit(cache=True, inline="always")
def _add_hit_sums(em, rays, pose, grid):
    """``(em, grew)``: the returns at ``pose`` added to the hit sums of their cells
    (``EnvironmentalMap``'s bounding box and growth, the same arithmetic in one pass), and the
    centroids of the cells they changed."""
    x, y, theta = pose[0], pose[1], pose[2]
    c = math.cos(theta)
    s = math.sin(theta)
    res = grid.res
    n_hits = rays.n_hits
    ends = rays.ends
    wxs = np.empty(n_hits)
    wys = np.empty(n_hits)
    gjs = np.empty(n_hits, dtype=np.int64)
    gis = np.empty(n_hits, dtype=np.int64)
    c_lo = r_lo = np.int64(1 << 62)
    c_hi = r_hi = np.int64(-(1 << 62))
    for p in range(n_hits):
        wx = x + c * ends[p, 0] - s * ends[p, 1]
        wy = y + s * ends[p, 0] + c * ends[p, 1]
        j = int(math.floor(wx / res))
        i = int(math.floor(wy / res))
        wxs[p], wys[p], gjs[p], gis[p] = wx, wy, j, i
        c_lo, c_hi, r_lo, r_hi = min(c_lo, j), max(c_hi, j), min(r_lo, i), max(r_hi, i)
    em, grew = ensure(em, grid, r_lo, c_lo, r_hi - r_lo + 1, c_hi - c_lo + 1)
    sums, cent, origin = em.sums, em.cent, em.origin
    h_em, w_em = em.logodds.shape
    for p in range(n_hits):
        i = gis[p] - origin[0]
        j = gjs[p] - origin[1]
        if 0 <= i < h_em and 0 <= j < w_em:
            sums[i, j, 0] += wxs[p]
            sums[i, j, 1] += wys[p]
            sums[i, j, 2] += 1.0
            # the cell's centroid, once its run of consecutive returns is complete (a cell visited
            # again later is updated again then)
            if p + 1 == n_hits or gis[p + 1] != gis[p] or gjs[p + 1] != gjs[p]:
                set_centroid(cent, sums, i, j)
    return em, grew


@njit(cache=True)
def merge_scan(em, rays, scanner, pose, grid, scratch, counters):
    """``(em, grew)``: the scan ``rays`` of ``scanner`` merged into the EM at ``pose`` (grid frame;
    module docstring); new EM arrays when the map grew."""
    res = grid.res
    size = grid.size
    x, y = pose[0], pose[1]
    row0, col0 = window_origin(x, y, res, size // 2)
    em, grew = ensure(em, grid, row0, col0, size, size)
    stamp = _next_stamp(scratch.stamps, counters)
    wp = window_pose(x, y, pose[2], scanner.mount_x, scanner.mount_y, res, row0, col0)
    pxs, pys = cell_units(rays.ends, res)  # the end points in cell units, once for the free and the hit pass
    n_free = free_cells(wp, pxs, pys, rays.is_hit, rays.frac, size, scratch.stride, scratch.stamps, stamp,
                        scratch.free_list)
    n_hit = hit_cells(wp, pxs, pys, rays.is_hit, size, scratch.stride, scratch.counts, scratch.hit_list)
    _update_cells(em, grid, scanner, scratch, (row0, col0), n_free, n_hit)
    if grid.has_sums and rays.n_hits > 0:
        em, grew_sums = _add_hit_sums(em, rays, pose, grid)
        grew = grew or grew_sums
    return em, grew
