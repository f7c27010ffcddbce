"""λ of eq. (2) for many candidate poses at once, from the b_E bitmap (:mod:`.emstore`).

Per candidate, pass 1 (vectorised) maps every return to its window cell, whether inside the
window or not, stored as ``((v + pad) << shift) | (u + pad)`` (:func:`~.state.tag_layout`). Then
the returns whose cell differs from the previous return's are flagged (consecutive beams mostly
share cells), and pass 2 visits only those, eight flags at a time: a cell whose tag is below the
candidate's (cells outside the window hold :data:`TAG_BORDER`; tags only grow) counts for S_M, and
for S_ME if occupied (one bit). S_E is a difference of the column-strip prefix sums of the window's
column offset in the search region (:func:`~.emstore.column_prefix`, computed the first time a
candidate needs it). The same cells as the dense formula, so the same sums and the same λ.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from platoon_env.slam.fused.emstore import column_prefix
from platoon_env.slam.fused.exact import ctz
from platoon_env.slam.fused.state import tag_layout
from platoon_env.slam.kernels import lambda_from_sums, window_origin

__all__ = ["TAG_BORDER", "Points", "ColumnSums", "Scores", "reset_tags", "next_tags", "score"]

#: the scoring tags are int16; this one, above every candidate's, marks the border around the window
TAG_BORDER = 2**15 - 1
#: the matched returns in cell units (robot frame) and, per return, its window cell (pass 1)
Points = namedtuple("Points", ["px", "py", "q"])
#: S_E prefix sums down the column strip of every column offset of the search region, and which of
#: them are computed
ColumnSums = namedtuple("ColumnSums", ["pre", "ok"])
#: per candidate: λ, S_ME (returns' cells occupied in the EM) and its excess ``S_ME - S_M S_E / N``
#: over a random placement of the same cells in the same window (0 for a candidate off the region)
Scores = namedtuple("Scores", ["lam", "s_me", "excess"])


@njit(cache=True, inline="always")
def reset_tags(tags, size):
    """Scoring tags to 0 inside the window, :data:`TAG_BORDER` on the padding around it, so that a
    return outside the window never counts."""
    pad, shift, _ = tag_layout(size)
    for q in range(tags.shape[0]):  # (loops rather than fill(): less to compile)
        tags[q] = TAG_BORDER
    for v in range(pad, pad + size):
        row = v << shift
        for u in range(pad, pad + size):
            tags[row + u] = 0


@njit(cache=True, inline="always")
def next_tags(tags, counters, size, n_cand):
    """The tag below the ``n_cand`` tags of the next round's candidates (the tags start over, from a
    reset, before they would reach :data:`TAG_BORDER`)."""
    c = counters[0]
    tag0 = c.tag
    if not c.tags_ready or tag0 + n_cand >= TAG_BORDER - 1:  # first use, or tags must stay unique
        reset_tags(tags, size)
        c.tags_ready = True
        tag0 = 0
    c.tag = tag0 + n_cand
    return tag0


@njit(cache=True, inline="always")
def _map_returns(pts, cand, k, res, wr0, wc0, pad, shift):
    """Pass 1: every return's window cell at candidate ``k`` (window-local continuous coordinates,
    as the measurement map computes them) into ``pts.q``."""
    c = math.cos(cand[k, 2])
    s = math.sin(cand[k, 2])
    xs = cand[k, 0] / res - wc0
    ys = cand[k, 1] / res - wr0
    fpad = float(pad)
    fstride = float(1 << shift)
    px = pts.px
    py = pts.py
    q = pts.q
    for p in range(px.shape[0]):
        u = np.floor(xs + c * px[p] - s * py[p])
        v = np.floor(ys + s * px[p] + c * py[p])
        q[p] = np.int32((v + fpad) * fstride + (u + fpad))


@njit(cache=True, inline="always")
def _flag_changes(q, chg):
    """``chg[p]``: return ``p`` lies in another cell than return ``p - 1`` (return 0 always)."""
    n = q.shape[0]
    if n > 0:
        chg[0] = 1
    for p in range(1, n):
        chg[p] = q[p] != q[p - 1]


@njit(cache=True, inline="always")
def _count_new_cells(q, chg_words, tags, tag, bits, shape, di, dj, shift):
    """Pass 2: ``(S_M, S_ME)`` of the flagged returns' cells not yet tagged ``tag``; ``di, dj``: the
    EM-array cell of stored cell index 0, ``shape`` the EM array's."""
    h_em, w_em = shape
    mask = (1 << shift) - 1
    q_end = tags.shape[0]
    s_m = 0
    s_me = 0
    for wi in range(chg_words.shape[0]):
        wv = chg_words[wi]
        while wv:
            p = (wi << 3) + (int(ctz(wv)) >> 3)
            wv &= wv - np.uint64(1)  # each flag is one byte 0/1: clears exactly that flag
            qp = q[p]
            if qp < 0 or qp >= q_end:  # unreachable for finite poses; keeps tags in bounds
                continue
            if tags[qp] >= tag:  # outside the window (border tag), or already counted
                continue
            tags[qp] = tag
            s_m += 1
            ei = di + (qp >> shift)
            ej = dj + (qp & mask)
            if 0 <= ei < h_em and 0 <= ej < w_em:
                s_me += (bits[ei, ej >> 6] >> np.uint64(ej & 63)) & np.uint64(1)
    return s_m, s_me


@njit(cache=True)
def score(em, region, pts, cand, grid, tags, tag0, col, out):
    """λ (eq. 2) of every candidate pose ``cand`` into ``out`` (:class:`Scores`), ``-inf`` for a
    candidate whose window leaves the search region ``(rmin, cmin, hr, wr)`` (global cells); the
    tags used are ``tag0 + k + 1``."""
    rmin, cmin, hr, wr = region
    res = grid.res
    size = grid.size
    half = size // 2
    n_cells = size * size
    pad, shift, _ = tag_layout(size)
    shape = em.logodds.shape
    chg_words = np.zeros((pts.px.shape[0] + 7) >> 3, dtype=np.uint64)  # byte p: return p starts a new cell
    chg = chg_words.view(np.uint8)
    lam, s_me_out, excess = out.lam, out.s_me, out.excess
    pre, ok = col.pre, col.ok
    q, bits = pts.q, em.bits
    em_row0 = em.origin[0]
    em_col0 = em.origin[1]
    for k in range(cand.shape[0]):
        lam[k] = -np.inf
        s_me_out[k] = 0.0
        excess[k] = 0.0
        wr0, wc0 = window_origin(cand[k, 0], cand[k, 1], res, half)
        oi = wr0 - rmin
        oj = wc0 - cmin
        if oi < 0 or oj < 0 or oi + size > hr or oj + size > wr:
            continue
        _map_returns(pts, cand, k, res, wr0, wc0, pad, shift)
        _flag_changes(q, chg)
        s_m, s_me = _count_new_cells(q, chg_words, tags, np.int16(tag0 + k + 1), bits, shape, wr0 - em_row0 - pad,
                                     wc0 - em_col0 - pad, shift)
        if not ok[oj]:
            column_prefix(bits, shape[0], shape[1], rmin - em_row0, hr, wc0 - em_col0, size, pre[oj])
            ok[oj] = True
        s_e = pre[oj, oi + size] - pre[oj, oi]
        lam[k] = lambda_from_sums(float(s_m), float(s_e), float(s_me), n_cells)
        s_me_out[k] = float(s_me)
        excess[k] = float(s_me) - float(s_m) * float(s_e) / float(n_cells)
