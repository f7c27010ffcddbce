"""Sub-cell refinement of a matched pose (beyond the paper; ``SlamConfig.refine_iterations``).

λ of eq. (2) is piecewise constant in the pose on cells of ``cell_size_m``: the best of the random
candidates is only known to within about half a cell and, at 10 m range, half a degree of heading is
already one 0.1 m cell. On sparse real logs (one scan per metre, each new stretch of corridor
seen by a handful of scans) these per-scan errors add up to a slow heading drift. The refinement
starts from the pose read off the candidates and runs a few iterations of point-to-point ICP of the
scan's returns against the *hit centroids* of the EM's occupied cells:

* the EM keeps, per cell, the sum of the coordinates of every return merged into it and their
  count (:meth:`EnvironmentalMap.add_hits`), so an occupied cell knows where inside it its surface
  lies (the cell's centroid of hits);
* each return, at the current pose, is paired with the nearest centroid of an occupied cell
  (b_E of eq. 4) among the ``(2·refine_search_cells + 1)²`` cells around it, if that centroid is
  closer than ``refine_max_pair_m``;
* the rigid motion that best maps the paired returns onto their centroids (closed form, least
  squares: Kabsch/Umeyama in 2-D) is applied to the pose; repeat until the step is below 1e-5 m and
  1e-6 rad or ``refine_iterations`` are done.

The refined pose replaces the matched one only if there were at least ``refine_min_pairs`` pairs in
every iteration and it moved by at most ``refine_max_shift_cells`` cells and
``refine_max_rotation_rad``; otherwise the matched pose is kept. This is written by hand (about 60
lines of numba): scipy's KD-trees would rebuild a tree of the whole EM's centroids per scan, where
the grid already is the spatial index.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from platoon_env.slam._se2 import wrap
from platoon_env.slam.config import SlamConfig

__all__ = ["accumulate_hit_sums", "icp_to_centroids", "refine_pose"]


@njit(cache=True)
def accumulate_hit_sums(sums, em_row0, em_col0, points, x, y, theta, res):
    """Add the returns ``points`` (robot frame, ``(n, 2)``) seen from pose (x, y, theta) to the
    per-cell sums ``sums[i, j] = (Σx, Σy, n)`` (grid frame [m]; array cell ``(i, j)`` is global cell
    ``(em_row0 + i, em_col0 + j)``), in place. Returns outside the array are skipped."""
    h, w = sums.shape[0], sums.shape[1]
    c = math.cos(theta)
    s = math.sin(theta)
    for p in range(points.shape[0]):
        wx = x + c * points[p, 0] - s * points[p, 1]
        wy = y + s * points[p, 0] + c * points[p, 1]
        j = int(math.floor(wx / res)) - em_col0
        i = int(math.floor(wy / res)) - em_row0
        if 0 <= i < h and 0 <= j < w:
            sums[i, j, 0] += wx
            sums[i, j, 1] += wy
            sums[i, j, 2] += 1.0


@njit(cache=True)
def icp_to_centroids(logodds, sums, em_row0, em_col0, l_occ, points, x0, y0, th0, res, search, max_pair_m,
                     iterations, min_pairs):
    """Point-to-point ICP of ``points`` (robot frame) against the hit centroids of the occupied cells
    (``logodds > l_occ`` and at least one hit), starting at pose (x0, y0, th0); see the module
    docstring. Returns ``(x, y, theta, ok, n_pairs)``; ``ok`` is False (and the start pose returned)
    when an iteration had fewer than ``min_pairs`` pairs. ``n_pairs`` is the last iteration's count."""
    h, w = logodds.shape
    x, y, th = x0, y0, th0
    max2 = max_pair_m * max_pair_m
    n_pairs = 0
    for _ in range(iterations):
        c = math.cos(th)
        s = math.sin(th)
        n = 0
        spx = 0.0
        spy = 0.0
        sqx = 0.0
        sqy = 0.0
        sxx = 0.0  # Σ px qx
        sxy = 0.0  # Σ px qy
        syx = 0.0  # Σ py qx
        syy = 0.0  # Σ py qy
        for p in range(points.shape[0]):
            wx = x + c * points[p, 0] - s * points[p, 1]
            wy = y + s * points[p, 0] + c * points[p, 1]
            j0 = int(math.floor(wx / res)) - em_col0
            i0 = int(math.floor(wy / res)) - em_row0
            best = max2
            qx = 0.0
            qy = 0.0
            found = False
            for i in range(max(0, i0 - search), min(h, i0 + search + 1)):
                for j in range(max(0, j0 - search), min(w, j0 + search + 1)):
                    cnt = sums[i, j, 2]
                    if cnt > 0.0 and logodds[i, j] > l_occ:
                        cx = sums[i, j, 0] / cnt
                        cy = sums[i, j, 1] / cnt
                        d2 = (cx - wx) * (cx - wx) + (cy - wy) * (cy - wy)
                        if d2 < best:
                            best = d2
                            qx = cx
                            qy = cy
                            found = True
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
        n_pairs = n
        if n < min_pairs or n == 0:
            return x0, y0, th0, False, n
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
        # apply (R, t) to the pose: position R·(x, y) + t, heading + ang
        nx = ca * x - sa * y + tx
        ny = sa * x + ca * y + ty
        step = math.hypot(nx - x, ny - y)
        x, y, th = nx, ny, th + ang
        if abs(ang) < 1e-6 and step < 1e-5:
            break
    return x, y, th, True, n_pairs


def refine_pose(em, hits_xy_m: np.ndarray, pose, config: SlamConfig) -> tuple[np.ndarray, bool]:
    """``(pose, refined)``: the matched ``pose`` (grid frame) refined by :func:`icp_to_centroids`
    against ``em`` (which must keep hit sums), or the matched pose unchanged with ``refined=False``
    when the refinement is off, the EM has no hit sums, there were too few pairs, or the refined
    pose moved farther than the configured limits."""
    start = np.asarray(pose, dtype=np.float64)
    sums = em.hit_sums
    if config.refine_iterations <= 0 or sums is None or em.is_empty:
        return start.copy(), False
    pts = np.ascontiguousarray(hits_xy_m, dtype=np.float64).reshape(-1, 2)
    x, y, th, ok, _ = icp_to_centroids(em.logodds, sums, em.row0, em.col0, np.float32(config.logodds_occupied),
                                       pts, float(start[0]), float(start[1]), float(start[2]),
                                       config.cell_size_m, config.refine_search_cells, config.refine_max_pair_m,
                                       config.refine_iterations, config.refine_min_pairs)
    if not ok:
        return start.copy(), False
    if math.hypot(x - start[0], y - start[1]) > config.refine_max_shift_cells * config.cell_size_m \
            or abs(wrap(th - start[2])) > config.refine_max_rotation_rad:
        return start.copy(), False
    return np.array([x, y, wrap(th)]), True
