"""Sub-cell refinement of a matched pose (beyond the paper; ``SlamConfig.refine``).

λ of eq. (2) is piecewise constant in the pose on cells of ``cell_size_m``: the best of the random
candidates is only known to within about half a cell and, at 10 m range, half a degree of heading is
already one 0.1 m cell. On sparse real logs (one scan per metre, each new stretch of corridor
seen by a handful of scans) these per-scan errors add up to a slow heading drift. The refinement
starts from the pose read off the candidates and runs a few iterations of point-to-point ICP of the
scan's returns against the *hit centroids* of the EM's occupied cells:

* the EM keeps, per cell, the sum of the coordinates of every return merged into it and their
  count, so an occupied cell knows where inside it its surface lies (the cell's centroid of hits,
  kept beside the sums: :mod:`.emstore`);
* each return, at the current pose, is paired with the nearest centroid of an occupied cell (b_E
  of eq. 4, found in the bitmap, visited rows then columns ascending) among the
  ``(2·search_cells + 1)²`` cells around it, if that centroid is closer than ``max_pair_m``; the
  centroids around a return are kept while it stays in the same cell from one iteration to the
  next (the map does not change during ICP);
* the rigid motion that best maps the paired returns onto their centroids (closed form, least
  squares: Kabsch/Umeyama in 2-D, :func:`rigid_step`) is applied to the pose; repeat until the
  step is below 1e-5 m and 1e-6 rad or ``iterations`` are done.

The refined pose replaces the matched one only if there were at least ``min_pairs`` pairs in every
iteration and it moved by at most ``max_shift_cells`` cells and ``max_rotation_rad``
(:func:`refine_match`); otherwise the matched pose is kept. Written by hand: scipy's KD-trees would
rebuild a tree of the whole EM's centroids per scan, where the grid already is the spatial index.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from platoon_env.slam.fused.emstore import row_bits
from platoon_env.slam.fused.exact import ctz, py_hypot, wrap

__all__ = ["rigid_step", "icp", "refine_match"]

@njit(cache=True, inline="always")
def rigid_step(n, spx, spy, sqx, sqy, sxx, sxy, syx, syy, x, y, th):
    """``(x, y, th, ang, step)``: the pose moved by the least-squares rigid motion of ``n`` returns
    ``p`` onto their centroids ``q`` (from the sums ``Σp``, ``Σq`` and ``Σ p_a q_b``), the angle
    turned and the distance moved."""
    mpx, mpy, mqx, mqy = spx / n, spy / n, sqx / n, sqy / n
    # cross-covariance A = Σ (p - p̄)(q - q̄)^T; the best rotation is atan2(A01 - A10, A00 + A11)
    a00 = sxx - n * mpx * mqx
    a01 = sxy - n * mpx * mqy
    a10 = syx - n * mpy * mqx
    a11 = syy - n * mpy * mqy
    ang = math.atan2(a01 - a10, a00 + a11)
    ca = math.cos(ang)
    sa = math.sin(ang)
    tx = mqx - (ca * mpx - sa * mpy)
    ty = mqy - (sa * mpx + ca * mpy)
    nx = ca * x - sa * y + tx  # (R, t) applied to the pose: position R·(x, y) + t, heading + ang
    ny = sa * x + ca * y + ty
    return nx, ny, th + ang, ang, math.hypot(nx - x, ny - y)


@njit(cache=True, inline="always")
def _fill_neighbours(bits, cent, shape, nb_c, p, i0, j0, search):
    """The centroids with hits of the occupied cells around EM-array cell ``(i0, j0)`` (of an EM of
    ``shape``), in visiting order, into ``nb_c[p]``; returns their number."""
    h, w = shape
    m_c = 0
    j_lo = max(0, j0 - search)
    j_hi = min(w, j0 + search + 1)
    if j_lo < j_hi:
        for i in range(max(0, i0 - search), min(h, i0 + search + 1)):
            m = row_bits(bits, i, j_lo, j_hi)
            while m:
                j = j_lo + int(ctz(m))
                m &= m - np.uint64(1)
                cx = cent[i, j, 0]
                if cx == cx:  # not NaN: the cell has hits
                    nb_c[p, m_c, 0] = cx
                    nb_c[p, m_c, 1] = cent[i, j, 1]
                    m_c += 1
    return m_c


@njit(cache=True, inline="always")
def _nearest(nb_c, p, n, wx, wy, max2):
    """``(found, qx, qy)``: of return ``p``'s ``n`` neighbour centroids the one nearest to
    ``(wx, wy)``, if closer than ``sqrt(max2)``."""
    best = max2
    qx = 0.0
    qy = 0.0
    found = False
    for e in range(n):
        cx = nb_c[p, e, 0]
        cy = nb_c[p, e, 1]
        d2 = (cx - wx) * (cx - wx) + (cy - wy) * (cy - wy)
        if d2 < best:
            best = d2
            qx = cx
            qy = cy
            found = True
    return found, qx, qy


@njit(cache=True)
def icp(em, points, x0, y0, th0, res, refine):
    """Point-to-point ICP of ``points`` (robot frame) against the hit centroids of the occupied
    cells, from pose ``(x0, y0, th0)`` (module docstring). Returns ``(x, y, theta, ok)``; ``ok`` is
    False (the start pose returned) when an iteration had fewer than ``min_pairs`` pairs."""
    x, y, th = x0, y0, th0
    max2 = refine.max_pair * refine.max_pair
    search = refine.search_cells
    n_pts = points.shape[0]
    side = 2 * search + 1
    # per return: the centroids (with hits) of the occupied cells around the cell it fell in, their
    # number, that cell and whether it is filled in
    nb_c = np.empty((n_pts, side * side, 2))
    nb_n = np.zeros(n_pts, dtype=np.int64)
    nb_i = np.zeros(n_pts, dtype=np.int64)
    nb_j = np.zeros(n_pts, dtype=np.int64)
    nb_ok = np.zeros(n_pts, dtype=np.bool_)
    bits, cent, shape = em.bits, em.cent, em.logodds.shape
    em_row0 = em.origin[0]
    em_col0 = em.origin[1]
    for _ in range(refine.iterations):
        c = math.cos(th)
        s = math.sin(th)
        n = 0
        spx = spy = sqx = sqy = sxx = sxy = syx = syy = 0.0
        for p in range(n_pts):
            wx = x + c * points[p, 0] - s * points[p, 1]
            wy = y + s * points[p, 0] + c * points[p, 1]
            j0 = int(math.floor(wx / res)) - em_col0
            i0 = int(math.floor(wy / res)) - em_row0
            if not (nb_ok[p] and nb_i[p] == i0 and nb_j[p] == j0):
                nb_n[p] = _fill_neighbours(bits, cent, shape, nb_c, p, i0, j0, search)
                nb_i[p] = i0
                nb_j[p] = j0
                nb_ok[p] = True
            found, qx, qy = _nearest(nb_c, p, nb_n[p], wx, wy, max2)
            if found:
                n += 1
                spx += wx
                spy += wy
                sqx += qx
                sqy += qy
                sxx += wx * qx
                sxy += wx * qy
                syx += wy * qx
                syy += wy * qy
        if n < refine.min_pairs or n == 0:
            return x0, y0, th0, False
        x, y, th, ang, step = rigid_step(n, spx, spy, sqx, sqy, sxx, sxy, syx, syy, x, y, th)
        if abs(ang) < 1e-6 and step < 1e-5:
            break
    return x, y, th, True


@njit(cache=True, inline="always")
def refine_match(em, hits, x, y, th, res, refine):
    """``(x, y, th, refined)``: the accepted match ``(x, y, th)`` refined by :func:`icp`, or as it
    is when ICP fails or would move it farther than ``max_shift`` / turn it more than
    ``max_rot``."""
    rx, ry, rth, ok = icp(em, hits, x, y, th, res, refine)
    if ok and not (py_hypot(rx - x, ry - y) > refine.max_shift or abs(wrap(rth - th)) > refine.max_rot):
        return rx, ry, wrap(rth), True
    return x, y, th, False
