"""Smoothing parametric spline curves, compiled: Dierckx's algorithm as FITPACK's ``parcur`` runs it.

Given points ``x_i`` in the plane (``m x 2``) at increasing parameters ``u_i`` with weights ``w_i`` and a
smoothing factor ``s``, :func:`parcur` finds a spline curve ``c(u)`` of degree ``k`` on knots it
chooses itself with ``F = sum (w_i |x_i - c(u_i)|)^2 = s`` (to a relative tolerance of ``TOL``):
among the curves on those knots, the one with the smallest jumps of the ``k``-th derivative at the
interior knots (P. Dierckx, "Algorithms for smoothing data with periodic and parametric splines",
Computer Graphics and Image Processing 20, 1982; *Curve and Surface Fitting with Splines*, 1993):

1. *Knots.* Least-squares curves on a growing knot set, starting from no interior knot (the
   least-squares polynomial; if its ``F <= s`` it is the answer): while ``F > s`` knots are added,
   each in the knot interval with the largest share of ``F``, at its middle data point; the number
   added per round is extrapolated from how much ``F`` fell in the round before. Reaching
   ``m + k + 1`` knots (one per data point) the knots are placed as for interpolation. ``s = 0``
   goes there directly.
2. *Smoothing parameter.* On the final knots, the curve minimising ``F + sum (jump_j / p)^2`` for
   the ``p`` with ``F(p) = s``, found by rational interpolation of ``F(p) - s`` (``F`` is convex and
   decreasing in ``p``; three points, the root bracketed), at most ``MAXIT`` iterations.

Both least-squares problems are solved by Givens rotations of the banded observation matrix (rows
added one at a time). The arithmetic is FITPACK's, operation for operation and in the same order,
including its single-precision constants (``TOL``, the step factors of the ``p`` iteration), so the
knots, coefficients and residual agree with ``scipy.interpolate.splprep`` to the last bit on the
inputs tested (tests/test_spline.py). Only what ``splprep(u=..., s=...)`` of a planar curve with a
fresh fit uses is here: two coordinates, given parameters (FITPACK's ``ipar = 1``), a new fit
(``iopt = 0``).

The fit is one C function (numba ``cfunc``, compiled once, IEEE arithmetic: a division by zero
gives inf or NaN as in FITPACK) that :func:`parcur`, callable from Python and from compiled code,
calls by its symbol name. The B-spline basis recursion (Cox-de Boor) used by the fit lives here
too; the sampling kernels of :mod:`platoon_env.control.spline` share it.
"""

from __future__ import annotations

import hashlib
import math

import llvmlite.binding as llvm
import numpy as np
from numba import carray, cfunc, njit, types

__all__ = ["bspline_basis", "parcur", "DIM", "TOL", "MAXIT", "MAX_FIT_DEGREE", "IER_INVALID"]

DIM = 2  # planar curves
MAX_FIT_DEGREE = 5
MAXIT = 20  # iterations of the smoothing parameter
# FITPACK writes these as single-precision literals; as doubles they are the float32 values
TOL = float(np.float32(0.001))  # relative tolerance on F(p) = s
_STEP_DOWN = float(np.float32(0.04))  # p is divided by / multiplied with it while the root is not bracketed
_W_NEAR = float(np.float32(0.9))  # the weights of a step that would leave the bracket
_W_FAR = float(np.float32(0.1))
IER_INVALID = 10  # FITPACK's code for invalid input
_INT32_INDEFINITE = -2147483648  # what x86's float -> int32 conversion gives out of range
# IEEE arithmetic as in FITPACK (a division by zero gives inf or nan, no exception); helpers only
# called from compiled code get no Python entry points (less code for numba to compile)
_IEEE = dict(cache=True, error_model="numpy")
_INTERNAL = dict(_IEEE, no_cpython_wrapper=True, no_cfunc_wrapper=True)


@njit(inline="always", **_INTERNAL)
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


@njit(inline="always", **_INTERNAL)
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


@njit(**_IEEE)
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


# ------------------------------------------------------------------ Givens rotations, back substitution
@njit(**_INTERNAL)
def _givens(piv, ww):
    """Rotation that zeroes ``piv`` against the diagonal element ``ww``: ``(cos, sin, new ww)``."""
    store = abs(piv)
    dd = 0.0
    if store >= ww:
        r = ww / piv
        dd = store * math.sqrt(1.0 + r * r)
    if store < ww:
        r = piv / ww
        dd = ww * math.sqrt(1.0 + r * r)
    return ww / dd, piv / dd, dd


@njit(**_INTERNAL)
def _rotate(cos, sin, a, b):
    """``(a, b)`` rotated: ``(cos a - sin b, cos b + sin a)``."""
    return cos * a - sin * b, cos * b + sin * a


@njit(**_INTERNAL)
def _back_substitute(a, z, n, bw, c):
    """Solve ``A c = z`` for the upper triangular band matrix ``A`` (``a[i, j]`` = ``A[i, i + j]``,
    bandwidth ``bw``) of order ``n``; ``c`` may be ``z``."""
    c[n - 1] = z[n - 1] / a[n - 1, 0]
    i = n - 2
    for j in range(2, n + 1):
        store = z[i]
        i1 = bw - 1
        if j <= bw - 1:
            i1 = j - 1
        r = i
        for q in range(i1):
            r += 1
            store = store - c[r] * a[i, q + 1]
        c[i] = store / a[i, 0]
        i -= 1


# ------------------------------------------------------------------ part 1: knots and least squares
@njit(**_INTERNAL)
def _interpolation_knots(u, m, k, t):
    """Interior knots of the interpolating spline: at the data parameters (odd ``k``) or halfway
    between them (even ``k``)."""
    k2 = k + 2
    j = k // 2 + 2  # 1-based index into u
    for q in range(m - k - 1):
        if k % 2 == 1:
            t[k2 - 1 + q] = u[j - 1 + q]
        else:
            t[k2 - 1 + q] = (u[j - 1 + q] + u[j - 2 + q]) * 0.5


@njit(**_INTERNAL)
def _least_squares(x, u, w, t, n, k, a, z, q, h, hh, xi):
    """Least-squares spline curve on the knots ``t[:n]`` (end knots set here): the observation
    matrix, triangularised row by row, in ``a``, the rotated right-hand sides in ``z (2, .)``,
    the B-spline values at each ``u_i`` in ``q``. Returns the residual sum of squares."""
    m = x.shape[0]
    k1 = k + 1
    nk1 = n - k1
    for j in range(k1):
        t[j] = u[0]
        t[n - 1 - j] = u[m - 1]
    for d in range(DIM):
        for i in range(z.shape[1]):
            z[d, i] = 0.0
    for i in range(nk1):
        for j in range(k1):
            a[i, j] = 0.0
    fp = 0.0
    ell = k
    for it in range(m):
        ui = u[it]
        wi = w[it]
        for d in range(DIM):
            xi[d] = x[it, d] * wi
        while not (ui < t[ell + 1] or ell + 1 == nk1):
            ell += 1
        bspline_basis(t, k, ui, ell, 0, h, hh)
        for i in range(k1):
            q[it, i] = h[i]
            h[i] = h[i] * wi
        for i in range(k1):
            r = ell - k + i
            piv = h[i]
            if piv == 0.0:
                continue
            cs, sn, a[r, 0] = _givens(piv, a[r, 0])
            for d in range(DIM):
                xi[d], z[d, r] = _rotate(cs, sn, xi[d], z[d, r])
            for i1 in range(i + 1, k1):
                h[i1], a[r, i1 - i] = _rotate(cs, sn, h[i1], a[r, i1 - i])
        for d in range(DIM):
            fp = fp + xi[d] * xi[d]
    return fp


@njit(**_INTERNAL)
def _interval_residuals(x, u, w, t, n, k, c, q, fpint):
    """Share of the residual sum of squares of each knot interval into ``fpint[:nrint]`` (a data
    point on a knot counts half to either side)."""
    m = x.shape[0]
    k1 = k + 1
    k2 = k + 2
    nk1 = n - k1
    fpart = 0.0
    i = 0
    ell = k2  # 1-based knot index
    for it in range(m):
        new = False
        if not (u[it] < t[ell - 1] or ell > nk1):
            new = True
            ell += 1
        term = 0.0
        l0 = ell - k2
        for d in range(DIM):
            fac = 0.0
            for j in range(k1):
                fac = fac + c[d, l0 + j] * q[it, j]
            r = w[it] * (fac - x[it, d])
            term = term + r * r
        fpart = fpart + term
        if new:
            store = term * 0.5
            fpint[i] = fpart - store
            i += 1
            fpart = store
    fpint[n - 2 * k1] = fpart


@njit(**_INTERNAL)
def _add_knot(u, t, n, fpint, nrdata, nrint):
    """One knot more, at the middle data point of the interval with the largest residual share
    among those holding data points (``nrdata``: interior data points per interval). Returns the
    new ``(n, nrint)``."""
    k = (n - nrint - 1) // 2
    fpmax = 0.0
    jbegin = 1
    found = False
    number = maxpt = maxbeg = 0
    for j in range(1, nrint + 1):
        jpoint = nrdata[j - 1]
        if not (fpmax >= fpint[j - 1] or jpoint == 0):
            found = True
            fpmax = fpint[j - 1]
            number = j
            maxpt = jpoint
            maxbeg = jbegin
        jbegin = jbegin + jpoint + 1
    if found:
        ihalf = maxpt // 2 + 1
        nrx = maxbeg + ihalf
        nxt = number + 1
        for j in range(nxt, nrint + 1):  # shift the intervals after the split one up
            jj = nxt + nrint - j
            fpint[jj] = fpint[jj - 1]
            nrdata[jj] = nrdata[jj - 1]
            t[jj + k] = t[jj + k - 1]
        nrdata[number - 1] = ihalf - 1
        nrdata[nxt - 1] = maxpt - ihalf
        am = float(maxpt)
        fpint[number - 1] = fpmax * float(nrdata[number - 1]) / am
        fpint[nxt - 1] = fpmax * float(nrdata[nxt - 1]) / am
        t[nxt + k - 1] = u[nrx - 1]
    return n + 1, nrint + 1


@njit(**_INTERNAL)
def _knots_to_add(nplus, fp, fpold, fpms, acc):
    """Knots to add next round: the count that would bring ``F`` to ``s`` if it kept falling as in
    the last round, at most twice and at least half the last count."""
    npl1 = nplus * 2
    if fpold - fp > acc:
        v = nplus * fpms / (fpold - fp)
        npl1 = int(v) if -2147483649.0 < v < 2147483648.0 else _INT32_INDEFINITE
    return min(nplus * 2, max(npl1, nplus // 2, 1))


# ------------------------------------------------------------------ part 2: the smoothing parameter
@njit(**_INTERNAL)
def _discontinuity(t, n, k2, b, h):
    """``b[l, :]``: the jumps of the ``k``-th derivative of the B-splines at interior knot ``l``,
    scaled by the number of intervals over the parameter range (``h``: scratch of ``2 (k + 1)``)."""
    k1 = k2 - 1
    k = k1 - 1
    nk1 = n - k1
    fac = (nk1 - k) / (t[nk1] - t[k1 - 1])
    for ell in range(k2, nk1 + 1):  # 1-based knot index
        lmk = ell - k1
        for j in range(1, k1 + 1):
            h[j - 1] = t[ell - 1] - t[ell + j - k2 - 1]
            h[j + k1 - 1] = t[ell - 1] - t[ell + j - 1]
        lp = lmk
        for j in range(1, k2 + 1):
            prod = h[j - 1]
            for i in range(k):
                prod = prod * h[j + i] * fac
            b[lmk - 1, j - 1] = (t[lp + k1 - 1] - t[lp - 1]) / prod
            lp += 1


@njit(**_INTERNAL)
def _residual(x, u, w, t, n, k, c, q):
    """``F``: the weighted residual sum of squares of the curve with coefficients ``c (2, .)``."""
    m = x.shape[0]
    k1 = k + 1
    k2 = k + 2
    nk1 = n - k1
    fp = 0.0
    ell = k2
    for it in range(m):
        if not (u[it] < t[ell - 1] or ell > nk1):
            ell += 1
        l0 = ell - k2
        term = 0.0
        for d in range(DIM):
            fac = 0.0
            for j in range(k1):
                fac = fac + c[d, l0 + j] * q[it, j]
            r = fac - x[it, d]
            term = term + r * r
        fp = fp + term * (w[it] * w[it])
    return fp


@njit(**_INTERNAL)
def _smoothed(n, k, p, a, b, z, g, c, h, xi):
    """Coefficients ``c`` of the curve minimising ``F + sum (jump / p)^2``: the rows of ``b``
    weighted ``1/p`` rotated into the triangularised observation matrix ``a`` (a copy in ``g``)."""
    k1 = k + 1
    k2 = k + 2
    nk1 = n - k1
    n8 = n - 2 * k1
    pinv = 1.0 / p
    for d in range(DIM):
        for i in range(z.shape[1]):
            c[d, i] = z[d, i]
    for i in range(nk1):
        g[i, k2 - 1] = 0.0
        for j in range(k1):
            g[i, j] = a[i, j]
    for it in range(n8):
        for i in range(k2):
            h[i] = b[it, i] * pinv
        for d in range(DIM):
            xi[d] = 0.0
        for j in range(it, nk1):
            cs, sn, g[j, 0] = _givens(h[0], g[j, 0])
            for d in range(DIM):
                xi[d], c[d, j] = _rotate(cs, sn, xi[d], c[d, j])
            if j == nk1 - 1:
                break
            i2 = k1 if j + 1 <= n8 else nk1 - j - 1
            for i in range(i2):
                h[i + 1], g[j, i + 1] = _rotate(cs, sn, h[i + 1], g[j, i + 1])
                h[i] = h[i + 1]
            h[i2] = 0.0
    for d in range(DIM):
        _back_substitute(g, c[d], nk1, k2, c[d])


@njit(**_INTERNAL)
def _rational_root(p1, f1, p2, f2, p3, f3):
    """Zero of the rational function ``(u p + v) / (p + w)`` through ``(p_i, f_i)`` (``p3 < 0``:
    ``p3`` is infinity); then ``(p2, f2)`` replaces the bracket end of the same sign. Returns
    ``(p, p1, f1, p3, f3)``."""
    if p3 > 0.0:
        h1 = f1 * (f2 - f3)
        h2 = f2 * (f3 - f1)
        h3 = f3 * (f1 - f2)
        p = -(p1 * p2 * h3 + p2 * p3 * h1 + p3 * p1 * h2) / (p1 * h1 + p2 * h2 + p3 * h3)
    else:
        p = (p1 * (f1 - f3) * f2 - p2 * (f2 - f3) * f1) / ((f1 - f2) * f3)
    if f2 < 0.0:
        p3 = p2
        f3 = f2
    else:
        p1 = p2
        f1 = f2
    return p, p1, f1, p3, f3


@njit(**_INTERNAL)
def _smoothing_iteration(x, u, w, s, t, n, k, fp0, fpms, scratch):
    """Part 2: ``p`` such that ``F(p) = s`` (``fp0``: ``F`` of the polynomial, ``fpms``: ``F - s`` of
    the least-squares spline). Leaves the coefficients in ``c``; returns ``(F, ier)``."""
    fpint, z, c, a, b, g, q, h, hh, xi = scratch
    acc = TOL * s
    k2 = k + 2
    nk1 = n - k - 1
    _discontinuity(t, n, k2, b, h)
    p1 = 0.0
    f1 = fp0 - s
    p3 = -1.0
    f3 = fpms
    p = 0.0
    for i in range(nk1):
        p = p + a[i, 0]
    p = nk1 / p
    ich1 = ich3 = False
    fp = 0.0
    for it in range(1, MAXIT + 1):
        _smoothed(n, k, p, a, b, z, g, c, h, xi)
        fp = _residual(x, u, w, t, n, k, c, q)
        fpms = fp - s
        if abs(fpms) < acc:
            return fp, 0
        if it == MAXIT:
            return fp, 3
        p2 = p
        f2 = fpms
        if not ich3:
            if not f2 - f3 > acc:  # p too large: step down
                p3 = p2
                f3 = f2
                p = p * _STEP_DOWN
                if p <= p1:
                    p = p1 * _W_NEAR + p2 * _W_FAR
                continue
            if f2 < 0.0:
                ich3 = True
        if not ich1:
            if not f1 - f2 > acc:  # p too small: step up
                p1 = p2
                f1 = f2
                p = p / _STEP_DOWN
                if p3 < 0.0:
                    continue
                if p >= p3:
                    p = p2 * _W_FAR + p3 * _W_NEAR
                continue
            if f2 > 0.0:
                ich1 = True
        if f2 >= f1 or f2 <= f3:
            return fp, 2
        p, p1, f1, p3, f3 = _rational_root(p1, f1, p2, f2, p3, f3)
    return fp, 3


# ------------------------------------------------------------------ driver
@njit(**_INTERNAL)
def _valid(x, u, w, s, k, nest):
    m = x.shape[0]
    if k < 1 or k > MAX_FIT_DEGREE or m < k + 1 or nest < 2 * k + 2 or x.shape[1] != DIM:
        return False
    if w[0] <= 0.0:
        return False
    for i in range(1, m):
        if u[i - 1] >= u[i] or w[i] <= 0.0:
            return False
    return not (s < 0.0 or (s == 0.0 and nest < m + k + 1))


@njit(**_INTERNAL)
def _find_knots(x, u, w, s, k, nest, t, scratch, nrdata):
    """Part 1: the knots (``t``), the least-squares fit on them and the polynomial's ``F``.
    Returns ``(n, fp, fp0, ier, done)``; ``done``: the least-squares fit is the answer."""
    fpint, z, c, a, b, g, q, h, hh, xi = scratch
    m = x.shape[0]
    k1 = k + 1
    nmin = 2 * k1
    nmax = m + k1
    acc = TOL * s
    ier = 0
    fpold = fp0 = fp = 0.0
    nplus = 0
    if s > 0.0:
        n = nmin
        nrdata[0] = m - 2
    else:
        n = nmax
        _interpolation_knots(u, m, k, t)
    restart = True
    while restart:  # restarted once the knots reach those of interpolation
        restart = False
        for _ in range(m):
            if n == nmin:
                ier = -2
            nrint = n - nmin + 1
            nk1 = n - k1
            fp = _least_squares(x, u, w, t, n, k, a, z, q, h, hh, xi)
            if ier == -2:
                fp0 = fp
            for d in range(DIM):
                _back_substitute(a, z[d], nk1, k1, c[d])
            fpms = fp - s
            if abs(fpms) < acc:
                return n, fp, fp0, ier, True
            if fpms < 0.0:
                return n, fp, fp0, ier, ier == -2
            if n == nmax:
                return n, fp, fp0, -1, True
            if n == nest:
                return n, fp, fp0, 1, True
            if ier != 0:
                nplus = 1
                ier = 0
            else:
                nplus = _knots_to_add(nplus, fp, fpold, fpms, acc)
            fpold = fp
            _interval_residuals(x, u, w, t, n, k, c, q, fpint)
            for _l in range(nplus):
                n, nrint = _add_knot(u, t, n, fpint, nrdata, nrint)
                if n == nmax:
                    _interpolation_knots(u, m, k, t)
                    restart = True
                    break
                if n == nest:
                    break
            if restart:
                break
    return n, fp, fp0, ier, ier == -2


# The fit is compiled once, as a C function, and compiled code calls it by its symbol name. Linked
# into the kernels that use it instead, numba would re-optimise and re-emit its code at every level
# of calls (and twice more in a parallel build): several times the cost of compiling it once. The
# symbol's name carries a hash of the signature, so a kernel cached against another signature
# fails to link instead of calling with the wrong arguments; a kernel cached against an older fit
# calls the current one.
_F8P = types.CPointer(types.float64)
_NATIVE_SIG = types.int64(_F8P, _F8P, _F8P, types.int64, types.float64, types.int64, types.int64, _F8P, _F8P, _F8P,
                          types.CPointer(types.int64))
_SYMBOL = "platoon_env_parcur_" + hashlib.sha1(str(_NATIVE_SIG).encode()).hexdigest()[:12]


@cfunc(_NATIVE_SIG, **_IEEE)
def _parcur_native(xp, up, wp, m, s, k, nest, tp, cp, fp_out, n_out):
    """:func:`parcur` on valid input in C-contiguous buffers: ``fp`` and ``n`` to ``fp_out[0]`` and
    ``n_out[0]``, returns ``ier``."""
    x = carray(xp, (m, DIM))
    u = carray(up, m)
    w = carray(wp, m)
    t = carray(tp, nest)
    k1 = k + 1
    scratch = (np.empty(nest), np.empty((DIM, nest)), np.empty((DIM, nest)), np.empty((nest, k1)),
               np.empty((nest, k1 + 1)), np.empty((nest, k1 + 1)), np.empty((m, k1)), np.empty(2 * k1 + 2),
               np.empty(k1), np.empty(DIM))
    n, fp, fp0, ier, done = _find_knots(x, u, w, s, k, nest, t, scratch, np.empty(nest, dtype=np.int64))
    if not done:
        fp, ier = _smoothing_iteration(x, u, w, s, t, n, k, fp0, fp - s, scratch)
    c = scratch[2]
    c_out = carray(cp, (nest, DIM))
    for d in range(DIM):
        for i in range(n - k - 1):
            c_out[i, d] = c[d, i]
    fp_out[0] = fp
    n_out[0] = n
    return ier


llvm.add_symbol(_SYMBOL, _parcur_native.address)
_parcur_call = types.ExternalFunction(_SYMBOL, _NATIVE_SIG)


@njit(nogil=True, **_IEEE)
def parcur(x, u, w, s, k, nest, t, c_out):
    """Smoothing spline curve of degree ``k`` through the points ``x (m, 2)`` at the strictly
    increasing parameters ``u (m,)`` with weights ``w (m,)`` and smoothing factor ``s`` (the bound
    on ``sum (w_i |x_i - c(u_i)|)^2``; 0: interpolation), on at most ``nest`` knots — FITPACK's
    ``parcur`` with given parameters (``splprep(x.T, w=w, u=u, k=k, s=s, nest=nest)``).

    Writes the knots to ``t[:n]`` and the coefficients to ``c_out[:n - k - 1, :2]`` (``t`` of
    ``nest`` at least, ``c_out`` of ``(nest, 2)``; all arrays C-contiguous). Returns ``(n, fp,
    ier)``: ``fp`` the weighted residual sum of squares; ``ier`` FITPACK's code: 0 ``|fp - s| <= TOL
    s``, -1 interpolating, -2 the least-squares polynomial (``s`` at least its ``fp``), 1 out of
    knots (``nest`` too small), 2 and 3 the ``p`` iteration failed or did not converge (the fit
    returned nevertheless), 10 invalid input or arrays (nothing written, ``n = 0``).
    """
    m = x.shape[0]
    if not (x.flags.c_contiguous and u.flags.c_contiguous and w.flags.c_contiguous and t.flags.c_contiguous
            and c_out.flags.c_contiguous and u.shape[0] == m and w.shape[0] == m and t.shape[0] >= nest
            and c_out.shape[0] >= nest and c_out.shape[1] == DIM and _valid(x, u, w, s, k, nest)):
        return 0, 0.0, IER_INVALID
    fp = np.empty(1)
    n = np.empty(1, dtype=np.int64)
    ier = _parcur_call(x.ctypes, u.ctypes, w.ctypes, m, s, k, nest, t.ctypes, c_out.ctypes, fp.ctypes, n.ctypes)
    return n[0], fp[0], ier
