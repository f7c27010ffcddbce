"""One tracker's step: predict, match, recover, guard, refine, and what it reports.

Per scan a tracker (a follower's leader, the follower itself, or the single robot) predicts
``estimate ⊕ relative(previous odometry, odometry)`` and corrects it by a match (:func:`.match`).
Beyond the paper, each off in the paper's preset unless said otherwise:

* **recovery** (``SlamConfig.recovery``): when the best λ falls below ``ratio`` x the median λ of
  the recent accepted matches (typically a wheel slip far outside the candidates' spread), the
  scan is matched again with the wide search, and the search with the larger λ wins;
* **guard** (``SlamConfig.guard``, on in every preset): a match not supported by the map
  (:mod:`.guard`) is followed at once by the wide search, taken only if supported and clearly
  better than the prediction; otherwise the prediction is kept and the scan is not merged (until
  ``merge_after`` rejections in a row). It also tracks the position variance: the odometry's (the
  candidate spread is its 1 sigma) fused with the match's (its landscape);
* **refinement** (``SlamConfig.refine``): an accepted match is refined below the cell size
  (:mod:`.refine`).
"""

from __future__ import annotations

import math

from numba import njit

from platoon_env.slam.fused.exact import py_hypot, wrap
from platoon_env.slam.fused.guard import guard_test, wide_is_better
from platoon_env.slam.fused.refine import refine_match
from platoon_env.slam.fused.search import Draws, Match, Motion, match

__all__ = ["to_world", "track", "clear_output"]


@njit(cache=True, inline="always")
def to_world(frame, x, y, th):
    """:meth:`GridFrame.to_world <platoon_env.slam.alignment.GridFrame.to_world>` of a grid-frame pose."""
    x = x + frame.offset
    y = y + frame.offset
    if frame.yaw == 0.0:
        return x, y, th
    return frame.cos * x - frame.sin * y, frame.sin * x + frame.cos * y, wrap(th + frame.yaw)


@njit(cache=True, inline="always")
def _set3(arr, v):
    arr[0], arr[1], arr[2] = v[0], v[1], v[2]


@njit(cache=True, inline="always")
def clear_output(o):
    """Every field of an output record to 0."""
    o.has = o.accepted = o.recovered = o.refined = o.rejected = 0.0
    o.x = o.y = o.th = o.pred_x = o.pred_y = o.pred_th = o.track_x = o.track_y = o.track_th = 0.0
    o.lam = o.lam_prediction = o.sigma = o.quality = o.n_points = o.n_scored = 0.0
    o.s_me = o.excess = o.s_me_pred = o.excess_pred = o.scored = o.var_minor = o.direction = 0.0


@njit(cache=True, inline="always")
def _predict(trk, odom):
    """The prediction ``pose ⊕ relative3(last odometry, odometry)`` (:class:`~.search.Motion`)."""
    c = math.cos(trk.odom[2])
    s = math.sin(trk.odom[2])
    dx = odom[0] - trk.odom[0]
    dy = odom[1] - trk.odom[1]
    inc_x = c * dx + s * dy
    inc_y = -s * dx + c * dy
    inc_th = wrap(odom[2] - trk.odom[2])
    c = math.cos(trk.pose[2])
    s = math.sin(trk.pose[2])
    return Motion(trk.pose[0] + c * inc_x - s * inc_y, trk.pose[1] + s * inc_x + c * inc_y,
                  wrap(trk.pose[2] + inc_th), inc_x, inc_y, inc_th)


@njit(cache=True, inline="always")
def _median(values, n):
    """``np.median`` of ``values[:n]``."""
    s = values[:n].copy()
    for i in range(1, n):  # insertion sort (n <= recovery history; np.sort costs compile time)
        v = s[i]
        j = i - 1
        while j >= 0 and s[j] > v:
            s[j + 1] = s[j]
            j -= 1
        s[j + 1] = v
    if n % 2:
        return s[n // 2]
    return (s[n // 2 - 1] + s[n // 2]) / 2.0


@njit(cache=True, inline="always")
def _push_recent(trk, recent, lam):
    """The ring buffer of recent accepted λ (a ``deque(maxlen=len(recent))``; order does not matter
    for the median)."""
    cap = recent.shape[0]
    head = trk.head
    recent[head] = lam
    trk.head = (head + 1) % cap
    if trk.n_recent < cap:
        trk.n_recent = trk.n_recent + 1


@njit(cache=True, inline="always")
def _with_wide(w, n_scored):
    """The wide search's match ``w`` with ``n_scored`` candidates scored in all."""
    return Match(w.lam, w.lam_pred, w.accepted, w.n_points, n_scored, w.x, w.y, w.th, w.landscape)


@njit(cache=True, inline="always")
def _with(m, accepted, n_scored, x, y, th):
    """Match ``m`` with another outcome, candidate count or pose."""
    return Match(m.lam, m.lam_pred, accepted, m.n_points, n_scored, x, y, th, m.landscape)


@njit(cache=True, inline="always")
def _recover(state, t, hits, motion, m, draws):
    """``(match, recovered)``: with a best λ below ``ratio`` x the median of the recent ones, the wide
    search's match if its λ is larger; the accepted λ (without the guard) joins the recent ones."""
    p = state.params
    trk = state.trackers[t]
    recent = state.recent[t]
    recovered = False
    if trk.n_recent >= p.recovery.min_history and m.lam < p.recovery.ratio * _median(recent, trk.n_recent):
        w = match(state.em, hits, motion, p.wide, p.grid, state.scratch, state.counters, draws, p.guard.enabled)
        if w.lam > m.lam:
            m = _with_wide(w, w.n_scored + m.n_scored)
            recovered = True
    if m.accepted and not p.guard.enabled:
        _push_recent(trk, recent, m.lam)
    return m, recovered


@njit(cache=True, inline="always")
def _guard(state, t, hits, motion, m, draws):
    """``(match, good, quality, recovered)``: the guard's test of the match and, when it fails, the
    wide search's match if that one is taken; the rejections in a row and the recent λ follow."""
    p = state.params
    trk = state.trackers[t]
    good, quality = guard_test(m.accepted, m.landscape)
    recovered = False
    if not good:  # no distinct peak near the prediction: the prediction may be far off, search wide
        w = match(state.em, hits, motion, p.wide, p.grid, state.scratch, state.counters, draws, p.guard.enabled)
        take, w_quality = wide_is_better(w.accepted, w.landscape)
        n_scored = m.n_scored + w.n_scored
        m = _with_wide(w, n_scored) if take else _with(m, m.accepted, n_scored, m.x, m.y, m.th)
        if take:
            good, quality, recovered = True, w_quality, True
    if good:
        trk.rejects = 0
        _push_recent(trk, state.recent[t], m.lam)
    else:
        trk.rejects = trk.rejects + 1
    return m, good, quality, recovered


@njit(cache=True, inline="always")
def _guard_variance(state, t, motion, m, accepted):
    """The position variance [m²] after this step: the odometry's (the normal search's spread is its
    1 sigma) fused with the match's when one was taken."""
    s = state.params.search
    trk = state.trackers[t]
    d = py_hypot(motion.dx, motion.dy)
    s_xy = s.xy_base + s.xy_per_m * d + s.xy_per_rad * abs(motion.dth)
    v_pred = trk.var + s_xy * s_xy
    v = m.landscape.var
    trk.var = 1.0 / (1.0 / v_pred + 1.0 / v) if accepted and v > 0.0 else v_pred
    return trk.var


@njit(cache=True, inline="always")
def _report(state, t, motion, m, flags):
    """The tracker's new pose and odometry, and its output record; ``flags = (accepted, recovered,
    refined, rejected)``, the match's pose already the estimate."""
    frame = state.frame
    o = state.out[t]
    o.has = 1.0
    o.x, o.y, o.th = to_world(frame, m.x, m.y, m.th)
    o.pred_x, o.pred_y, o.pred_th = to_world(frame, motion.x, motion.y, motion.th)
    o.lam = m.lam
    o.lam_prediction = m.lam_pred
    o.accepted, o.recovered, o.refined, o.rejected = flags
    o.n_points = m.n_points
    o.n_scored = m.n_scored
    o.track_x, o.track_y, o.track_th = o.x, o.y, o.th


@njit(cache=True, inline="always")
def _evidence(o, land):
    o.s_me, o.excess, o.s_me_pred, o.excess_pred = land.s_me, land.excess, land.s_me_pred, land.excess_pred
    o.scored, o.var_minor, o.direction = land.scored, land.var_minor, land.direction


@njit(cache=True)
def track(state, t, hits, odom):
    """One step of tracker ``t`` with the returns ``hits`` (robot frame) at the odometry pose
    ``odom``, or its initialisation (the pose set by the caller is kept, the odometry stored)."""
    p = state.params
    trk = state.trackers[t]
    o = state.out[t]
    clear_output(o)
    if not trk.initialised:
        _set3(trk.odom, odom)
        trk.initialised = True
        trk.var = 0.0
        o.track_x, o.track_y, o.track_th = to_world(state.frame, trk.pose[0], trk.pose[1], trk.pose[2])
        return
    motion = _predict(trk, odom)
    rng = state.rng[0]
    draws = Draws(rng.next_double, rng.state, p.ndtri)
    m = match(state.em, hits, motion, p.search, p.grid, state.scratch, state.counters, draws, p.guard.enabled)
    recovered = rejected = refined = False
    if p.recovery.enabled:
        m, recovered = _recover(state, t, hits, motion, m, draws)
    quality = m.lam
    if p.guard.enabled:
        _evidence(o, m.landscape)
        m, good, quality, wide = _guard(state, t, hits, motion, m, draws)
        recovered = recovered or wide
        if not good:
            rejected = True
            m = _with(m, False, m.n_scored, motion.x, motion.y, motion.th)
    if m.accepted and p.refine.iterations > 0 and p.grid.has_sums and state.em.logodds.size > 0:
        x, y, th, refined = refine_match(state.em, hits, m.x, m.y, m.th, p.grid.res, p.refine)
        m = _with(m, m.accepted, m.n_scored, x, y, th)
    if p.guard.enabled:
        o.sigma = math.sqrt(_guard_variance(state, t, motion, m, m.accepted))
        o.quality = quality
    _set3(trk.pose, (m.x, m.y, m.th))
    _set3(trk.odom, odom)
    _report(state, t, motion, m, (m.accepted, recovered, refined, rejected))
