"""The EM as the compiled update stores it: growth, the b_E bitmap and the hit centroids.

Beside the EM (:class:`~platoon_env.slam.fused.state.EMArrays`) the kernel keeps a bitmap of its
occupied cells (b_E of eq. 4, one bit per cell, ``bits[i, j >> 6] >> (j & 63)``, aligned with the
EM array) that the merges keep up to date: Σb_E over a candidate's window is then a difference of
popcount prefix sums down the window's column strip (:func:`column_prefix`) instead of a
summed-area table over the whole search region, b_E of a hit cell is one bit, and the ICP finds
the occupied cells around a return from it (:func:`row_bits`). With hit sums it also keeps each
cell's hit centroid ``(Σx / n, Σy / n)`` (NaN without hits), divided once per change instead of
once per visit. Both are rebuilt when the EM was changed from Python.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from platoon_env.slam.fused.exact import popcount
from platoon_env.slam.fused.state import EMArrays

__all__ = ["ensure", "rebuild_bits", "rebuild_centroids", "set_centroid", "set_bit", "row_bits", "column_prefix"]

_ONES = np.uint64(0xFFFFFFFFFFFFFFFF)


@njit(cache=True, inline="always")
def _grown_bounds(em, margin, row0, col0, height, width):
    """``(r0, c0, r1, c1)``: the global cells of the grown EM (the growth rule of
    :meth:`EnvironmentalMap.ensure <platoon_env.slam.envmap.EnvironmentalMap.ensure>`)."""
    h, w = em.logodds.shape
    er0 = em.origin[0]
    ec0 = em.origin[1]
    if em.logodds.size == 0:
        return row0 - margin, col0 - margin, row0 + height + margin, col0 + width + margin
    nr0 = min(er0, row0 - margin) if row0 < er0 else er0
    nc0 = min(ec0, col0 - margin) if col0 < ec0 else ec0
    nr1 = max(er0 + h, row0 + height + margin) if row0 + height > er0 + h else er0 + h
    nc1 = max(ec0 + w, col0 + width + margin) if col0 + width > ec0 + w else ec0 + w
    return nr0, nc0, nr1, nc1


@njit(cache=True, inline="always")
def _grown_logodds(em, nh, nw, oi, oj):
    """The log-odds and the bitmap moved into ``(nh, nw)`` arrays at offset ``(oi, oj)``; rows are
    copied through 1-D views (a 2-D slice assignment costs seconds of compile time)."""
    logodds, bits = em.logodds, em.bits
    h, w = logodds.shape
    grown = np.zeros((nh, nw), dtype=np.float32)
    new_bits = np.zeros((nh, (nw + 63) >> 6), dtype=np.uint64)
    if logodds.size == 0:
        return grown, new_bits
    for i in range(h):
        dst = grown[oi + i]
        src = logodds[i]
        for j in range(w):
            dst[oj + j] = src[j]
    sh = np.uint64(oj & 63)  # the bitmap, shifted by oj bits (its bits past column w are 0)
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
    return grown, new_bits


@njit(cache=True, inline="always")
def _grown_sums(em, nh, nw, oi, oj):
    """The hit sums and centroids moved into ``(nh, nw)`` arrays at offset ``(oi, oj)``."""
    sums, cent = em.sums, em.cent
    new_sums = np.zeros((nh, nw, 3))
    new_cent = np.empty((nh, nw, 2))
    for i in range(nh):  # NaN: no hits (loops rather than fill(): less to compile)
        for j in range(nw):
            new_cent[i, j, 0] = np.nan
            new_cent[i, j, 1] = np.nan
    if em.logodds.size == 0:
        return new_sums, new_cent
    h, w = em.logodds.shape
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
    return new_sums, new_cent


@njit(cache=True)
def ensure(em, grid, row0, col0, height, width):
    """``(em, grew)``: the EM grown (new arrays, the growth rule of ``EnvironmentalMap.ensure``) to
    cover the global cells ``[row0, row0 + height) x [col0, col0 + width)``, its bitmap and (with hit
    sums) its sums and centroids with it, the origin updated in place; or the same EM."""
    h, w = em.logodds.shape
    er0 = em.origin[0]
    ec0 = em.origin[1]
    if em.logodds.size != 0 and row0 >= er0 and col0 >= ec0 and row0 + height <= er0 + h \
            and col0 + width <= ec0 + w:
        return em, False
    nr0, nc0, nr1, nc1 = _grown_bounds(em, grid.em_margin, row0, col0, height, width)
    nh = nr1 - nr0
    nw = nc1 - nc0
    logodds, bits = _grown_logodds(em, nh, nw, er0 - nr0, ec0 - nc0)
    sums, cent = em.sums, em.cent
    if grid.has_sums:
        sums, cent = _grown_sums(em, nh, nw, er0 - nr0, ec0 - nc0)
    em.origin[0] = nr0
    em.origin[1] = nc0
    return EMArrays(logodds, sums, bits, cent, em.origin), True


@njit(cache=True, inline="always")
def rebuild_bits(logodds, l_occ):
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
def set_centroid(cent, sums, i, j):
    cnt = sums[i, j, 2]
    if cnt > 0.0:
        cent[i, j, 0] = sums[i, j, 0] / cnt
        cent[i, j, 1] = sums[i, j, 1] / cnt
    else:
        cent[i, j, 0] = np.nan
        cent[i, j, 1] = np.nan


@njit(cache=True, inline="always")
def rebuild_centroids(sums):
    """``(H, W, 2)`` hit centroid ``(Σx / n, Σy / n)`` of every cell of the EM's hit sums, NaN where
    ``n = 0``."""
    h, w = sums.shape[0], sums.shape[1]
    cent = np.empty((h, w, 2))
    for i in range(h):
        for j in range(w):
            set_centroid(cent, sums, i, j)
    return cent


@njit(cache=True)
def set_bit(bits, i, j, b):
    m = np.uint64(1) << np.uint64(j & 63)
    if b:
        bits[i, j >> 6] |= m
    else:
        bits[i, j >> 6] &= ~m


@njit(cache=True, inline="always")
def row_bits(bits, i, j_lo, j_hi):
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


@njit(cache=True, inline="always")
def column_prefix(bits, h, w, r_first, n_rows, c0, size, out):
    """``out[r] = Σb_E`` over the cells ``[r_first, r_first + r) x [c0, c0 + size)`` of an EM array of
    ``h x w`` cells (cells outside it count 0), ``r = 0 .. n_rows``: the window sums of every window
    origin in that column strip, by differences."""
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
                t = popcount(row[w_lo] & m_lo & m_hi)
            else:
                t = popcount(row[w_lo] & m_lo) + popcount(row[w_hi] & m_hi)
                for k in range(w_lo + 1, w_hi):
                    t += popcount(row[k])
            acc += int(t)
        out[r + 1] = acc
