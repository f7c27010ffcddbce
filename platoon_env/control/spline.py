"""The smoothing cubic spline of §4.1: fitted by FITPACK, sampled by a compiled de Boor evaluation.

The fit is FITPACK's ``parcur`` (the routine behind ``scipy.interpolate.splprep``) called directly,
with exactly the arguments ``splprep(..., u=chord, k=degree, s=s_param)`` passes, so the knots and
coefficients are those of ``splprep`` bit for bit; skipping ``splprep``'s Python wrapper takes the
fit from ~11 us to ~5 us. The evaluation — points, first and second derivatives at evenly spaced
parameter values, heading and curvature — is a hand-written numba kernel (Cox-de Boor recursion
for the k + 1 B-splines that are non-zero at a parameter, and their derivatives), because the
batched simulator evaluates hundreds of splines per step and ``BSpline.__call__`` costs ~20 us a
call from Python; it agrees with ``scipy.interpolate.BSpline`` to ~1e-15 m (test_control.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.interpolate import _fitpack

__all__ = ["parcur_fit", "bspline_basis", "sample_spline", "MAX_DEGREE"]

MAX_DEGREE = 3  # cubic


def parcur_fit(knots_xy: np.ndarray, chord: np.ndarray, smoothing: float, degree: int,
               weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """FITPACK ``parcur``: smoothing spline of ``degree`` through the points ``knots_xy`` ``(m, 2)``
    at the parameter values ``chord`` ``(m,)`` (increasing) with smoothing factor ``smoothing``
    (the bound on the sum of squared residuals). Returns ``(t, c)``: the knot vector ``(n,)`` and
    the coefficients ``(n - degree - 1, 2)`` (x and y columns).

    Same computation as ``scipy.interpolate.splprep([x, y], u=chord, k=degree, s=smoothing)``.
    ``weights``: ``m`` ones (pass a preallocated array to save the allocation).
    """
    m = knots_xy.shape[0]
    w = np.ones(m) if weights is None else weights
    nest = max(m + 2 * degree, 2 * degree + 3)
    u = np.array(chord, dtype=np.float64)
    t, c, out = _fitpack._parcur(np.ravel(knots_xy), w, u, float(u[0]), float(u[-1]), int(degree), 0, 1,
                                 float(smoothing), np.zeros(0), nest, np.zeros(0), np.zeros(0, dtype=np.int32), 0)
    if out["ier"] > 3:  # 10: bad input (FITPACK's documented error code); 1-3: warnings splprep also accepts
        raise ValueError(f"FITPACK parcur failed (ier={out['ier']}) on {m} knots")
    n = t.shape[0]
    return t, np.ascontiguousarray(c.reshape(2, n - degree - 1).T)


@njit(cache=True)
def _find_interval(t, k, x, prev):
    """Index ``l`` with ``t[l] <= x < t[l + 1]`` among the spline's inner knot intervals
    (``k <= l < n - k - 1``); ``x`` at the right end belongs to the last interval."""
    n = t.shape[0] - k - 1
    l = prev if k < prev < n else k
    while x < t[l] and l != k:
        l -= 1
    l += 1
    while x >= t[l] and l != n:
        l += 1
    return l - 1


@njit(cache=True, inline="always")
def _raise_degree(t, x, ell, j, h, work):
    """One step of the triangular recursion: B-splines of degree ``j - 1`` in ``h[:j]`` become those
    of degree ``j`` in ``h[:j + 1]``."""
    for q in range(j):
        work[q] = h[q]
    h[0] = 0.0
    for q in range(1, j + 1):
        right = t[ell + q]
        left = t[ell + q - j]
        if right == left:
            h[q] = 0.0
            continue
        w = work[q - 1] / (right - left)
        h[q - 1] += w * (right - x)
        h[q] = w * (x - left)


@njit(cache=True, inline="always")
def _differentiate(t, ell, j, h, work):
    """One differencing step: ``h[:j]`` (a derivative of the degree ``j - 1`` B-splines) becomes the
    next derivative of the degree ``j`` B-splines in ``h[:j + 1]``."""
    for q in range(j):
        work[q] = h[q]
    h[0] = 0.0
    for q in range(1, j + 1):
        right = t[ell + q]
        left = t[ell + q - j]
        if right == left:
            h[q] = 0.0
            continue
        w = j * work[q - 1] / (right - left)
        h[q - 1] -= w
        h[q] = w


@njit(cache=True)
def bspline_basis(t, k, x, ell, nu, out, work):
    """Values at ``x`` of the ``nu``-th derivative of the ``k + 1`` B-splines of degree ``k`` that
    are non-zero on the knot interval ``ell``, written to ``out[:k + 1]`` (``work`` is scratch of at
    least ``k + 1``). Cox-de Boor: B-splines of degree ``k - nu`` by the triangular recursion, then
    ``nu`` differencing steps ``d/dx B_{i,j} = j (B_{i,j-1}/(t_{i+j}-t_i) - B_{i+1,j-1}/(t_{i+j+1}-t_{i+1}))``."""
    out[0] = 1.0
    for j in range(1, k - nu + 1):
        _raise_degree(t, x, ell, j, out, work)
    for j in range(k - nu + 1, k + 1):
        _differentiate(t, ell, j, out, work)


@njit(cache=True)
def sample_spline(t, c, k, u_end, n_samples, max_curvature, out_x, out_y, out_heading, out_curvature):
    """Sample the parametric spline ``(t, c)`` of degree ``k`` (``c`` ``(n - k - 1, 2)``) at
    ``n_samples`` evenly spaced parameters from 0 to ``u_end``: positions, heading
    ``atan2(y', x')`` and curvature ``(x' y'' - y' x'') / max(x'^2 + y'^2, 1e-12)^1.5`` clamped to
    ``±max_curvature``, into the ``out_*`` arrays (at least ``n_samples`` long).

    The value and both derivatives come from one triangular recursion (the degree ``k - 2`` and
    ``k - 1`` levels are kept and differenced): the same operations as :func:`bspline_basis` for
    ``nu = 0, 1, 2``."""
    h0 = np.empty(k + 1)
    h1 = np.empty(k + 1)
    h2 = np.empty(k + 1)
    work = np.empty(k + 1)
    ell = k
    step = u_end / (n_samples - 1) if n_samples > 1 else 0.0
    for i in range(n_samples):
        # parameters as numpy.linspace(0, u_end, n_samples) computes them
        u = 0.0 + i * step if i < n_samples - 1 else u_end
        ell = _find_interval(t, k, u, ell)
        h0[0] = 1.0
        for j in range(1, k + 1):
            if j == k - 1:
                for q in range(j):
                    h2[q] = h0[q]
            if j == k:
                for q in range(j):
                    h1[q] = h0[q]
            _raise_degree(t, u, ell, j, h0, work)
        if k == 1:
            h2[0] = 1.0
        _differentiate(t, ell, k, h1, work)  # first derivative of the degree-k B-splines
        for j in range(k - 1, k + 1):  # second derivative
            _differentiate(t, ell, j, h2, work)
        px = py = dx = dy = ddx = ddy = 0.0
        for a in range(k + 1):
            cx = c[ell + a - k, 0]
            cy = c[ell + a - k, 1]
            px = px + cx * h0[a]
            py = py + cy * h0[a]
            dx = dx + cx * h1[a]
            dy = dy + cy * h1[a]
            ddx = ddx + cx * h2[a]
            ddy = ddy + cy * h2[a]
        speed2 = dx * dx + dy * dy
        kappa = (dx * ddy - dy * ddx) / max(speed2, 1e-12) ** 1.5
        out_x[i] = px
        out_y[i] = py
        out_heading[i] = math.atan2(dy, dx)
        out_curvature[i] = min(max(kappa, -max_curvature), max_curvature)
