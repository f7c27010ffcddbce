"""What the compiled update needs to compute exactly what Python computes, and to call C by address.

* the candidates' random numbers come from the estimator's own ``numpy.random.Generator``, drawn
  through its bit generator's C interface (``next_double`` of its state: exactly what
  ``Generator.random`` returns, in the same order, :func:`rng_addresses`) and mapped through scipy's
  ``ndtri`` (its Cython C entry point, :data:`NDTRI_ADDRESS`). The addresses are passed as integer
  values, never as globals, so every kernel is cached (``cache=True``);
* what Python computes with the standard library is replicated exactly: :func:`wrap`
  (``math.remainder`` from ``fmod``) and :func:`py_hypot` (CPython's ``math.hypot``, which differs
  from the C library's in the last bit for about one pair in 170); ``cos``, ``sin``, ``log`` and
  ``sqrt`` are the C library's on both sides;
* bit counting: :func:`popcount` and :func:`ctz` (LLVM's ``ctpop`` and ``cttz``).
"""

from __future__ import annotations

import ctypes
import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import get_cython_function_address, intrinsic

__all__ = ["NDTRI_ADDRESS", "rng_addresses", "call_double_of_ptr", "call_double_of_double", "popcount", "ctz",
           "wrap", "py_hypot"]

_TWO_PI = 2.0 * math.pi

#: address of ``double ndtri(double)`` of ``scipy.special.cython_special``
NDTRI_ADDRESS = get_cython_function_address("scipy.special.cython_special", "ndtri")


def rng_addresses(rng: np.random.Generator) -> tuple[int, int]:
    """``(next_double, state)`` addresses of a generator's bit generator (numpy's ctypes interface):
    ``next_double(state)`` is the next ``rng.random()``."""
    iface = rng.bit_generator.ctypes
    return int(ctypes.cast(iface.next_double, ctypes.c_void_p).value), int(iface.state_address)


# ---------------------------------------------------------------------------- C calls by address
@intrinsic
def call_double_of_ptr(typingctx, fn_addr, arg_addr):
    """``((double (*)(void *)) fn_addr)((void *) arg_addr)``."""
    sig = types.float64(types.intp, types.intp)

    def codegen(context, builder, signature, args):
        vp = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.DoubleType(), [vp])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        return builder.call(fn, [builder.inttoptr(args[1], vp)])

    return sig, codegen


@intrinsic
def call_double_of_double(typingctx, fn_addr, x):
    """``((double (*)(double)) fn_addr)(x)``."""
    sig = types.float64(types.intp, types.float64)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.DoubleType(), [ir.DoubleType()])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        return builder.call(fn, [args[1]])

    return sig, codegen


@intrinsic
def popcount(typingctx, x):
    """Number of set bits of a uint64 (``llvm.ctpop``)."""
    sig = types.uint64(types.uint64)

    def codegen(context, builder, signature, args):
        return builder.ctpop(args[0])

    return sig, codegen


@intrinsic
def ctz(typingctx, x):
    """Number of trailing zero bits of a non-zero uint64 (``llvm.cttz``)."""
    sig = types.uint64(types.uint64)

    def codegen(context, builder, signature, args):
        return builder.cttz(args[0], ir.Constant(ir.IntType(1), 1))

    return sig, codegen


# ---------------------------------------------------------------------------- exact scalar helpers
@njit(cache=True)
def wrap(a):
    """``platoon_env.slam._se2.wrap``: ``math.remainder(a, 2π)`` (computed exactly from ``fmod``),
    ``-π`` mapped to ``π``."""
    r = np.fmod(a, _TWO_PI)  # exact, |r| < 2π, sign of a
    ar = abs(r)
    if ar > math.pi:  # math.pi == 2π / 2 exactly
        r -= math.copysign(_TWO_PI, r)  # exact (Sterbenz)
    elif ar == math.pi and abs(np.fmod(a, 2.0 * _TWO_PI)) >= _TWO_PI:
        r = -r  # a tie with an odd quotient: round half to even
    return math.pi if r == -math.pi else r


@njit(cache=True, inline="always")
def _dl_mul(x, y):
    # Dekker's error-free product with Veltkamp splitting (CPython's dl_mul)
    t = x * 134217729.0
    xh = t - (t - x)
    xl = x - xh
    t = y * 134217729.0
    yh = t - (t - y)
    yl = y - yh
    p = xh * yh
    q = xh * yl + xl * yh
    z = p + q
    return z, p - z + q + xl * yl


@njit(cache=True)
def py_hypot(a, b):
    """CPython's ``math.hypot(a, b)`` (``vector_norm`` of Modules/mathmodule.c) bit for bit; the C
    library's ``hypot`` differs from it in the last bit for about one pair in 170."""
    ax = abs(a)
    bx = abs(b)
    if math.isinf(ax) or math.isinf(bx):
        return math.inf
    if math.isnan(ax) or math.isnan(bx):
        return math.nan
    mx = max(ax, bx)
    if mx == 0.0:
        return mx
    _, e = math.frexp(mx)
    if e < -1021:  # subnormal range: not reached by poses
        return math.hypot(a, b)
    scale = math.ldexp(1.0, -e)
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    for x in (ax * scale, bx * scale):
        ph, pl = _dl_mul(x, x)
        s = csum + ph
        frac2 += (csum - s) + ph
        csum = s
        frac1 += pl
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    ph, pl = _dl_mul(-h, h)
    s = csum + ph
    frac2 += (csum - s) + ph
    csum = s
    frac1 += pl
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)
    return h / scale
