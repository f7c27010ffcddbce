"""Exact Euclidean distance transform of an occupancy grid, compiled.

:func:`distance_to_blocked_cells` gives what ``scipy.ndimage.distance_transform_edt(~blocked)``
gives — the same float64 values, bit for bit (both are the square root of the same integer squared
distance; ``tests/test_maps.py`` compares them) — about 3x faster. Written by hand because it sits on
the reset path of the procedural scenario: every new random map needs its distance field (the route
clearance check, the ray caster's marcher, the pedestrians), and scipy's transform, which also
builds the nearest-cell index field, was ~60 % of making a map (9 of 15 ms for 440 x 600 cells).

Method (Felzenszwalb & Huttenlocher, "Distance transforms of sampled functions", 2012): an exact
1-D distance down each column, then along each row the lower envelope of the parabolas
``g(p)^2 + (q - p)^2``. Breakpoints are computed in float64 from integers; a breakpoint that rounding
could move across an integer would be one where two parabolas tie, so the minimum is exact.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["distance_to_blocked_cells"]


@njit(cache=True, nogil=True)
def _row_envelope(f, n, v, z, out_row):
    """``out_row[q] = sqrt(min_p f[p] + (q - p)^2)`` for ``q < n`` (``f`` squared column distances,
    ``inf`` where a column has no blocked cell); ``v``, ``z`` are scratch of sizes ``n``, ``n + 1``."""
    k = -1
    for q in range(n):
        fq = f[q]
        if fq == np.inf:
            continue
        s = -np.inf
        while k >= 0:
            p = v[k]
            s = ((fq + q * q) - (f[p] + p * p)) / (2.0 * (q - p))
            if s <= z[k]:
                k -= 1
                s = -np.inf
            else:
                break
        k += 1
        v[k] = q
        z[k] = s
        z[k + 1] = np.inf
    if k < 0:  # no blocked cell in any column
        for q in range(n):
            out_row[q] = np.inf
        return
    k = 0
    for q in range(n):
        while z[k + 1] < q:
            k += 1
        p = v[k]
        out_row[q] = np.sqrt((q - p) * (q - p) + f[p])


@njit(cache=True, nogil=True)
def _edt(blocked, out):
    h, w = blocked.shape
    g = np.empty((h, w))
    for j in range(w):  # down the columns, row by row (contiguous)
        g[0, j] = 0.0 if blocked[0, j] else np.inf
    for i in range(1, h):
        for j in range(w):
            g[i, j] = 0.0 if blocked[i, j] else g[i - 1, j] + 1.0
    for i in range(h - 2, -1, -1):
        for j in range(w):
            up = g[i + 1, j] + 1.0
            if up < g[i, j]:
                g[i, j] = up
    f = np.empty(w)
    v = np.empty(w, dtype=np.int64)
    z = np.empty(w + 1)
    for i in range(h):
        for j in range(w):
            f[j] = g[i, j] * g[i, j]
        _row_envelope(f, w, v, z, out[i])


def distance_to_blocked_cells(blocked: np.ndarray) -> np.ndarray:
    """Euclidean distance [cells], float64, from each cell centre to the nearest blocked cell
    centre (0 on blocked cells) of a 2-D bool grid with at least one blocked cell."""
    b = np.ascontiguousarray(blocked, dtype=np.bool_)
    if b.ndim != 2 or not b.any():
        raise ValueError(f"blocked must be a 2-D grid with a blocked cell, got shape {b.shape} "
                         f"with {int(b.sum())} blocked")
    out = np.empty(b.shape)
    _edt(b, out)
    return out
