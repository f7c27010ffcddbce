"""One compiled call per SLAM update: predict, sample, score, read out, recover, refine and merge.

:class:`~platoon_env.slam.estimators.FollowerSLAM` and
:class:`~platoon_env.slam.estimators.ScanMatcherSLAM` spend one call of :func:`slam_update` per
update, with the GIL released (``nogil=True``): the simulator can run the updates of different
followers in threads. It computes exactly what the Python reference path —
:class:`~platoon_env.slam.tracker.PoseTracker`, :func:`~platoon_env.slam.matching.match_scan`,
:meth:`EnvironmentalMap.merge <platoon_env.slam.envmap.EnvironmentalMap.merge>` / ``add_hits``,
still used for ``sampling="gaussian"`` — computes, with the same floating-point operations in the
same order, so the results are the same bit for bit (``tests/test_slam_golden.py``,
``tests/test_slam_fused.py``):

* the candidates' random numbers come from the estimator's own ``numpy.random.Generator``, drawn
  through its bit generator's C interface (``next_double`` of its state: exactly what
  ``Generator.random`` returns, in the same order) and mapped through scipy's ``ndtri`` (its Cython
  C entry point). Addresses are passed as integer arguments, never as globals, so every kernel is
  cached (``cache=True``);
* what Python computes with the standard library is replicated exactly: :func:`_wrap`
  (``math.remainder`` from ``fmod``) and :func:`_py_hypot` (CPython's ``math.hypot``, which differs
  from the C library's in the last bit for about one pair in 170); ``cos``, ``sin``, ``log`` and
  ``sqrt`` are the C library's on both paths.

What makes it faster than the many small kernels it replaces, besides the Python between them:

* **b_E bitmap.** Beside the EM a bitmap of its occupied cells (eq. 4) is kept up to date by the
  merges. Σb_E of a candidate's window is a difference of popcount prefix sums down the window's
  column strip (one strip per column offset and match) instead of a summed-area table over the
  whole search region per match; b_E of a hit cell is one bit; the ICP finds the occupied cells
  around a return from it;
* **scoring** (:func:`_score`): one vectorised pass maps every return to its window cell for a
  candidate; only the returns whose cell differs from the previous return's (consecutive beams
  mostly share cells) are then tagged and counted, found eight at a time;
* **merge** (:func:`_merge_scan`): the measurement map's hit and free cells are collected in lists
  (stamped scratch, never cleared) instead of two dense window arrays, and only they are updated;
  rays inside the window skip the segment clipping;
* **ICP** (:func:`_icp`): hit centroids precomputed per cell (and kept with the sums), each
  return's neighbouring centroids reused while it stays in the same cell between iterations.

State, all owned by one estimator (nothing is shared between instances, so updates of different
estimators may run concurrently; one estimator must not be updated from two threads at once):

* ``tstate`` ``(2, T_REC + recovery_history)`` float64, one row per tracker (0 = the leader of a
  follower or the single robot, 1 = the follower itself): pose (grid frame), last odometry pose,
  initialised flag; the output row that the Python side turns into a :class:`MatchResult`; the
  ring buffer of recent accepted λ of the recovery search;
* ``istate`` int64: scratch counters and the ring buffers' count and next slot;
* ``work`` int32: window-sized scratch (free-cell stamps, hit counts, cell lists, and int16
  scoring tags: half the cache footprint), never cleared (stamps and tags only grow; they start
  over before they overflow);
* beside the EM (``logodds``, hit ``sums``, ``origin``, changed in place; new arrays are returned
  when the map grows, with the same growth rule as :meth:`EnvironmentalMap.ensure`): the b_E
  bitmap ``bits`` and the hit centroids ``cent``, rebuilt when the EM was changed from Python
  (``EnvironmentalMap._version``).
"""

from __future__ import annotations

import ctypes
import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import get_cython_function_address, intrinsic

from platoon_env.slam.config import SlamConfig
from platoon_env.slam.kernels import (
    _clip_segment,
    candidates_region,
    known_points_mask,
    lambda_from_sums,
    scan_hits,
    scan_to_points,
    window_origin,
)

__all__ = ["NDTRI_ADDRESS", "rng_addresses", "pack_params", "scanner_params", "hit_logit_table",
           "stride_shift", "work_size", "slam_update"]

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
def _call_double_of_ptr(typingctx, fn_addr, arg_addr):
    """``((double (*)(void *)) fn_addr)((void *) arg_addr)``."""
    sig = types.float64(types.intp, types.intp)

    def codegen(context, builder, signature, args):
        vp = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.DoubleType(), [vp])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        return builder.call(fn, [builder.inttoptr(args[1], vp)])

    return sig, codegen


@intrinsic
def _call_double_of_double(typingctx, fn_addr, x):
    """``((double (*)(double)) fn_addr)(x)``."""
    sig = types.float64(types.intp, types.float64)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.DoubleType(), [ir.DoubleType()])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        return builder.call(fn, [args[1]])

    return sig, codegen


@intrinsic
def _popcount(typingctx, x):
    """Number of set bits of a uint64 (``llvm.ctpop``)."""
    sig = types.uint64(types.uint64)

    def codegen(context, builder, signature, args):
        return builder.ctpop(args[0])

    return sig, codegen


@intrinsic
def _ctz(typingctx, x):
    """Number of trailing zero bits of a non-zero uint64 (``llvm.cttz``)."""
    sig = types.uint64(types.uint64)

    def codegen(context, builder, signature, args):
        return builder.cttz(args[0], ir.Constant(ir.IntType(1), 1))

    return sig, codegen


# ---------------------------------------------------------------------------- exact scalar helpers
@njit(cache=True)
def _wrap(a):
    """``platoon_env.slam._se2.wrap``: ``math.remainder(a, 2π)`` (computed exactly from ``fmod``),
    ``-π`` mapped to ``π``."""
    r = np.fmod(a, _TWO_PI)  # exact, |r| < 2π, sign of a
    ar = abs(r)
    if ar > math.pi:  # math.pi == 2π / 2 exactly
        r -= math.copysign(_TWO_PI, r)  # exact (Sterbenz)
    elif ar == math.pi and abs(np.fmod(a, 2.0 * _TWO_PI)) >= _TWO_PI:
        r = -r  # a tie with an odd quotient: round half to even
    return math.pi if r == -math.pi else r


@njit(cache=True)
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
def _py_hypot(a, b):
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


# ---------------------------------------------------------------------------- parameters
# float parameters (fp)
F_RES, F_P_HIT_MAX, F_P_MIN, F_LO_MIN, F_LO_MAX, F_L_OCC, F_FREE_MARGIN, F_SURFACE_MARGIN, \
    F_XY_BASE, F_XY_PER_M, F_XY_PER_RAD, F_TH_BASE, F_TH_PER_RAD, F_TH_PER_M, F_ROUND_SHRINK, \
    F_REC_XY_BASE, F_REC_TH_BASE, F_REC_RATIO, F_REF_MAX_PAIR, F_REF_MAX_SHIFT, F_REF_MAX_ROT, \
    F_MATCH_RANGE, F_KNOWN_FREE, F_FRAME_OFFSET, F_FRAME_YAW, F_FRAME_COS, F_FRAME_SIN = range(27)
N_FP = 27
# integer parameters (ip)
I_SIZE, I_NCAND, I_ROUNDS, I_READOUT_K, I_TOP_MEAN, I_REC_ON, I_REC_HISTORY, I_REC_MIN_HISTORY, \
    I_REC_NCAND, I_REF_ITERS, I_REF_SEARCH, I_REF_MIN_PAIRS, I_MIN_VALID, I_KNOWN_ONLY, I_FREE_NO_RETURN, \
    I_EM_MARGIN, I_HAS_SUMS, I_GUARD, I_GUARD_MERGE_AFTER, I_SEED_OWN, I_REC_HALTON = range(21)
N_IP = 21
# scanner constants (g): mount x, mount y, min range, max range, p_add of eq. (1), then the beams'
# cos and sin (robot frame) and the hit log-odds table (scanner_params)
G_MX, G_MY, G_MIN, G_MAX, G_P_ADD = range(5)
G_N = 5
# output row per tracker
O_HAS, O_POSE, O_PRED, O_LAM, O_LAM_PRED, O_ACCEPTED, O_N_POINTS, O_N_SCORED, O_RECOVERED, O_REFINED, \
    O_TRACK, O_SIGMA, O_QUALITY, O_REJECTED, O_EVIDENCE = 0, 1, 4, 7, 8, 9, 10, 11, 12, 13, 14, 17, 18, 19, 20
#: the guard's evidence of the match (:func:`_match`'s ``var_out[1:N_EVIDENCE + 1]``) from O_EVIDENCE on
N_EVIDENCE = 7
N_OUT = 27
# tracker state (tstate, float64, one row per tracker): pose (grid frame), last odometry,
# initialised flag, position variance [m²] (the guard's uncertainty); then the output row; then the
# ring buffer of recent accepted λ
T_OUT = 8
T_REC = T_OUT + N_OUT
# integer state (istate, int64): last scoring tag, EM version the bitmap reflects, last merge
# stamp, whether the scoring tags are initialised, then per tracker the count and next slot of the
# ring buffer
# ring buffer, then per tracker the guard's count of consecutive rejected matches
K_TAG, K_VERSION, K_STAMP, K_TAGS_READY, R_COUNT, R_HEAD, K_REJECTS = 0, 1, 2, 3, 4, 5, 8
#: entries of a match's landscape summary (:func:`_match`'s ``var_out``)
N_VAR = 8
#: the scoring tags are int16 (:func:`_score`); this one, above every candidate's, marks the border
TAG_BORDER = 2**15 - 1
N_ISTATE = 10
# C addresses (addr, int64)
A_RNG_FN, A_RNG_STATE, A_NDTRI = range(3)


def stride_shift(size: int) -> int:
    """Smallest ``s`` with ``2**s >= size``: the row stride of the window scratch arrays."""
    return max(0, int(size - 1).bit_length())


def work_size(size: int) -> int:
    """Length of the int32 ``work`` scratch of :func:`slam_update` for ``size x size`` windows:
    free-cell stamps and hit counts (``size x 2**stride_shift(size)`` each), the free- and
    hit-cell lists (``size²`` each), then the int16 scoring tags (:func:`_tag_layout`, two per int32)."""
    _, tag_shift, tag_rows = _tag_layout(size)
    return 2 * (size << stride_shift(size)) + 2 * size * size + ((tag_rows << tag_shift) + 1) // 2


def pack_params(cfg: SlamConfig) -> tuple[np.ndarray, np.ndarray]:
    """``(fp, ip)``: the configuration as the float64 / int64 arrays :func:`slam_update` reads, with
    every derived value computed here exactly as the Python path computes it. The grid-frame slots
    (``F_FRAME_*``) are filled by the caller."""
    # the recovery search's (unused without it and the guard)
    rec = cfg.recovery_search if cfg.recovery.lambda_ratio > 0.0 or cfg.guard.enabled else cfg.search
    fp = np.zeros(N_FP)
    fp[F_RES] = cfg.cell_size_m
    fp[F_P_HIT_MAX] = cfg.maps.p_hit_max
    fp[F_P_MIN] = cfg.maps.p_min
    fp[F_LO_MIN] = float(np.float32(cfg.maps.logodds_min))
    fp[F_LO_MAX] = float(np.float32(cfg.maps.logodds_max))
    fp[F_L_OCC] = float(np.float32(cfg.maps.logodds_occupied))
    fp[F_FREE_MARGIN] = float(cfg.maps.free_margin_m)
    fp[F_SURFACE_MARGIN] = float(cfg.maps.free_surface_cells * cfg.cell_size_m)
    fp[F_XY_BASE] = cfg.search.spread_xy_base_m
    fp[F_XY_PER_M] = cfg.search.spread_xy_per_m
    fp[F_XY_PER_RAD] = cfg.search.spread_xy_per_rad
    fp[F_TH_BASE] = cfg.search.spread_theta_base_rad
    fp[F_TH_PER_RAD] = cfg.search.spread_theta_per_rad
    fp[F_TH_PER_M] = cfg.search.spread_theta_per_m
    fp[F_ROUND_SHRINK] = cfg.search.round_shrink
    fp[F_REC_XY_BASE] = rec.spread_xy_base_m
    fp[F_REC_TH_BASE] = rec.spread_theta_base_rad
    fp[F_REC_RATIO] = cfg.recovery.lambda_ratio
    fp[F_REF_MAX_PAIR] = cfg.refine.max_pair_m
    fp[F_REF_MAX_SHIFT] = cfg.refine.max_shift_cells * cfg.cell_size_m
    fp[F_REF_MAX_ROT] = cfg.refine.max_rotation_rad
    fp[F_MATCH_RANGE] = cfg.search.match_range_m
    fp[F_KNOWN_FREE] = float(np.float32(-cfg.search.known_free_logodds))
    ip = np.zeros(N_IP, dtype=np.int64)
    ip[I_SIZE] = cfg.window_cells
    ip[I_NCAND] = cfg.search.n_candidates
    ip[I_ROUNDS] = cfg.search.rounds
    ip[I_READOUT_K] = cfg.search.readout_k
    ip[I_TOP_MEAN] = cfg.search.readout == "top_mean" and cfg.search.readout_k > 1
    ip[I_REC_ON] = cfg.recovery.lambda_ratio > 0.0
    ip[I_REC_HISTORY] = cfg.recovery.history
    ip[I_REC_MIN_HISTORY] = cfg.recovery.min_history
    ip[I_REC_NCAND] = rec.n_candidates
    ip[I_REF_ITERS] = cfg.refine.iterations
    ip[I_REF_SEARCH] = cfg.refine.search_cells
    ip[I_REF_MIN_PAIRS] = cfg.refine.min_pairs
    ip[I_MIN_VALID] = max(1, cfg.search.min_valid_points)
    ip[I_KNOWN_ONLY] = cfg.search.match_known_only
    ip[I_FREE_NO_RETURN] = cfg.maps.free_on_no_return
    ip[I_EM_MARGIN] = cfg.em_margin_cells
    ip[I_HAS_SUMS] = cfg.refine.iterations > 0
    ip[I_GUARD] = cfg.guard.enabled
    ip[I_GUARD_MERGE_AFTER] = cfg.guard.merge_after
    ip[I_SEED_OWN] = cfg.seed_own_scan
    ip[I_REC_HALTON] = cfg.recovery.lambda_ratio > 0.0 or cfg.guard.enabled  # the wide search's points are packed
    return fp, ip


def scanner_params(geometry, p_add: float, p_hit_max: float) -> np.ndarray:
    """One scanner's constants as :func:`slam_update` reads them, float64: mount x, mount y, min
    range, max range [m], p_add of eq. (1); the ``n`` beams' cos, then sin (robot frame); the
    log-odds increment of a cell with 0 .. n returns (:func:`hit_logit_table`)."""
    head = np.array([geometry.mount_x_m, geometry.mount_y_m, geometry.min_range_m, geometry.max_range_m,
                     float(p_add)], dtype=np.float64)
    table = hit_logit_table(float(p_add), float(p_hit_max), geometry.n_beams)
    return np.concatenate([head, geometry.beam_cos, geometry.beam_sin, table])


@njit(cache=True)
def hit_logit_table(p_add, p_hit_max, n_max):
    """``logit(min(0.5 + p_add·n, p_hit_max))`` for ``n = 0 .. n_max`` (entry 0 unused): the
    log-odds increment of a cell with n returns, computed as :func:`kernels.merge_window` does."""
    out = np.zeros(n_max + 1)
    for n in range(1, n_max + 1):
        p = 0.5 + p_add * n
        if p > p_hit_max:
            p = p_hit_max
        out[n] = math.log(p / (1.0 - p))
    return out


# ---------------------------------------------------------------------------- EM storage
@njit(cache=True)
def _ensure(logodds, sums, bits, cent, origin, has_sums, row0, col0, height, width, margin):
    """:meth:`EnvironmentalMap.ensure`: the EM arrays grown (new arrays, same growth rule) to cover
    the global cells ``[row0, row0 + height) x [col0, col0 + width)``, or the same arrays; the
    b_E bitmap and (with hit sums) the centroids grown with them, their content shifted along.
    Returns ``(logodds, sums, bits, cent, grew)``. Rows are copied through 1-D views (a 2-D slice
    assignment would cost seconds of compile time)."""
    h, w = logodds.shape
    er0 = origin[0]
    ec0 = origin[1]
    empty = logodds.size == 0
    if not empty and row0 >= er0 and col0 >= ec0 and row0 + height <= er0 + h and col0 + width <= ec0 + w:
        return logodds, sums, bits, cent, False
    if empty:
        nr0 = row0 - margin
        nc0 = col0 - margin
        nr1 = row0 + height + margin
        nc1 = col0 + width + margin
    else:
        nr0 = min(er0, row0 - margin) if row0 < er0 else er0
        nc0 = min(ec0, col0 - margin) if col0 < ec0 else ec0
        nr1 = max(er0 + h, row0 + height + margin) if row0 + height > er0 + h else er0 + h
        nc1 = max(ec0 + w, col0 + width + margin) if col0 + width > ec0 + w else ec0 + w
    nh = nr1 - nr0
    nw = nc1 - nc0
    oi = er0 - nr0
    oj = ec0 - nc0
    grown = np.zeros((nh, nw), dtype=np.float32)
    new_bits = np.zeros((nh, (nw + 63) >> 6), dtype=np.uint64)
    if not empty:
        for i in range(h):
            dst = grown[oi + i]
            src = logodds[i]
            for j in range(w):
                dst[oj + j] = src[j]
        # the bitmap, shifted by oj bits (its bits past column w are 0)
        sh = np.uint64(oj & 63)
        nw64 = new_bits.shape[1]
        for i in range(h):
            dst_b = new_bits[oi + i]
            src_b = bits[i]
            for k in range(src_b.shape[0]):
                v = src_b[k]
                dw = (oj >> 6) + k
                dst_b[dw] |= v << sh
                if sh != 0 and dw + 1 < nw64:
                    dst_b[dw + 1] |= v >> (np.uint64(64) - sh)
    new_sums = sums
    new_cent = cent
    if has_sums:
        new_sums = np.zeros((nh, nw, 3))
        new_cent = np.empty((nh, nw, 2))
        for i in range(nh):  # NaN: no hits (loops rather than fill(): less to compile)
            for j in range(nw):
                new_cent[i, j, 0] = np.nan
                new_cent[i, j, 1] = np.nan
        if not empty:
            for i in range(h):
                s_dst = new_sums[oi + i]
                s_src = sums[i]
                c_dst = new_cent[oi + i]
                c_src = cent[i]
                for j in range(w):
                    s_dst[oj + j, 0] = s_src[j, 0]
                    s_dst[oj + j, 1] = s_src[j, 1]
                    s_dst[oj + j, 2] = s_src[j, 2]
                    c_dst[oj + j, 0] = c_src[j, 0]
                    c_dst[oj + j, 1] = c_src[j, 1]
    origin[0] = nr0
    origin[1] = nc0
    return grown, new_sums, new_bits, new_cent, True


# ---------------------------------------------------------------------------- b_E bitmap
# The fused path keeps, beside the EM, a bitmap of its occupied cells (b_E of eq. 4, one bit per
# cell, ``bits[i, j >> 6] >> (j & 63)``, aligned with the EM array) that the merge keeps up to
# date. Σb_E over a candidate's window is then a difference of popcount prefix sums down the
# window's column strip (one strip per column offset within a match) instead of a summed-area
# table over the whole search region, and b_E of a hit cell is one bit. Same sums, same λ.
_ONES = np.uint64(0xFFFFFFFFFFFFFFFF)


@njit(cache=True)
def _tag_layout(size):
    """``(pad, shift, rows)`` of the scoring scratch: a return's window cell ``(u, v)`` is stored as
    ``((v + pad) << shift) | (u + pad)``, which covers every cell a return within the window's
    half-diagonal (+1 cell, the range :func:`_match` keeps) can reach from any pose:
    ``-pad <= u, v < size + pad = rows - pad``."""
    half = size // 2
    rm = int(math.ceil((half + 1.0) * 1.4142135623730951))
    pad = rm - half + 2
    rows = size + 2 * pad
    shift = 0
    while (1 << shift) < rows:
        shift += 1
    return pad, shift, rows


@njit(cache=True)
def _reset_tags(tags, size):
    """Scoring tags to 0 inside the window, :data:`TAG_BORDER` (above every tag) on the padding around
    it (:func:`_tag_layout`), so that a return outside the window never counts."""
    pad, shift, rows = _tag_layout(size)
    for q in range(tags.shape[0]):  # (loops rather than fill(): less to compile)
        tags[q] = TAG_BORDER
    for v in range(pad, pad + size):
        row = v << shift
        for u in range(pad, pad + size):
            tags[row + u] = 0


@njit(cache=True)
def _stride_shift(size):
    s = 0
    while (1 << s) < size:
        s += 1
    return s


@njit(cache=True)
def _rebuild_bits(logodds, l_occ):
    """The b_E bitmap ``(H, ceil(W / 64))`` uint64 of the EM log-odds (``logodds > l_occ``)."""
    h, w = logodds.shape
    bits = np.zeros((h, (w + 63) >> 6), dtype=np.uint64)
    for i in range(h):
        row = logodds[i]
        brow = bits[i]
        for j in range(w):
            if row[j] > l_occ:
                brow[j >> 6] |= np.uint64(1) << np.uint64(j & 63)
    return bits


@njit(cache=True)
def _rebuild_centroids(sums):
    """``(H, W, 2)`` hit centroid ``(Σx / n, Σy / n)`` of every cell of the EM's hit sums, NaN where
    ``n = 0`` (what :func:`refinement.icp_to_centroids` divides out per visit, once per cell)."""
    h, w = sums.shape[0], sums.shape[1]
    cent = np.empty((h, w, 2))
    for i in range(h):
        for j in range(w):
            _set_centroid(cent, sums, i, j)
    return cent


@njit(cache=True)
def _set_centroid(cent, sums, i, j):
    cnt = sums[i, j, 2]
    if cnt > 0.0:
        cent[i, j, 0] = sums[i, j, 0] / cnt
        cent[i, j, 1] = sums[i, j, 1] / cnt
    else:
        cent[i, j, 0] = np.nan
        cent[i, j, 1] = np.nan


@njit(cache=True)
def _set_bit(bits, i, j, b):
    m = np.uint64(1) << np.uint64(j & 63)
    if b:
        bits[i, j >> 6] |= m
    else:
        bits[i, j >> 6] &= ~m


@njit(cache=True)
def _column_prefix(bits, h, w, r_first, n_rows, c0, size, out):
    """``out[r] = Σb_E`` over the EM-array cells ``[r_first, r_first + r) x [c0, c0 + size)``
    (cells outside the array count 0), ``r = 0 .. n_rows``: the window sums of every window origin
    in that column strip, by differences."""
    j_lo = max(0, c0)
    j_hi = min(w, c0 + size)
    out[0] = 0
    if j_lo >= j_hi:
        for r in range(n_rows):
            out[r + 1] = 0
        return
    w_lo = j_lo >> 6
    w_hi = (j_hi - 1) >> 6
    m_lo = _ONES << np.uint64(j_lo & 63)
    m_hi = _ONES >> np.uint64(63 - ((j_hi - 1) & 63))
    acc = 0
    for r in range(n_rows):
        i = r_first + r
        if 0 <= i < h:
            row = bits[i]
            if w_lo == w_hi:
                t = _popcount(row[w_lo] & m_lo & m_hi)
            else:
                t = _popcount(row[w_lo] & m_lo) + _popcount(row[w_hi] & m_hi)
                for k in range(w_lo + 1, w_hi):
                    t += _popcount(row[k])
            acc += int(t)
        out[r + 1] = acc


# ---------------------------------------------------------------------------- matching
@njit(cache=True)
def _score(bits, h_em, w_em, em_row0, em_col0, rmin, cmin, hr, wr, px, py, qbuf, cand, res, size, tags, tag0, s_e_pre,
           s_e_ok, lam, cnt, exc):
    """λ (eq. 2) of every candidate into ``lam``, as :func:`kernels.score_in_region` computes it
    (``-inf`` for a candidate whose window leaves the search region ``rmin, cmin, hr, wr``).

    ``px``, ``py``: the returns in cell units. Per candidate, pass 1 (vectorised) maps every return
    to its window cell, stored as ``((v + pad) << shift) | (u + pad)`` (:func:`_tag_layout`), whether
    inside the window or not; then the returns whose cell differs from the previous return's are
    flagged (consecutive beams mostly share cells), and pass 2 visits only those, eight flags at a
    time: a cell whose tag is below ``tag0 + k + 1`` (cells outside the window hold the border tag
    :data:`TAG_BORDER`, :func:`_reset_tags`; tags only grow) counts for S_M, and for S_ME if occupied
    (bitmap). S_E is a difference of the column-strip prefix sums ``s_e_pre[oj]`` of the window's
    column offset ``oj`` in the search region (:func:`_column_prefix`, computed when a candidate
    first needs it: ``s_e_ok``). The same cells as the reference kernel, so the same sums.

    For the guard, per candidate: ``cnt`` = S_ME (returns' cells that are occupied in the EM) and
    ``exc`` = S_ME - S_M S_E / N, its excess over the count a random placement of the same cells
    in the same window would have (0 for a candidate off the region)."""
    n_cand = cand.shape[0]
    half = size // 2
    n_pts = px.shape[0]
    n_cells = size * size
    pad, shift, rows = _tag_layout(size)
    fpad = float(pad)
    fstride = float(1 << shift)
    mask = (1 << shift) - 1
    q_end = rows << shift
    n_words = (n_pts + 7) >> 3
    chg_words = np.zeros(n_words, dtype=np.uint64)  # byte p: return p starts a new cell
    chg = chg_words.view(np.uint8)
    for k in range(n_cand):
        lam[k] = -np.inf
        cnt[k] = 0.0
        exc[k] = 0.0
        wr0, wc0 = window_origin(cand[k, 0], cand[k, 1], res, half)
        oi = wr0 - rmin
        oj = wc0 - cmin
        if oi < 0 or oj < 0 or oi + size > hr or oj + size > wr:
            continue
        c = math.cos(cand[k, 2])
        s = math.sin(cand[k, 2])
        xs = cand[k, 0] / res - wc0  # window-local continuous coordinates (as measurement_window)
        ys = cand[k, 1] / res - wr0
        for p in range(n_pts):  # pass 1
            u = np.floor(xs + c * px[p] - s * py[p])
            v = np.floor(ys + s * px[p] + c * py[p])
            qbuf[p] = np.int32((v + fpad) * fstride + (u + fpad))
        if n_pts > 0:
            chg[0] = 1
        for p in range(1, n_pts):
            chg[p] = qbuf[p] != qbuf[p - 1]
        tag = np.int16(tag0 + k + 1)
        di = wr0 - em_row0 - pad  # EM-array row of stored row index 0
        dj = wc0 - em_col0 - pad
        s_m = 0
        s_me = 0
        for wi in range(n_words):  # pass 2
            wv = chg_words[wi]
            while wv:
                p = (wi << 3) + (int(_ctz(wv)) >> 3)
                wv &= wv - np.uint64(1)  # each flag is one byte 0/1: clears exactly that flag
                q = qbuf[p]
                if q < 0 or q >= q_end:  # unreachable for finite poses; keeps tags in bounds
                    continue
                if tags[q] >= tag:  # outside the window (border tag), or already counted
                    continue
                tags[q] = tag
                s_m += 1
                ei = di + (q >> shift)
                ej = dj + (q & mask)
                if 0 <= ei < h_em and 0 <= ej < w_em:
                    s_me += (bits[ei, ej >> 6] >> np.uint64(ej & 63)) & np.uint64(1)
        if not s_e_ok[oj]:
            _column_prefix(bits, h_em, w_em, rmin - em_row0, hr, wc0 - em_col0, size, s_e_pre[oj])
            s_e_ok[oj] = True
        s_e = s_e_pre[oj, oi + size] - s_e_pre[oj, oi]
        lam[k] = lambda_from_sums(float(s_m), float(s_e), float(s_me), n_cells)
        cnt[k] = float(s_me)
        exc[k] = float(s_me) - float(s_m) * float(s_e) / float(n_cells)


@njit(cache=True)
def _match(logodds, bits, em_row0, em_col0, hits, pred_x, pred_y, pred_th, inc_x, inc_y, inc_th, xy_base, th_base,
           n_cand, halton, fp, ip, work, istate, rng_fn, rng_state, ndtri_fn, pose_out, var_out):
    """:func:`matching.match_scan` with halton sampling. The pose goes to ``pose_out``, with the
    guard on the position variance of the score landscape to ``var_out[0]`` (:func:`_landscape_var`);
    returns ``(lam, lam_prediction, accepted, n_points, n_scored)``."""
    pose_out[0] = pred_x
    pose_out[1] = pred_y
    pose_out[2] = pred_th
    res = fp[F_RES]
    size = ip[I_SIZE]
    min_valid = ip[I_MIN_VALID]
    n_in = hits.shape[0]
    keep = np.empty(n_in, dtype=np.bool_)
    for p in range(n_in):
        keep[p] = True
    mr = fp[F_MATCH_RANGE]
    n_pts = n_in
    if mr > 0.0:
        r2 = mr * mr
        n_pts = 0
        for p in range(n_in):
            keep[p] = hits[p, 0] * hits[p, 0] + hits[p, 1] * hits[p, 1] <= r2
            n_pts += keep[p]
    if n_pts < min_valid or logodds.size == 0:
        return 0.0, 0.0, False, n_pts, 0
    if ip[I_KNOWN_ONLY]:
        sel = np.empty((n_pts, 2))
        m = 0
        for p in range(n_in):
            if keep[p]:
                sel[m, 0] = hits[p, 0]
                sel[m, 1] = hits[p, 1]
                m += 1
        known = known_points_mask(logodds, em_row0, em_col0, sel, pred_x, pred_y, pred_th, res,
                                  np.float32(fp[F_KNOWN_FREE]), np.float32(fp[F_L_OCC]))
        n_known = 0
        m = 0
        for p in range(n_in):
            if keep[p]:
                keep[p] = known[m]
                n_known += known[m]
                m += 1
        if n_known < min_valid:
            return 0.0, 0.0, False, n_known, 0
    # candidate spread (matching.candidate_spread)
    d = _py_hypot(inc_x, inc_y)
    a = abs(inc_th)
    s_xy = xy_base + fp[F_XY_PER_M] * d + fp[F_XY_PER_RAD] * a
    s_th = th_base + fp[F_TH_PER_RAD] * a + fp[F_TH_PER_M] * d
    # points in cell units within reach of any window (as score_in_region filters them)
    half = size // 2
    r_max = (half + 1.0) * 1.4142135623730951
    px = np.empty(n_in)
    py = np.empty(n_in)
    n_sc = 0
    for p in range(n_in):
        if keep[p]:
            ux = hits[p, 0] / res
            uy = hits[p, 1] / res
            if ux * ux + uy * uy <= r_max * r_max:
                px[n_sc] = ux
                py[n_sc] = uy
                n_sc += 1
    px = px[:n_sc]
    py = py[:n_sc]
    qbuf = np.empty(n_sc, dtype=np.int32)
    margin = int(math.ceil(4.0 * s_xy / res)) + 1
    pred = np.empty((1, 3))
    pred[0, 0] = pred_x
    pred[0, 1] = pred_y
    pred[0, 2] = pred_th
    rmin, cmin, hr, wr = candidates_region(pred, res, size, margin)
    h_em, w_em = logodds.shape
    s_e_pre = np.empty((wr - size + 1, hr + 1), dtype=np.int64)  # S_E by column offset (_column_prefix)
    s_e_ok = np.zeros(wr - size + 1, dtype=np.bool_)
    _, tag_shift, tag_rows = _tag_layout(size)
    n_m = size << _stride_shift(size)
    n_tags = tag_rows << tag_shift
    t0_ = 2 * n_m + 2 * size * size
    tags = work[t0_:t0_ + (n_tags + 1) // 2].view(np.int16)[:n_tags]
    cand = np.empty((n_cand, 3))
    lam = np.empty(n_cand)
    cnt = np.empty(n_cand)
    exc = np.empty(n_cand)
    order = np.empty(n_cand, dtype=np.int64)
    c_best = 0.0
    x_best = 0.0
    c_pred = 0.0
    x_pred = 0.0
    bx = pred_x
    by = pred_y
    bth = pred_th
    best_lam = -np.inf
    lam_pred = 0.0
    scored = 0
    scale = 1.0
    top_mean = ip[I_TOP_MEAN] != 0
    n_h = halton.shape[0]
    lo_u = 1e-12
    hi_u = 1.0 - 1e-12
    for r in range(ip[I_ROUNDS]):
        # sample_candidates(best, s_xy * scale, s_th * scale, n, rng, "halton")
        sx = s_xy * scale
        sth = s_th * scale
        cand[0, 0] = bx
        cand[0, 1] = by
        cand[0, 2] = bth
        if n_cand > 1:
            sh0 = _call_double_of_ptr(rng_fn, rng_state)
            sh1 = _call_double_of_ptr(rng_fn, rng_state)
            sh2 = _call_double_of_ptr(rng_fn, rng_state)
            for i in range(n_h):
                u0 = halton[i, 0] + sh0
                u1 = halton[i, 1] + sh1
                u2 = halton[i, 2] + sh2
                u0 -= math.floor(u0)
                u1 -= math.floor(u1)
                u2 -= math.floor(u2)
                u0 = min(max(u0, lo_u), hi_u)
                u1 = min(max(u1, lo_u), hi_u)
                u2 = min(max(u2, lo_u), hi_u)
                cand[i + 1, 0] = bx + _call_double_of_double(ndtri_fn, u0) * sx
                cand[i + 1, 1] = by + _call_double_of_double(ndtri_fn, u1) * sx
                cand[i + 1, 2] = bth + _call_double_of_double(ndtri_fn, u2) * sth
        tag0 = istate[K_TAG]
        if istate[K_TAGS_READY] == 0 or tag0 + n_cand >= TAG_BORDER - 1:  # first use, or tags must stay unique
            _reset_tags(tags, size)
            istate[K_TAGS_READY] = 1
            tag0 = 0
        istate[K_TAG] = tag0 + n_cand
        _score(bits, h_em, w_em, em_row0, em_col0, rmin, cmin, hr, wr, px, py, qbuf, cand, res, size, tags, tag0,
               s_e_pre, s_e_ok, lam, cnt, exc)
        scored += n_cand
        if r == 0:
            lam_pred = lam[0]
            best_lam = lam_pred
            c_pred = cnt[0]
            x_pred = exc[0]
            c_best = c_pred
            x_best = x_pred
        k = 0
        for i in range(1, n_cand):
            if lam[i] > lam[k]:
                k = i
        if lam[k] > best_lam:
            best_lam = lam[k]
            c_best = cnt[k]
            x_best = exc[k]
            bx = cand[k, 0]
            by = cand[k, 1]
            bth = cand[k, 2]
        if top_mean:
            ok, tx, ty, tth = _top_k_centroid(cand, lam, ip[I_READOUT_K], order)
            if ok:
                bx = tx
                by = ty
                bth = tth
        bth = _wrap(bth)
        scale *= fp[F_ROUND_SHRINK]
    if ip[I_GUARD]:
        _landscape_var(cand, lam, ip[I_READOUT_K], order, bx, by, res, var_out)
        var_out[1] = c_best
        var_out[2] = x_best
        var_out[3] = c_pred
        var_out[4] = x_pred
        var_out[5] = scored
    if not best_lam > 0.0:
        return best_lam, lam_pred, False, n_pts, scored
    pose_out[0] = bx
    pose_out[1] = by
    pose_out[2] = bth
    return best_lam, lam_pred, True, n_pts, scored


@njit(cache=True)
def _row_bits(bits, i, j_lo, j_hi):
    """Bits ``j_lo .. j_hi - 1`` (at most 64) of row ``i`` of the bitmap, bit 0 = column ``j_lo``."""
    w0 = j_lo >> 6
    off = j_lo & 63
    m = bits[i, w0] >> np.uint64(off)
    span = j_hi - j_lo
    if off + span > 64:
        m |= bits[i, w0 + 1] << np.uint64(64 - off)
    if span < 64:
        m &= (np.uint64(1) << np.uint64(span)) - np.uint64(1)
    return m


@njit(cache=True)
def _icp(logodds, cent, bits, em_row0, em_col0, points, x0, y0, th0, res, search, max_pair_m, iterations, min_pairs):
    """:func:`refinement.icp_to_centroids` with the occupied cells of each return's neighbourhood
    found in the b_E bitmap (visited in the same order: rows, then columns, ascending) instead of
    testing every cell, and their centroids read from ``cent`` (:func:`_rebuild_centroids`: the
    same quotients, NaN for a cell without hits, which never pairs) and kept per return while it
    stays in the same cell from one iteration to the next; same pairs, same result."""
    h, w = logodds.shape
    x, y, th = x0, y0, th0
    max2 = max_pair_m * max_pair_m
    n_pairs = 0
    n_pts = points.shape[0]
    side = 2 * search + 1
    # per return: the centroids (with hits) of the occupied cells around the cell it fell in, in
    # visiting order, reused while it stays in that cell (the map does not change during ICP)
    nb_c = np.empty((n_pts, side * side, 2))
    nb_n = np.zeros(n_pts, dtype=np.int64)
    nb_i = np.zeros(n_pts, dtype=np.int64)
    nb_j = np.zeros(n_pts, dtype=np.int64)
    nb_ok = np.zeros(n_pts, dtype=np.bool_)
    for _ in range(iterations):
        c = math.cos(th)
        s = math.sin(th)
        n = 0
        spx = 0.0
        spy = 0.0
        sqx = 0.0
        sqy = 0.0
        sxx = 0.0
        sxy = 0.0
        syx = 0.0
        syy = 0.0
        for p in range(n_pts):
            wx = x + c * points[p, 0] - s * points[p, 1]
            wy = y + s * points[p, 0] + c * points[p, 1]
            j0 = int(math.floor(wx / res)) - em_col0
            i0 = int(math.floor(wy / res)) - em_row0
            if not (nb_ok[p] and nb_i[p] == i0 and nb_j[p] == j0):
                m_c = 0
                j_lo = max(0, j0 - search)
                j_hi = min(w, j0 + search + 1)
                if j_lo < j_hi:
                    for i in range(max(0, i0 - search), min(h, i0 + search + 1)):
                        m = _row_bits(bits, i, j_lo, j_hi)
                        while m:
                            j = j_lo + int(_ctz(m))
                            m &= m - np.uint64(1)
                            cx = cent[i, j, 0]
                            if cx == cx:  # not NaN: the cell has hits
                                nb_c[p, m_c, 0] = cx
                                nb_c[p, m_c, 1] = cent[i, j, 1]
                                m_c += 1
                nb_n[p] = m_c
                nb_i[p] = i0
                nb_j[p] = j0
                nb_ok[p] = True
            best = max2
            qx = 0.0
            qy = 0.0
            found = False
            for e in range(nb_n[p]):
                cx = nb_c[p, e, 0]
                cy = nb_c[p, e, 1]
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
        a00 = sxx - n * mpx * mqx
        a01 = sxy - n * mpx * mqy
        a10 = syx - n * mpy * mqx
        a11 = syy - n * mpy * mqy
        ang = math.atan2(a01 - a10, a00 + a11)
        ca = math.cos(ang)
        sa = math.sin(ang)
        tx = mqx - (ca * mpx - sa * mpy)
        ty = mqy - (sa * mpx + ca * mpy)
        nx = ca * x - sa * y + tx
        ny = sa * x + ca * y + ty
        step = math.hypot(nx - x, ny - y)
        x, y, th = nx, ny, th + ang
        if abs(ang) < 1e-6 and step < 1e-5:
            break
    return x, y, th, True, n_pairs


@njit(cache=True)
def _top_k_centroid(cand, lam, k, order):
    """:func:`kernels.top_k_centroid` as ``(ok, x, y, theta)``, with the stable descending order of
    the scores (``np.argsort(-lam, kind="mergesort")``) built only as far as it is used: the
    ``k + 1`` best, by repeated selection of the first maximum (``order`` is scratch)."""
    n = lam.shape[0]
    m = 0
    fmin = np.inf
    for i in range(n):
        if np.isfinite(lam[i]):
            m += 1
            fmin = min(fmin, lam[i])
    n_sel = min(k + 1, n)
    for i in range(n):
        order[i] = i
    for r in range(n_sel):  # selection that keeps the unselected tail in index order: stable
        best = r
        for i in range(r + 1, n):
            if lam[order[i]] > lam[order[best]]:  # strict: a tie keeps the lower index
                best = i
        v = order[best]
        for i in range(best, r, -1):
            order[i] = order[i - 1]
        order[r] = v
    first = order[0]
    ox = cand[first, 0]
    oy = cand[first, 1]
    oth = cand[first, 2]
    if not np.isfinite(lam[first]):
        return False, ox, oy, oth
    kk = min(k, m)
    if kk < 2:
        return False, ox, oy, oth
    floor = lam[order[kk]] if kk < m else fmin
    sw = 0.0
    sx = 0.0
    sy = 0.0
    st = 0.0
    for i in range(kk):
        j = order[i]
        w = lam[j] - floor
        if w <= 0.0:
            break
        sw += w
        sx += w * (cand[j, 0] - ox)
        sy += w * (cand[j, 1] - oy)
        dth = cand[j, 2] - oth
        dth -= 2.0 * math.pi * math.floor((dth + math.pi) / (2.0 * math.pi))
        st += w * dth
    if not sw > 0.0:
        return False, ox, oy, oth
    return True, ox + sx / sw, oy + sy / sw, oth + st / sw


@njit(cache=True)
def _landscape_var(cand, lam, k, order, x, y, res, out):
    """Position variance [m²] of a match read off its score landscape: the larger eigenvalue of the
    covariance about the read-out ``(x, y)`` of the ``k`` best candidates of the last round,
    weighted ``λ_i - λ_(k+1)`` (the weights of the top-mean read-out), plus the variance of a
    uniform error over a cell (``res² / 12``, the resolution of λ). A sharp peak gives the cell's
    floor; a flat top (a corridor, a featureless room) the spread of the candidates themselves."""
    n = lam.shape[0]
    kk = min(k, n - 1)
    for i in range(n):
        order[i] = i
    for r in range(kk + 1):  # partial selection of the kk + 1 best
        best = r
        for i in range(r + 1, n):
            if lam[order[i]] > lam[order[best]]:
                best = i
        v = order[best]
        order[best] = order[r]
        order[r] = v
    floor = lam[order[kk]]
    sw = 0.0
    sxx = 0.0
    syy = 0.0
    sxy = 0.0
    for i in range(kk):
        j = order[i]
        w = lam[j] - floor
        if not w > 0.0:
            continue
        dx = cand[j, 0] - x
        dy = cand[j, 1] - y
        sw += w
        sxx += w * dx * dx
        syy += w * dy * dy
        sxy += w * dx * dy
    floor_var = res * res / 12.0
    if not sw > 0.0:  # every candidate ties: the spread of all of them
        for j in range(n):
            dx = cand[j, 0] - x
            dy = cand[j, 1] - y
            sxx += dx * dx
            syy += dy * dy
            sxy += dx * dy
        sw = n
    a = sxx / sw
    b = syy / sw
    c = sxy / sw
    root = math.sqrt(0.25 * (a - b) * (a - b) + c * c)
    out[0] = 0.5 * (a + b) + root + floor_var  # larger eigenvalue: the guard's position variance
    out[6] = max(0.5 * (a + b) - root, 0.0) + floor_var  # smaller eigenvalue
    out[7] = 0.5 * math.atan2(2.0 * c, a - b)  # direction of the larger one [rad, grid frame]


@njit(cache=True)
def _median(values, n):
    """``np.median`` of ``values[:n]``."""
    s = values[:n].copy()
    for i in range(1, n):  # insertion sort (n <= recovery_history; np.sort costs compile time)
        v = s[i]
        j = i - 1
        while j >= 0 and s[j] > v:
            s[j + 1] = s[j]
            j -= 1
        s[j + 1] = v
    if n % 2:
        return s[n // 2]
    return (s[n // 2 - 1] + s[n // 2]) / 2.0


@njit(cache=True)
def _to_world(x, y, th, fp, out, j):
    """:meth:`GridFrame.to_world` of a grid-frame pose into ``out[j:j + 3]``."""
    x = x + fp[F_FRAME_OFFSET]
    y = y + fp[F_FRAME_OFFSET]
    if fp[F_FRAME_YAW] == 0.0:
        out[j] = x
        out[j + 1] = y
        out[j + 2] = th
    else:
        c = fp[F_FRAME_COS]
        s = fp[F_FRAME_SIN]
        out[j] = c * x - s * y
        out[j + 1] = s * x + c * y
        out[j + 2] = _wrap(th + fp[F_FRAME_YAW])


@njit(cache=True)
def _push_recent(recent, istate, t, cap, lam):
    """deque(maxlen=cap) of accepted λ (order does not matter for the median)."""
    n_recent = istate[R_COUNT + 2 * t]
    head = istate[R_HEAD + 2 * t]
    recent[head] = lam
    istate[R_HEAD + 2 * t] = (head + 1) % cap
    if n_recent < cap:
        istate[R_COUNT + 2 * t] = n_recent + 1


@njit(cache=True)
def _z_chance(n_scored):
    """The z-score the best of ``n_scored`` candidates reaches by chance alone: ``sqrt(2 ln n)``, the
    expected maximum of ``n`` standard normal scores (about 2.8 for 50, 3.6 for 600)."""
    return math.sqrt(2.0 * math.log(max(n_scored, 2.0)))


@njit(cache=True)
def _z_gain(ev):
    """How much better the best candidate explains the scan than the prediction, in standard errors:
    the difference of their excess matched-cell counts (S_ME over a random placement's) over the
    Poisson standard error of the cells either one matches, ``sqrt(S_ME_best + S_ME_pred + 1)``."""
    return (ev[2] - ev[4]) / math.sqrt(ev[1] + ev[3] + 1.0)


@njit(cache=True)
def _z_support(ev):
    """How well the scan at the best candidate agrees with the map, in standard errors: its excess
    matched-cell count over a random placement's, over the count's Poisson standard error,
    ``x / sqrt(S_ME + 1)`` (near 0 for a scan from somewhere else or a featureless place, 5-10 for
    a weak but real match on a cluttered real log, tens for a clean one)."""
    return ev[2] / math.sqrt(ev[1] + 1.0)


@njit(cache=True)
def _guard_test(accepted, ev):
    """The guard's test of a match from its landscape summary ``ev`` (:func:`_match`'s ``var_out``):
    ``(good, quality)``. With ``z_c`` the z-score the best of that many candidates reaches by
    chance (:func:`_z_chance`), the match is good if it was accepted and the scan is supported by
    the map at it (:func:`_z_support` >= z_c). The candidates lie within the odometry's spread of
    the prediction, which is no likelier a priori than any of them, so the best supported one is
    taken even when it is only a little better than the prediction (keeping the prediction then is
    what drifts, on real odometry). A scan the map does not support anywhere near the prediction (a
    scan from elsewhere, a featureless place, a prediction far outside the search) is not good; the
    caller then searches wide and takes that match only if it is supported and clearly better than
    the prediction (:func:`_z_gain` >= z_c), else keeps the prediction. ``quality``: the support's
    z over z_c (>= 1 for a good match)."""
    zc = _z_chance(ev[5])
    z = _z_support(ev)
    return accepted and z >= zc, z / zc


@njit(cache=True)
def _track(t, hits, odom, logodds, sums, bits, cent, origin, tstate, istate, fp, ip, halton, work, addr):
    """One :meth:`PoseTracker.step` of tracker ``t`` (or its initialisation: the pose in ``trk`` is
    kept and the odometry stored); fills its output row."""
    row = tstate[t, T_OUT:T_OUT + N_OUT]
    for j in range(row.shape[0]):
        row[j] = 0.0
    st = tstate[t, :T_OUT]
    rng_fn = addr[A_RNG_FN]
    rng_state = addr[A_RNG_STATE]
    ndtri_fn = addr[A_NDTRI]
    n_base = ip[I_NCAND] - 1
    if st[6] == 0.0:
        st[3] = odom[0]
        st[4] = odom[1]
        st[5] = odom[2]
        st[6] = 1.0
        st[7] = 0.0
        _to_world(st[0], st[1], st[2], fp, row, np.int64(O_TRACK))
        return
    # increment = relative3(prev_odom, odom); prediction = compose3(pose, increment)
    c = math.cos(st[5])
    s = math.sin(st[5])
    dx = odom[0] - st[3]
    dy = odom[1] - st[4]
    inc_x = c * dx + s * dy
    inc_y = -s * dx + c * dy
    inc_th = _wrap(odom[2] - st[5])
    c = math.cos(st[2])
    s = math.sin(st[2])
    pred_x = st[0] + c * inc_x - s * inc_y
    pred_y = st[1] + s * inc_x + c * inc_y
    pred_th = _wrap(st[2] + inc_th)
    em_row0 = origin[0]
    em_col0 = origin[1]
    pose = np.empty(3)
    var = np.zeros(N_VAR)
    guard = ip[I_GUARD] != 0
    lam, lam_pred, accepted, n_points, n_scored = _match(
        logodds, bits, em_row0, em_col0, hits, pred_x, pred_y, pred_th, inc_x, inc_y, inc_th, fp[F_XY_BASE],
        fp[F_TH_BASE], ip[I_NCAND], halton[:n_base], fp, ip, work, istate, rng_fn, rng_state, ndtri_fn, pose, var)
    recovered = False
    recent = tstate[t, T_REC:]
    n_recent = istate[R_COUNT + 2 * t]
    if ip[I_REC_ON]:
        if n_recent >= ip[I_REC_MIN_HISTORY] and lam < fp[F_REC_RATIO] * _median(recent, n_recent):
            wide = np.empty(3)
            w_var = np.zeros(N_VAR)
            w_lam, w_lam_pred, w_acc, w_n_points, w_n_scored = _match(
                logodds, bits, em_row0, em_col0, hits, pred_x, pred_y, pred_th, inc_x, inc_y, inc_th,
                fp[F_REC_XY_BASE], fp[F_REC_TH_BASE], ip[I_REC_NCAND], halton[n_base:n_base + ip[I_REC_NCAND] - 1],
                fp, ip, work, istate, rng_fn, rng_state, ndtri_fn, wide, w_var)
            if w_lam > lam:
                pose[0] = wide[0]
                pose[1] = wide[1]
                pose[2] = wide[2]
                var[:] = w_var
                lam, lam_pred, accepted, n_points = w_lam, w_lam_pred, w_acc, w_n_points
                n_scored = w_n_scored + n_scored
                recovered = True
        if accepted and not guard:
            _push_recent(recent, istate, t, ip[I_REC_HISTORY], lam)
    rejected = False
    quality = lam
    if guard:
        good, quality = _guard_test(accepted, var)
        for j in range(N_EVIDENCE):
            row[O_EVIDENCE + j] = var[1 + j]
        if not good and ip[I_REC_HALTON]:
            # no distinct peak near the prediction: the prediction may be far off (or the scan from
            # elsewhere); search wide around it at once, and take that match only if it is distinct
            # and clearly better than the prediction in its own landscape
            wide = np.empty(3)
            w_var = np.zeros(N_VAR)
            w_lam, w_lam_pred, w_acc, w_n_points, w_n_scored = _match(
                logodds, bits, em_row0, em_col0, hits, pred_x, pred_y, pred_th, inc_x, inc_y, inc_th,
                fp[F_REC_XY_BASE], fp[F_REC_TH_BASE], ip[I_REC_NCAND], halton[n_base:n_base + ip[I_REC_NCAND] - 1],
                fp, ip, work, istate, rng_fn, rng_state, ndtri_fn, wide, w_var)
            n_scored += w_n_scored
            w_good, w_quality = _guard_test(w_acc, w_var)
            if w_good and _z_gain(w_var) >= _z_chance(w_var[5]):
                pose[0] = wide[0]
                pose[1] = wide[1]
                pose[2] = wide[2]
                var[:] = w_var
                lam, lam_pred, accepted, n_points = w_lam, w_lam_pred, w_acc, w_n_points
                good, quality, recovered = True, w_quality, True
        if good:
            istate[K_REJECTS + t] = 0
            _push_recent(recent, istate, t, ip[I_REC_HISTORY], lam)
        else:
            istate[K_REJECTS + t] += 1
            rejected = True
            accepted = False
            pose[0] = pred_x
            pose[1] = pred_y
            pose[2] = pred_th
    refined = False
    if accepted and ip[I_REF_ITERS] > 0 and ip[I_HAS_SUMS] and logodds.size > 0:
        x, y, th, ok, _ = _icp(logodds, cent, bits, em_row0, em_col0, hits, pose[0], pose[1], pose[2], fp[F_RES],
                               ip[I_REF_SEARCH], fp[F_REF_MAX_PAIR], ip[I_REF_ITERS], ip[I_REF_MIN_PAIRS])
        if ok and not (_py_hypot(x - pose[0], y - pose[1]) > fp[F_REF_MAX_SHIFT]
                       or abs(_wrap(th - pose[2])) > fp[F_REF_MAX_ROT]):
            pose[0] = x
            pose[1] = y
            pose[2] = _wrap(th)
            refined = True
    if guard:  # position variance: odometry (the candidate spread is its 1 sigma) then the match
        d = _py_hypot(inc_x, inc_y)
        s_xy = fp[F_XY_BASE] + fp[F_XY_PER_M] * d + fp[F_XY_PER_RAD] * abs(inc_th)
        v_pred = st[7] + s_xy * s_xy
        st[7] = 1.0 / (1.0 / v_pred + 1.0 / var[0]) if accepted and var[0] > 0.0 else v_pred
        row[O_SIGMA] = math.sqrt(st[7])
        row[O_QUALITY] = quality
        row[O_REJECTED] = rejected
    st[0] = pose[0]
    st[1] = pose[1]
    st[2] = pose[2]
    st[3] = odom[0]
    st[4] = odom[1]
    st[5] = odom[2]
    row[O_HAS] = 1.0
    _to_world(pose[0], pose[1], pose[2], fp, row, np.int64(O_POSE))
    _to_world(pred_x, pred_y, pred_th, fp, row, np.int64(O_PRED))
    row[O_LAM] = lam
    row[O_LAM_PRED] = lam_pred
    row[O_ACCEPTED] = accepted
    row[O_N_POINTS] = n_points
    row[O_N_SCORED] = n_scored
    row[O_RECOVERED] = recovered
    row[O_REFINED] = refined
    _to_world(pose[0], pose[1], pose[2], fp, row, np.int64(O_TRACK))


@njit(cache=True)
def _mark(stamps, free_list, n_free, idx, stamp):
    if stamps[idx] != stamp:
        stamps[idx] = stamp
        free_list[n_free] = idx
        return n_free + 1
    return n_free


@njit(cache=True)
def _bayes(logodds, bits, i, j, d, lo, hi, l_occ):
    # eqs. (6)-(7) in log-odds, clamped (kernels.merge_window), and the cell's b_E bit
    v = logodds[i, j] + d
    if v < lo:
        v = lo
    elif v > hi:
        v = hi
    logodds[i, j] = v
    _set_bit(bits, i, j, logodds[i, j] > l_occ)


@njit(cache=True)
def _merge_scan(rays, is_hit, frac, n_hits, g, d_hit, pose, logodds, sums, bits, cent, origin, work, istate, fp,
                ip):
    """EM ← EM ⊕ measurement map of the scan at ``pose`` (eqs. 1, 6-7) and, with hit sums, the
    returns added to them: :func:`kernels.measurement_window` + :meth:`EnvironmentalMap.merge`
    (+ ``add_hits``), with the same ray traversal and the same cells, but the window's hit and
    free cells collected in lists (``work`` scratch, stamped instead of cleared) so that only
    they are visited, and the b_E bitmap (and the hit centroids) updated with them. Returns
    ``(logodds, sums, bits, cent, grew)``: the EM arrays, new ones if the map grew."""
    res = fp[F_RES]
    size = ip[I_SIZE]
    shift = _stride_shift(size)
    mask = (1 << shift) - 1
    n_s = size << shift
    stamps = work[:n_s]
    counts = work[n_s:2 * n_s]
    free_list = work[2 * n_s:2 * n_s + size * size]
    hit_list = work[2 * n_s + size * size:2 * n_s + 2 * size * size]
    x = pose[0]
    y = pose[1]
    theta = pose[2]
    half = size // 2
    row0, col0 = window_origin(x, y, res, half)
    has_sums = ip[I_HAS_SUMS] != 0
    l_occ = np.float32(fp[F_L_OCC])
    logodds, sums, bits, cent, grew = _ensure(logodds, sums, bits, cent, origin, has_sums, row0, col0, size, size,
                                              ip[I_EM_MARGIN])
    stamp = istate[K_STAMP] + 1
    if stamp >= 2**31 - 2:
        for q in range(stamps.shape[0]):
            stamps[q] = 0
        stamp = 1
    istate[K_STAMP] = stamp
    # --- free cells: kernels.measurement_window, operation for operation
    c = math.cos(theta)
    s = math.sin(theta)
    xs = x / res - col0
    ys = y / res - row0
    su = xs + (c * g[G_MX] - s * g[G_MY]) / res
    sv = ys + (s * g[G_MX] + c * g[G_MY]) / res
    n_rays = rays.shape[0]
    pxs = np.empty(n_rays)  # the end points in cell units, once for the free and the hit pass
    pys = np.empty(n_rays)
    for k in range(n_rays):
        pxs[k] = rays[k, 0] / res
        pys[k] = rays[k, 1] / res
    hi_edge = size - 1e-9  # _clip_segment's window edge
    n_free = 0
    for k in range(n_rays):
        px = pxs[k]
        py = pys[k]
        eu = xs + c * px - s * py
        ev = ys + s * px + c * py
        f = frac[k]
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
        au = su + t0 * du
        av = sv + t0 * dv
        bu = su + t1 * du
        bv = sv + t1 * dv
        end_inside = t1 >= 1.0
        ends_in_return = is_hit[k] and f >= 1.0
        j = int(math.floor(au))
        i = int(math.floor(av))
        je = int(math.floor(bu))
        ie = int(math.floor(bv))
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
                n_free = _mark(stamps, free_list, n_free, (i << shift) | j, stamp)
            if t_max_u < t_max_v:
                j += step_j
                t_max_u += t_delta_u
            else:
                i += step_i
                t_max_v += t_delta_v
        if not (end_inside and ends_in_return) and 0 <= i < size and 0 <= j < size:
            n_free = _mark(stamps, free_list, n_free, (i << shift) | j, stamp)
    # --- hit counts
    n_hit_cells = 0
    for k in range(n_rays):
        if not is_hit[k]:
            continue
        px = pxs[k]
        py = pys[k]
        j = int(math.floor(xs + c * px - s * py))
        i = int(math.floor(ys + s * px + c * py))
        if 0 <= i < size and 0 <= j < size:
            idx = (i << shift) | j
            if counts[idx] == 0:
                hit_list[n_hit_cells] = idx
                n_hit_cells += 1
            counts[idx] += 1
    # --- eqs. (6)-(7) on the hit cells, then on the free cells without a hit
    oi = row0 - origin[0]
    oj = col0 - origin[1]
    lo = fp[F_LO_MIN]
    hi = fp[F_LO_MAX]
    p_add = g[G_P_ADD]
    p_hit_max = fp[F_P_HIT_MAX]
    for t in range(n_hit_cells):
        idx = hit_list[t]
        n = counts[idx]
        if n < d_hit.shape[0]:
            d = d_hit[n]
        else:
            p = 0.5 + p_add * n
            if p > p_hit_max:
                p = p_hit_max
            d = math.log(p / (1.0 - p))
        _bayes(logodds, bits, oi + (idx >> shift), oj + (idx & mask), d, lo, hi, l_occ)
    p_min = fp[F_P_MIN]
    l_free = math.log(p_min / (1.0 - p_min))
    for t in range(n_free):
        idx = free_list[t]
        if counts[idx] == 0:
            _bayes(logodds, bits, oi + (idx >> shift), oj + (idx & mask), l_free, lo, hi, l_occ)
    for t in range(n_hit_cells):
        counts[hit_list[t]] = 0
    # --- hit sums (EnvironmentalMap.add_hits: bounding box, growth, refinement.accumulate_hit_sums,
    # the same arithmetic in one pass), and the centroids of the cells they changed
    if has_sums and n_hits > 0:
        wxs = np.empty(n_hits)
        wys = np.empty(n_hits)
        gjs = np.empty(n_hits, dtype=np.int64)
        gis = np.empty(n_hits, dtype=np.int64)
        c_lo = np.int64(1 << 62)  # np.int64: no literal-typed specialisation of _ensure
        c_hi = np.int64(-(1 << 62))
        r_lo = np.int64(1 << 62)
        r_hi = np.int64(-(1 << 62))
        for p in range(n_hits):
            wx = x + c * rays[p, 0] - s * rays[p, 1]
            wy = y + s * rays[p, 0] + c * rays[p, 1]
            j = int(math.floor(wx / res))
            i = int(math.floor(wy / res))
            wxs[p] = wx
            wys[p] = wy
            gjs[p] = j
            gis[p] = i
            c_lo = min(c_lo, j)
            c_hi = max(c_hi, j)
            r_lo = min(r_lo, i)
            r_hi = max(r_hi, i)
        logodds, sums, bits, cent, grew2 = _ensure(logodds, sums, bits, cent, origin, has_sums, r_lo, c_lo,
                                                   r_hi - r_lo + 1, c_hi - c_lo + 1, ip[I_EM_MARGIN])
        grew = grew or grew2
        h_em, w_em = logodds.shape
        for p in range(n_hits):
            i = gis[p] - origin[0]
            j = gjs[p] - origin[1]
            if 0 <= i < h_em and 0 <= j < w_em:
                sums[i, j, 0] += wxs[p]
                sums[i, j, 1] += wys[p]
                sums[i, j, 2] += 1.0
                # the cell's centroid, once its run of consecutive returns is complete (a cell
                # visited again later is updated again then)
                if p + 1 == n_hits or gis[p + 1] != gis[p] or gjs[p + 1] != gjs[p]:
                    _set_centroid(cent, sums, i, j)
    return logodds, sums, bits, cent, grew


@njit(cache=True, nogil=True)
def slam_update(logodds, sums, bits, cent, origin, em_version, tstate, istate, fp, ip, halton, work, addr,
                do_merge_scan, m_scan, m_ranges, m_odom, do_match_only, o_scan, o_ranges, o_odom):
    """One update, GIL released.

    With ``do_merge_scan``: tracker 0 (the leader of a follower, or the single robot) steps with the
    returns of ``m_ranges`` (or is initialised), then that scan's measurement map is merged into
    the EM at its pose (steps 3-4 of §3.1). With ``do_match_only``: tracker 1 (the follower itself)
    steps with the returns of ``o_ranges`` against the updated EM, which it does not change
    (step 5). ``m_scan`` / ``o_scan`` are the scanners' constants (:func:`scanner_params`),
    ``halton`` the Halton points of the search and then those of the recovery search, ``addr``
    the generator's and ``ndtri``'s C addresses (:data:`A_RNG_FN` ...). ``bits`` is the b_E
    bitmap of the EM and ``cent`` the hit centroids of its cells (with hit sums), both rebuilt when
    ``em_version`` (bumped by every change of the EM from Python) differs from the one they were
    built for. Returns ``(logodds, sums, bits, cent, grew)``: the EM arrays, new ones if the map
    grew, the bitmap and the centroids.
    """
    grew = False
    tstate[:, T_OUT + O_HAS] = 0.0
    l_occ = np.float32(fp[F_L_OCC])
    if istate[K_VERSION] != em_version or bits.shape[0] != logodds.shape[0] \
            or bits.shape[1] != (logodds.shape[1] + 63) >> 6:
        bits = _rebuild_bits(logodds, l_occ)
        if ip[I_HAS_SUMS]:
            cent = _rebuild_centroids(sums)
        istate[K_VERSION] = em_version
    if do_merge_scan:
        n = m_ranges.shape[0]
        m_cos = m_scan[G_N:G_N + n]
        m_sin = m_scan[G_N + n:G_N + 2 * n]
        rays, is_hit, frac, n_hits = scan_to_points(m_ranges, m_cos, m_sin, m_scan[G_MX], m_scan[G_MY],
                                                    m_scan[G_MIN], m_scan[G_MAX], ip[I_FREE_NO_RETURN] != 0,
                                                    fp[F_FREE_MARGIN], fp[F_SURFACE_MARGIN])
        hits = rays[:n_hits]
        _track(np.int64(0), hits, m_odom, logodds, sums, bits, cent, origin, tstate, istate, fp, ip, halton, work, addr)
        # the guard merges no scan whose match it rejected, unless too many were rejected in a row
        # (then the map must grow with the prediction: a place no earlier scan saw)
        if not (ip[I_GUARD] and tstate[0, T_OUT + O_REJECTED] != 0.0
                and istate[K_REJECTS] < ip[I_GUARD_MERGE_AFTER]):
            logodds, sums, bits, cent, grew = _merge_scan(rays, is_hit, frac, n_hits, m_scan, m_scan[G_N + 2 * n:],
                                                          tstate[0, :3], logodds, sums, bits, cent, origin, work,
                                                          istate, fp, ip)
    if do_match_only:
        n = o_ranges.shape[0]
        if ip[I_SEED_OWN] and tstate[1, 6] == 0.0:  # the own first scan at the known initial pose
            rays, is_hit, frac, n_hits = scan_to_points(o_ranges, o_scan[G_N:G_N + n], o_scan[G_N + n:G_N + 2 * n],
                                                        o_scan[G_MX], o_scan[G_MY], o_scan[G_MIN], o_scan[G_MAX],
                                                        ip[I_FREE_NO_RETURN] != 0, fp[F_FREE_MARGIN],
                                                        fp[F_SURFACE_MARGIN])
            logodds, sums, bits, cent, g2 = _merge_scan(rays, is_hit, frac, n_hits, o_scan, o_scan[G_N + 2 * n:],
                                                        tstate[1, :3], logodds, sums, bits, cent, origin, work,
                                                        istate, fp, ip)
            grew = grew or g2
        hits = scan_hits(o_ranges, o_scan[G_N:G_N + n], o_scan[G_N + n:G_N + 2 * n], o_scan[G_MX], o_scan[G_MY],
                         o_scan[G_MIN], o_scan[G_MAX])
        _track(np.int64(1), hits, o_odom, logodds, sums, bits, cent, origin, tstate, istate, fp, ip, halton, work, addr)
    for t in range(2):  # the world pose of every initialised tracker, stepped or not
        if tstate[t, 6] != 0.0:
            _to_world(tstate[t, 0], tstate[t, 1], tstate[t, 2], fp, tstate[t], np.int64(T_OUT + O_TRACK))
    return logodds, sums, bits, cent, grew
