"""The smoothing cubic spline of §4.1: fitted and sampled by compiled kernels.

The fit is Dierckx's smoothing parametric spline (FITPACK's ``parcur``, the routine behind
``scipy.interpolate.splprep``) as a numba kernel (:mod:`platoon_env.control.smoothing`): the same
knots, coefficients and residual as ``splprep(..., u=chord, k=degree, s=s_param)``, to the last bit
on the inputs of tests/test_spline.py, without the GIL and without a Python call per path. The
evaluation — points, first and second derivatives at evenly spaced parameter values, heading and
curvature — is a numba kernel too (Cox-de Boor recursion for the k + 1 B-splines that are non-zero
at a parameter, and their derivatives); it agrees with ``scipy.interpolate.BSpline`` to ~1e-15 m
(test_control.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from platoon_env.control.smoothing import DIM, IER_INVALID, _differentiate, _raise_degree, bspline_basis, parcur

__all__ = ["parcur_fit", "fit_curve", "bspline_basis", "sample_spline", "MAX_DEGREE"]

MAX_DEGREE = 3  # cubic


@njit(cache=True, nogil=True)
def fit_curve(xy, u, w, s, k):
    """:func:`~platoon_env.control.smoothing.parcur` of the points ``xy (m, 2)`` with ``nest = max(m
    + 2 k, 2 k + 3)`` (what ``splprep`` passes): returns ``(t, c, fp, ier)``, the knots ``(n,)`` and
    coefficients ``(n - k - 1, 2)`` as new arrays (empty when ``ier == 10``)."""
    m = xy.shape[0]
    nest = max(m + 2 * k, 2 * k + 3)
    t = np.empty(nest)
    c = np.empty((nest, DIM))
    n, fp, ier = parcur(xy, u, w, s, k, nest, t, c)
    return t[:n].copy(), c[:max(n - k - 1, 0)].copy(), fp, ier


def parcur_fit(knots_xy: np.ndarray, chord: np.ndarray, smoothing: float, degree: int,
               weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Smoothing spline of ``degree`` through the points ``knots_xy`` ``(m, 2)`` at the parameter
    values ``chord`` ``(m,)`` (strictly increasing) with smoothing factor ``smoothing`` (the bound on
    the sum of squared residuals; 0 interpolates). Returns ``(t, c)``: the knot vector ``(n,)`` and
    the coefficients ``(n - degree - 1, 2)`` (x and y columns).

    Same result as ``scipy.interpolate.splprep([x, y], u=chord, k=degree, s=smoothing)``: FITPACK's
    warnings (``s`` too small for the knots or the iteration) are accepted as ``splprep`` accepts
    them; invalid input (fewer than ``degree + 1`` points, parameters not increasing, ``smoothing <
    0``, weights not positive, degree outside 1..5) raises ``ValueError``.
    ``weights``: ``m`` positive values (default ones).
    """
    xy = np.ascontiguousarray(knots_xy, dtype=np.float64)
    u = np.ascontiguousarray(chord, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != DIM or u.shape != (xy.shape[0],):
        raise ValueError(f"parcur_fit: knots_xy must be (m, 2) and chord (m,), got {xy.shape} and {u.shape}")
    m = xy.shape[0]
    w = np.ones(m) if weights is None else np.ascontiguousarray(weights, dtype=np.float64)
    if w.shape != (m,):
        raise ValueError(f"parcur_fit: weights must be ({m},), got {w.shape}")
    t, c, _, ier = fit_curve(xy, u, w, float(smoothing), int(degree))
    if ier == IER_INVALID:
        raise ValueError(f"parcur_fit: invalid input for a degree-{degree} fit of {m} points"
                         f" (needs m > degree, 1 <= degree <= 5, increasing chord, smoothing >= 0,"
                         f" positive weights; smoothing={smoothing!r})")
    return t, c


@njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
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
