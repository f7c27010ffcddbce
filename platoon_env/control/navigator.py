"""A follower's view of its target: the path built from the leader track and its errors on it.

For each follower the navigator holds the two smoothed cubic splines of §4.1 built from its
*estimated* leader track: the leader's own path (knots not offset) along which the gap ``l_t`` is
measured, and the target path (knots offset by ``d1``) that the follower tracks. It gives the
errors that enter eq. (8) and eq. (9) and a few target points ahead.

:class:`PathBatch` keeps the paths of every follower of every world as arrays (the batched
simulator's form); :class:`FollowerNavigator` is one follower's path as a view into a batch of one.
One compiled kernel, parallel over (world, follower) pairs and without the GIL, updates the paths
of a batch: knot selection, the smoothing fit (:mod:`platoon_env.control.smoothing`, FITPACK's
algorithm) and sampling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from platoon_env.config import ObservationConfig, PathConfig
from platoon_env.control.path import PathSamples, interp_clamped, project_polyline, project_pose
from platoon_env.control.smoothing import parcur
from platoon_env.control.spline import sample_spline
from platoon_env.util.kernels import world_kernel

__all__ = ["FollowerNavigator", "PathErrors", "PathBatch", "path_errors", "TRACK_WINDOW"]

TRACK_WINDOW = 200  # [track poses] searched around the previous projection on the raw track
_KNOT_DEDUP_M = 1e-6  # [m] consecutive knots closer than this are one knot
_INTERNAL = dict(no_cpython_wrapper=True, no_cfunc_wrapper=True)  # helpers only called from compiled code


@dataclass(frozen=True)
class PathErrors:
    """Errors of one pose estimate with respect to its target path (all from estimates)."""

    lateral_m: float  # y_d, positive = left of the target path
    heading_rad: float  # theta_d = own heading - path heading
    curvature_per_m: float  # curvature of the target path at the projection (1/rho_d)
    gap_m: float  # l_t: arc length along the leader's path from the projection to the leader
    lookahead_xy_m: np.ndarray  # (K, 2) target-path points ahead, in the follower's frame


@njit(cache=True)
def _knots(tx, ty, tth, track_s, n, s_from, spacing, d1, out_xy, out_chord):
    """Knots of §4.1 from the leader track ``(tx, ty, tth)[:n]`` with arc lengths ``track_s``: the
    newest pose, then one every ``spacing`` of arc length going back to ``s_from``, moved ``d1`` to
    the left of each pose's heading; a knot within 1 um of the knot before it is dropped. Writes
    the knots and their chord-length parameter; returns their number."""
    s_last = track_s[n - 1]
    n_back = max(int(math.ceil((s_last - s_from) / spacing - 1e-9)), 1)
    m = 0
    n_raw = 0
    last_idx = -1
    px = 0.0
    py = 0.0
    for j in range(n_back + 2):
        if j <= n_back:
            target = s_last - spacing * (n_back - j)
            lo = 0  # first index with track_s >= target (searchsorted, side="left")
            hi = n
            while lo < hi:
                mid = (lo + hi) >> 1
                if track_s[mid] < target:
                    lo = mid + 1
                else:
                    hi = mid
            idx = min(lo, n - 1)
        elif last_idx != n - 1:
            idx = n - 1  # the newest pose is always a knot
        else:
            break
        if idx == last_idx:  # the selected indices are sorted: keep each once
            continue
        last_idx = idx
        if d1 == 0.0:
            x = tx[idx]
            y = ty[idx]
        else:
            x = tx[idx] - d1 * math.sin(tth[idx])
            y = ty[idx] + d1 * math.cos(tth[idx])
        if n_raw == 0 or math.hypot(x - px, y - py) > _KNOT_DEDUP_M:
            if m == 0:
                out_chord[0] = 0.0
            else:
                out_chord[m] = out_chord[m - 1] + math.hypot(x - out_xy[m - 1, 0], y - out_xy[m - 1, 1])
            out_xy[m, 0] = x
            out_xy[m, 1] = y
            m += 1
        px = x
        py = y
        n_raw += 1
    return m


@njit(cache=True)
def _track_projection(tx, ty, track_s, n, hint, px, py):
    """Arc length of the projection of ``(px, py)`` on the raw track ``(tx, ty)[:n]``, searching
    ``TRACK_WINDOW`` poses around ``hint``. Returns ``(s, new hint)``."""
    n_seg = n - 1
    i0 = max(0, min(hint, n_seg - 1) - TRACK_WINDOW)
    i1 = min(n_seg, hint + TRACK_WINDOW + 1)
    i, t, _ = project_polyline(tx, ty, px, py, i0, i1)
    return track_s[i] + t * (track_s[i + 1] - track_s[i]), i


@njit(cache=True)
def _arc_lengths(x, y, n, out_s):
    out_s[0] = 0.0
    for i in range(1, n):
        out_s[i] = out_s[i - 1] + math.hypot(x[i] - x[i - 1], y[i] - y[i - 1])


@njit(cache=True)
def _straight(kx0, ky0, kx1, ky1, n_samples, out_x, out_y, out_h, out_k):
    hd = math.atan2(ky1 - ky0, kx1 - kx0)
    for i in range(n_samples):
        t = 0.0 + i * (1.0 / (n_samples - 1)) if i < n_samples - 1 else 1.0
        out_x[i] = kx0 + t * (kx1 - kx0)
        out_y[i] = ky0 + t * (ky1 - ky0)
        out_h[i] = hd
        out_k[i] = 0.0


@njit(cache=True)
def path_errors(target, tn, leader, ln, same, px, py, ptheta, advance_m, lookahead_s, out_lookahead):
    """Errors of the pose ``(px, py, ptheta)`` on the target path ``target`` (``tn`` samples) and
    the leader path ``leader`` (``ln`` samples; the target path itself when ``same``), each a ``(5,
    capacity)`` array of rows x, y, s, heading, curvature as :class:`PathBatch` holds them: returns
    ``(lateral, heading error, curvature, gap, remaining)`` and writes the lookahead points ``(K,
    2)`` in the pose's frame. The gap is the leader path's length minus the arc length of the
    projection, plus ``advance_m`` (how far the leader went since its last track pose);
    ``remaining`` is the target path ahead of the projection (to the newest leader pose, offset)."""
    tx = target[0]
    ty = target[1]
    ts = target[2]
    _, s_t, lateral, dth, kappa, _ = project_pose(tx, ty, ts, target[3], target[4], px, py, ptheta, 0, tn - 1)
    if same:
        s_l = s_t
        length = ts[tn - 1]
    else:
        ls = leader[2]
        _, s_l, _, _, _, _ = project_pose(leader[0], leader[1], ls, leader[3], leader[4], px, py, ptheta, 0, ln - 1)
        length = ls[ln - 1]
    gap = length - s_l + advance_m
    c = math.cos(ptheta)
    s = math.sin(ptheta)
    for q in range(lookahead_s.shape[0]):
        sq = s_t + lookahead_s[q]
        ax = interp_clamped(sq, ts, tx, tn)
        ay = interp_clamped(sq, ts, ty, tn)
        dx = ax - px
        dy = ay - py
        out_lookahead[q, 0] = c * dx + s * dy
        out_lookahead[q, 1] = -s * dx + c * dy
    return lateral, dth, kappa, gap, ts[tn - 1] - s_t


class _Inputs(NamedTuple):
    """What a path update reads: the followers' leader tracks (``(E, F, 3, T)`` rows x, y,
    heading; arc lengths; lengths), own positions and offsets."""

    track: np.ndarray
    track_s: np.ndarray
    track_n: np.ndarray
    own_xy: np.ndarray
    d1: np.ndarray


class _Fits(NamedTuple):
    """Per follower and path (0: the leader's path, 1: the target path): the knots (``(E, F, 2, K,
    2)``, chord parameter, count), the fitted spline (knots ``spl_t``, coefficients ``spl_c``, knot
    count ``spl_n``, FITPACK's ``ier``), the samples each follower needs (``need``), the projection
    hint on the raw track and unit weights (``K``)."""

    knots: np.ndarray
    chord: np.ndarray
    counts: np.ndarray
    spl_t: np.ndarray
    spl_c: np.ndarray
    spl_n: np.ndarray
    ier: np.ndarray
    need: np.ndarray
    hint: np.ndarray
    ones: np.ndarray


class _Paths(NamedTuple):
    """The sampled paths (see :class:`PathBatch`) and the followers whose sampling waits for
    more capacity (``pending``)."""

    leader: np.ndarray
    target: np.ndarray
    n_leader: np.ndarray
    n_target: np.ndarray
    same: np.ndarray
    has_path: np.ndarray
    pending: np.ndarray


@njit(cache=True, **_INTERNAL)
def _pair_knots(e, f, inp, fits, behind_m, spacing_m):
    """Knots of both paths of follower ``(e, f)`` (path 0: the leader's path, knots not offset;
    path 1: the target path, offset ``d1`` — 0 knots when ``d1 == 0``, the target path is then the
    leader's): projection of the own position on the raw track (updating the hint), knots from
    ``behind_m`` behind it to the newest track pose."""
    n = inp.track_n[e, f]
    tx = inp.track[e, f, 0]
    ty = inp.track[e, f, 1]
    tth = inp.track[e, f, 2]
    ts = inp.track_s[e, f]
    s_own, h = _track_projection(tx, ty, ts, n, fits.hint[e, f], inp.own_xy[e, f, 0], inp.own_xy[e, f, 1])
    fits.hint[e, f] = h
    s_from = s_own - behind_m
    fits.counts[e, f, 0] = _knots(tx, ty, tth, ts, n, s_from, spacing_m, 0.0, fits.knots[e, f, 0], fits.chord[e, f, 0])
    fits.counts[e, f, 1] = 0
    d1 = inp.d1[e, f]
    if d1 != 0.0:
        fits.counts[e, f, 1] = _knots(tx, ty, tth, ts, n, s_from, spacing_m, d1, fits.knots[e, f, 1],
                                      fits.chord[e, f, 1])


@njit(cache=True, **_INTERNAL)
def _pair_samples(e, f, fits, paths, sample_spacing_m, max_curvature):
    """Sample the fitted splines (or straight segments for two knots) of follower ``(e, f)`` into
    its leader and target paths; a path with fewer than two distinct knots (or a failed fit) keeps
    the previous paths."""
    counts = fits.counts
    is_same = counts[e, f, 1] == 0
    if counts[e, f, 0] < 2 or (not is_same and counts[e, f, 1] < 2):
        return
    if fits.ier[e, f, 0] > 3 or fits.ier[e, f, 1] > 3:
        return
    for p in range(1 if is_same else 2):
        m = counts[e, f, p]
        total = fits.chord[e, f, p, m - 1]
        n_samples = max(int(math.ceil(total / sample_spacing_m)) + 1, 2)
        row = paths.leader[e, f] if p == 0 else paths.target[e, f]
        degree = min(3, m - 1)
        if degree == 1:
            kn = fits.knots[e, f, p]
            _straight(kn[0, 0], kn[0, 1], kn[m - 1, 0], kn[m - 1, 1], n_samples, row[0], row[1], row[3], row[4])
        else:
            nt = fits.spl_n[e, f, p]
            sample_spline(fits.spl_t[e, f, p, :nt], fits.spl_c[e, f, p, : nt - degree - 1], degree, total, n_samples,
                          max_curvature, row[0], row[1], row[3], row[4])
        _arc_lengths(row[0], row[1], n_samples, row[2])
        if p == 0:
            paths.n_leader[e, f] = n_samples
        else:
            paths.n_target[e, f] = n_samples
    if is_same:
        n = paths.n_leader[e, f]
        for q in range(5):
            for i in range(n):
                paths.target[e, f, q, i] = paths.leader[e, f, q, i]
        paths.n_target[e, f] = n
    paths.same[e, f] = is_same
    paths.has_path[e, f] = True


@njit(cache=True, **_INTERNAL)
def _pair_need(e, f, fits, sample_spacing_m):
    """Samples the longest path of follower ``(e, f)`` needs (0 without a path of 2 knots)."""
    need = 0
    for p in range(2):
        m = fits.counts[e, f, p]
        if m >= 2:
            need = max(need, int(math.ceil(fits.chord[e, f, p, m - 1] / sample_spacing_m)) + 1, 2)
    return need


@world_kernel
def _update_kernel(select, inp, fits, paths, params, refit):
    """Path update of every follower ``select[e, f]``, parallel over (world, follower) pairs:
    knots, smoothing fits (degree ``min(3, m - 1)`` for ``m >= 3`` knots, ``s = m std^2``) and, when
    the paths have room, samples (``refit``); or only the samples of fits made before (followers
    whose paths waited for more capacity)."""
    behind_m, spacing_m, smoothing_var_m2, sample_spacing_m, max_curvature = params
    counts, knots, chord, ones = fits.counts, fits.knots, fits.chord, fits.ones
    spl_t, spl_c, spl_n, ier, need, pending = fits.spl_t, fits.spl_c, fits.spl_n, fits.ier, fits.need, paths.pending
    capacity = paths.target.shape[3]
    n_f = select.shape[1]
    for i in prange(select.shape[0] * n_f):
        e = i // n_f
        f = i - e * n_f
        if not select[e, f]:
            continue
        if refit:
            _pair_knots(e, f, inp, fits, behind_m, spacing_m)
            for p in range(2):
                ier[e, f, p] = 0
                m = counts[e, f, p]
                if m >= 3:
                    k = min(3, m - 1)
                    spl_n[e, f, p], _, ier[e, f, p] = parcur(knots[e, f, p, :m], chord[e, f, p, :m], ones[:m],
                                                             m * smoothing_var_m2, k, max(m + 2 * k, 2 * k + 3),
                                                             spl_t[e, f, p], spl_c[e, f, p])
            need[e, f] = _pair_need(e, f, fits, sample_spacing_m)
            pending[e, f] = need[e, f] > capacity
            if pending[e, f]:
                continue
        _pair_samples(e, f, fits, paths, sample_spacing_m, max_curvature)


class PathBatch:
    """Target and leader paths of ``n_worlds x n_followers`` followers, as arrays.

    ``target[e, f]`` / ``leader[e, f]`` hold ``n_target[e, f]`` / ``n_leader[e, f]`` samples of
    ``x, y, s, heading, curvature`` (axis 2 of the ``(E, F, 5, capacity)`` arrays); ``same[e, f]``
    is True when the offset is 0 and the leader path is the target path. ``has_path[e, f]`` is
    False until the first update. Capacities grow when a longer path is needed.

    :meth:`update` rebuilds the paths of many followers at once in one compiled call.
    """

    def __init__(self, n_worlds: int, n_followers: int, path: PathConfig, observation: ObservationConfig,
                 capacity: int = 256) -> None:
        self.cfg = path
        self.n_worlds, self.n_followers = n_worlds, n_followers
        e, f = n_worlds, n_followers
        self.lookahead_s = observation.lookahead_spacing_m * np.arange(1, observation.lookahead_points + 1)
        self.target = np.zeros((e, f, 5, capacity))
        self.leader = np.zeros((e, f, 5, capacity))
        self.n_target = np.zeros((e, f), dtype=np.int64)
        self.n_leader = np.zeros((e, f), dtype=np.int64)
        self.same = np.ones((e, f), dtype=bool)
        self.has_path = np.zeros((e, f), dtype=bool)
        self.hint = np.zeros((e, f), dtype=np.int64)
        self._counts = np.zeros((e, f, 2), dtype=np.int64)
        self._ier = np.zeros((e, f, 2), dtype=np.int64)
        self._need = np.zeros((e, f), dtype=np.int64)
        self._pending = np.zeros((e, f), dtype=bool)
        self._params = (path.behind_m, path.knot_spacing_m, path.smoothing_std_m ** 2, path.sample_spacing_m,
                        path.max_curvature_per_m)
        self._alloc_knots(32)

    def _alloc_knots(self, k: int) -> None:
        e, f = self.n_worlds, self.n_followers
        self._knots = np.zeros((e, f, 2, k, 2))
        self._chord = np.zeros((e, f, 2, k))
        self._spl_t = np.zeros((e, f, 2, k + 8))
        self._spl_c = np.zeros((e, f, 2, k + 8, 2))
        self._spl_n = np.zeros((e, f, 2), dtype=np.int64)
        self._ones = np.ones(k)

    def reset(self, e: int) -> None:
        self.has_path[e] = False
        self.hint[e] = 0
        self.same[e] = True

    def _grow(self, needed: int) -> None:
        cap = self.target.shape[3]
        while cap < needed:
            cap *= 2
        for name in ("target", "leader"):
            old = getattr(self, name)
            new = np.zeros(old.shape[:3] + (cap,))
            new[..., : old.shape[3]] = old
            setattr(self, name, new)

    def _fits(self) -> _Fits:
        return _Fits(self._knots, self._chord, self._counts, self._spl_t, self._spl_c, self._spl_n, self._ier,
                     self._need, self.hint, self._ones)

    def _paths(self) -> _Paths:
        return _Paths(self.leader, self.target, self.n_leader, self.n_target, self.same, self.has_path, self._pending)

    def update(self, parallel: bool, process: np.ndarray, track: np.ndarray, track_s: np.ndarray, track_n: np.ndarray,
               own_xy: np.ndarray, d1_m: np.ndarray) -> None:
        """Rebuild both splines of every follower ``process[e, f]`` from its leader track
        ``track[e, f, :, :track_n[e, f]]`` (rows x, y, heading) with arc lengths ``track_s``, for
        the own position ``own_xy[e, f]`` and offset ``d1_m[e, f]``. A follower whose knots are
        fewer than two distinct points keeps its paths. ``parallel``: run the kernel parallel over
        (world, follower) pairs. Raises ``ValueError`` if a fit's input is invalid (its knot
        parameters not increasing); the other followers' paths are updated."""
        c = self.cfg
        sel = np.flatnonzero(process.reshape(-1))
        if sel.size == 0:
            return
        # room for every knot: at most one per knot spacing of the track behind the newest pose
        n_flat = track_n.reshape(-1)[sel]
        s_last = track_s.reshape(-1, track_s.shape[2])[sel, n_flat - 1]
        bound = int(min(np.max(n_flat) + 2, math.ceil((np.max(s_last) + c.behind_m) / c.knot_spacing_m) + 3))
        if bound > self._knots.shape[3]:
            self._alloc_knots(2 * bound)
        self._ier.fill(0)
        inputs, fits = _Inputs(track, track_s, track_n, own_xy, d1_m), self._fits()
        _update_kernel(parallel, process, inputs, fits, self._paths(), self._params, True)
        if self._pending.any():  # a path longer than the sample arrays: grow them, sample those paths
            self._grow(int(self._need[self._pending].max()))
            _update_kernel(parallel, self._pending, inputs, fits, self._paths(), self._params, False)
            self._pending.fill(False)
        if self._ier.max() > 3:
            e, f, p = (int(i) for i in np.argwhere(self._ier > 3)[0])
            raise ValueError(f"PathBatch.update: invalid spline input for world {e} follower {f}"
                             f" ({'target' if p else 'leader'} path, {int(self._counts[e, f, p])} knots)")

    def errors(self, e: int, f: int, own_pose, leader_advance_m: float = 0.0) -> PathErrors:
        if not self.has_path[e, f]:
            raise RuntimeError("errors called before the first path update")
        t, lp = self.target[e, f], self.leader[e, f]
        look = np.empty((self.lookahead_s.shape[0], 2))
        lat, dth, kappa, gap, _ = path_errors(
            t, int(self.n_target[e, f]), lp, int(self.n_leader[e, f]), bool(self.same[e, f]), float(own_pose[0]),
            float(own_pose[1]), float(own_pose[2]), float(leader_advance_m), self.lookahead_s, look)
        return PathErrors(float(lat), float(dth), float(kappa), float(gap), look)

    def path_samples(self, e: int, f: int, which: str = "target") -> PathSamples | None:
        """Follower ``(e, f)``'s target (or leader) path as :class:`PathSamples` (a copy), or None."""
        if not self.has_path[e, f]:
            return None
        arr, n = (self.target, self.n_target) if which == "target" else (self.leader, self.n_leader)
        row = arr[e, f, :, : n[e, f]]
        return PathSamples(row[0].copy(), row[1].copy(), row[3].copy(), row[4].copy())


class FollowerNavigator:
    """Target path and errors of one follower (a batch of one; see :class:`PathBatch`)."""

    def __init__(self, path: PathConfig, observation: ObservationConfig, batch: PathBatch | None = None,
                 index: tuple[int, int] = (0, 0)) -> None:
        self.batch = batch if batch is not None else PathBatch(1, 1, path, observation)
        self.index = index
        self.cfg = path

    def reset(self) -> None:
        e, f = self.index
        self.batch.has_path[e, f] = False
        self.batch.hint[e, f] = 0

    @property
    def target_path(self) -> PathSamples | None:
        return self.batch.path_samples(*self.index, "target")

    @property
    def leader_path(self) -> PathSamples | None:
        return self.batch.path_samples(*self.index, "leader")

    def update_path(self, track_poses: np.ndarray, track_s: np.ndarray, own_pose: np.ndarray, d1_m: float) -> bool:
        """Rebuild both splines from the leader track ``(n, 3)`` (call when the track or ``d1``
        changed). Returns False (paths kept) if the knots are fewer than two distinct points."""
        b = self.batch
        if b.n_worlds != 1 or b.n_followers != 1:
            raise RuntimeError("update_path works on a navigator of its own; a batch updates its paths together")
        poses = np.asarray(track_poses, dtype=np.float64)
        n = poses.shape[0]
        track = np.ascontiguousarray(poses.T)[None, None]
        s = np.ascontiguousarray(track_s, dtype=np.float64)[None, None]
        b.update(False, np.ones((1, 1), dtype=bool), track, s, np.array([[n]]), np.array([[[own_pose[0], own_pose[1]]]],
                 dtype=np.float64), np.array([[float(d1_m)]]))
        m = b._counts[0, 0]
        return bool(m[0] >= 2 and (m[1] == 0 and d1_m == 0.0 or m[1] >= 2))

    def errors(self, own_pose: np.ndarray, leader_advance_m: float = 0.0) -> PathErrors:
        """Errors of ``own_pose``; ``leader_advance_m`` is how far the leader is believed to have
        moved since its last pose on the track (speed x time since the broadcast)."""
        if not self.batch.has_path[self.index]:
            raise RuntimeError("FollowerNavigator.errors called before update_path")
        return self.batch.errors(*self.index, own_pose, leader_advance_m)
