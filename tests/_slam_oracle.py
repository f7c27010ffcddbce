"""Test oracle of the SLAM estimators: the update written the plain way, step by step.

The estimators of :mod:`platoon_env.slam` run an update as one compiled call
(:mod:`platoon_env.slam.fused`). This module computes the same update from many small functions:
candidates drawn in numpy (:func:`sample_candidates`), scored over a summed-area table of b_E
(:func:`score_in_region`), read off with a sort (:func:`top_k_centroid`), refined by an ICP that
tests every cell around a return (:func:`icp_to_centroids`), merged through a dense measurement map
(:meth:`EnvironmentalMap.merge <platoon_env.slam.envmap.EnvironmentalMap.merge>`). Its results are
the compiled update's bit for bit (the same floating-point operations in the same order; the
candidates' uniforms are ``rng.random(3)`` and the quantile ``scipy.special.ndtri``), which
``tests/test_slam_fused.py`` checks over many configurations; ``tests/test_slam_golden.py`` checks
both against recorded traces.

Neither the guard nor the seeding of the EM by a follower's own first scan is implemented here:
compare with ``guard.enabled=False, seed_own_scan=False``. Beyond the package it can draw the
candidates i.i.d. from numpy's normal generator (``sampling="gaussian"``), which the recorded
traces include.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np
from numba import njit
from scipy.special import ndtri

from platoon_env.slam._se2 import compose3, relative3, wrap
from platoon_env.slam.alignment import GridFrame
from platoon_env.slam.config import SearchConfig, SlamConfig
from platoon_env.slam.envmap import EnvironmentalMap
from platoon_env.slam.estimators import FollowerUpdate, SlamStep
from platoon_env.slam.fused.refine import rigid_step
from platoon_env.slam.fused.search import _cell_points as cell_points
from platoon_env.slam.kernels import candidates_region, known_points_mask, lambda_from_sums, window_origin
from platoon_env.slam.matching import MatchResult, halton_points
from platoon_env.slam.measurement import build_measurement_map, effective_p_add
from platoon_env.slam.scan import ScanGeometry, scan_hits, scan_points

SAMPLINGS = ("halton", "gaussian")


# ---------------------------------------------------------------------------- scoring (eqs. 2-5)
@njit(cache=True)
def occupied_region(logodds, em_row0, em_col0, l_occ, rmin, cmin, hr, wr):
    """b_E (``logodds > l_occ``; 0 outside the EM) over the global cells ``[rmin, rmin + hr) x
    [cmin, cmin + wr)`` and its ``(hr + 1, wr + 1)`` summed-area table. Returns ``(cells, sat)``:
    ``cells`` flattened int32 with b_E in bit 0, the other bits the tags of :func:`score_in_region`."""
    h_em, w_em = logodds.shape
    cells = np.zeros(hr * wr, dtype=np.int32)
    sat = np.zeros((hr + 1, wr + 1), dtype=np.int32)
    i_lo = max(0, em_row0 - rmin)
    i_hi = min(hr, em_row0 + h_em - rmin)
    j_lo = max(0, em_col0 - cmin)
    j_hi = min(wr, em_col0 + w_em - cmin)
    ej = cmin - em_col0
    for i in range(hr):
        acc = 0
        if i_lo <= i < i_hi:
            ei = rmin + i - em_row0
            row = i * wr
            for j in range(j_lo, j_hi):
                if logodds[ei, ej + j] > l_occ:
                    cells[row + j] = 1
                    acc += 1
                sat[i + 1, j + 1] = sat[i, j + 1] + acc
            for j in range(j_hi, wr):
                sat[i + 1, j + 1] = sat[i, j + 1] + acc
        else:
            for j in range(wr):
                sat[i + 1, j + 1] = sat[i, j + 1]
    return cells, sat


@njit(cache=True)
def _distinct_cells(cells, qbuf, tag):
    """``(S_M, S_ME)``: distinct region cells among ``qbuf`` (-1: outside the window), tagged with
    ``tag`` in bits 1.., and how many of them are occupied (bit 0)."""
    s_m = 0
    s_me = 0
    for p in range(qbuf.shape[0]):
        q = qbuf[p]
        if q >= 0:
            cq = cells[q]
            if (cq & -2) != tag:
                b = cq & 1
                cells[q] = tag | b
                s_m += 1
                s_me += b
    return s_m, s_me


@njit(cache=True)
def score_in_region(cells, sat, region, points, candidates, res, size, tag0):
    """λ of eq. (2) for every candidate whose window lies inside ``region = (rmin, cmin, hr, wr)``
    of :func:`occupied_region`, ``-inf`` (sums -1) for the others. Returns ``(lam, s_m, s_e, s_me)``.
    Visited cells are tagged ``tag0 + k + 1``: pass a ``tag0`` above every tag used before."""
    rmin, cmin, hr, wr = region
    n_cand = candidates.shape[0]
    half = size // 2
    lam = np.full(n_cand, -np.inf, dtype=np.float64)
    sums = np.full((3, n_cand), -1, dtype=np.int64)
    pts = cell_points(points, np.ones(points.shape[0], dtype=np.bool_), res, size)  # those that can fall in a window
    px, py = pts.px, pts.py
    qbuf = np.empty(px.shape[0], dtype=np.int64)
    fsize = float(size)
    for k in range(n_cand):
        wr0, wc0 = window_origin(candidates[k, 0], candidates[k, 1], res, half)
        oi = wr0 - rmin
        oj = wc0 - cmin
        if oi < 0 or oj < 0 or oi + size > hr or oj + size > wr:
            continue
        c = math.cos(candidates[k, 2])
        s = math.sin(candidates[k, 2])
        xs = candidates[k, 0] / res - wc0
        ys = candidates[k, 1] / res - wr0
        base = oi * wr + oj
        for p in range(px.shape[0]):
            u = math.floor(xs + c * px[p] - s * py[p])
            v = math.floor(ys + s * px[p] + c * py[p])
            inside = (u >= 0.0) & (u < fsize) & (v >= 0.0) & (v < fsize)
            qbuf[p] = base + int(v) * wr + int(u) if inside else -1
        s_m, s_me = _distinct_cells(cells, qbuf, (tag0 + k + 1) << 1)
        s_e = sat[oi + size, oj + size] - sat[oi, oj + size] - sat[oi + size, oj] + sat[oi, oj]
        sums[0, k] = s_m
        sums[1, k] = s_e
        sums[2, k] = s_me
        lam[k] = lambda_from_sums(float(s_m), float(s_e), float(s_me), size * size)
    return lam, sums[0], sums[1], sums[2]


@dataclass(frozen=True, eq=False)
class CandidateScores:
    """Per-candidate λ and the sums it came from (all ``(K,)``)."""

    lam: np.ndarray
    s_m: np.ndarray
    s_e: np.ndarray
    s_me: np.ndarray


def score_candidates(em: EnvironmentalMap, hits_xy_m, candidates, config: SlamConfig) -> CandidateScores:
    """λ (eq. 2) of the returns ``hits_xy_m`` (robot frame) at each candidate pose ``(K, 3)``."""
    cand = np.ascontiguousarray(candidates, dtype=np.float64).reshape(-1, 3)
    pts = np.ascontiguousarray(hits_xy_m, dtype=np.float64).reshape(-1, 2)
    logodds = em.logodds if not em.is_empty else np.zeros((1, 1), dtype=np.float32)
    res, size = config.cell_size_m, config.window_cells
    region = candidates_region(cand, res, size, 0)
    cells, sat = occupied_region(logodds, em.row0, em.col0, np.float32(config.maps.logodds_occupied), *region)
    return CandidateScores(*score_in_region(cells, sat, region, pts, cand, res, size, 0))


# ---------------------------------------------------------------------------- candidates and read-out
def candidate_spread(increment, search: SearchConfig) -> tuple[float, float]:
    """``(sigma_xy_m, sigma_theta_rad)`` of the candidates for an odometry increment (dx, dy, dθ)."""
    d = math.hypot(float(increment[0]), float(increment[1]))
    a = abs(float(increment[2]))
    s_xy = search.spread_xy_base_m + search.spread_xy_per_m * d + search.spread_xy_per_rad * a
    s_th = search.spread_theta_base_rad + search.spread_theta_per_rad * a + search.spread_theta_per_m * d
    return s_xy, s_th


def sample_candidates(center, sigma_xy_m: float, sigma_theta_rad: float, n: int, rng: np.random.Generator,
                      method: str = "gaussian") -> np.ndarray:
    """``(n, 3)`` poses: row 0 ``center``, the others draws of ``center + N(0, diag(σxy², σxy², σθ²))``:
    Halton points shifted by ``rng.random(3)`` modulo 1 through ``ndtri`` (``"halton"``), or i.i.d.
    ``rng.standard_normal`` (``"gaussian"``). Headings are not wrapped."""
    out = np.empty((n, 3), dtype=np.float64)
    out[0] = center
    if n == 1:
        return out
    if method == "halton":
        u = halton_points(n - 1) + rng.random(3)
        u -= np.floor(u)
        np.clip(u, 1e-12, 1.0 - 1e-12, out=u)
        out[1:] = np.asarray(center, dtype=np.float64) + ndtri(u) * np.array([sigma_xy_m, sigma_xy_m, sigma_theta_rad])
        return out
    if method != "gaussian":
        raise ValueError(f"unknown sampling method {method!r}")
    z = rng.standard_normal((n - 1, 3))
    z *= np.array([sigma_xy_m, sigma_xy_m, sigma_theta_rad])
    z += np.asarray(center, dtype=np.float64)
    out[1:] = z
    return out


@njit(cache=True)
def top_k_centroid(candidates, lam, k):
    """λ-weighted mean pose of the ``k`` best candidates, weights ``λ_i - λ_(k+1)`` (the lowest
    finite score if fewer than ``k + 1`` were scored), offsets from the first maximum, headings
    wrapped. Returns ``(pose, ok)``; ``ok`` False (pose = the best candidate) when all weights are 0."""
    n = lam.shape[0]
    order = np.argsort(-lam, kind="mergesort")
    best = order[0]
    out = candidates[best].copy()
    if not np.isfinite(lam[best]):
        return out, False
    m = 0
    for i in range(n):
        if np.isfinite(lam[i]):
            m += 1
    kk = min(k, m)
    if kk < 2:
        return out, False
    floor = lam[order[kk]] if kk < m else lam[order[m - 1]]
    sw = 0.0
    sx = 0.0
    sy = 0.0
    st = 0.0
    bth = candidates[best, 2]
    for i in range(kk):
        j = order[i]
        w = lam[j] - floor
        if w <= 0.0:
            break
        sw += w
        sx += w * (candidates[j, 0] - out[0])
        sy += w * (candidates[j, 1] - out[1])
        dth = candidates[j, 2] - bth
        dth -= 2.0 * math.pi * math.floor((dth + math.pi) / (2.0 * math.pi))
        st += w * dth
    if not sw > 0.0:
        return out, False
    out[0] += sx / sw
    out[1] += sy / sw
    out[2] = bth + st / sw
    return out, True


# ---------------------------------------------------------------------------- one match (§3.3)
def _matched_points(em, hits_xy_m, pred, config: SlamConfig, search: SearchConfig):
    """The returns the match scores (range and known-cell selection), or None with their count when
    too few are left."""
    if search.match_range_m > 0.0:
        r2 = search.match_range_m * search.match_range_m
        hits_xy_m = hits_xy_m[hits_xy_m[:, 0] ** 2 + hits_xy_m[:, 1] ** 2 <= r2]
    n_pts = int(hits_xy_m.shape[0])
    if n_pts < max(1, search.min_valid_points) or em.is_empty:
        return None, n_pts
    if search.match_known_only:
        keep = known_points_mask(em.logodds, em.row0, em.col0, hits_xy_m, pred[0], pred[1], pred[2],
                                 config.cell_size_m, np.float32(-search.known_free_logodds),
                                 np.float32(config.maps.logodds_occupied))
        hits_xy_m = hits_xy_m[keep]
        if hits_xy_m.shape[0] < max(1, search.min_valid_points):
            return None, int(hits_xy_m.shape[0])
    return np.ascontiguousarray(hits_xy_m, dtype=np.float64), n_pts


def match_scan(em, hits_xy_m, prediction, increment, config: SlamConfig, rng, search: SearchConfig | None = None,
               sampling: str = "halton") -> MatchResult:
    """Pose maximising λ among random candidates around ``prediction`` (§3.3), with the search
    ``search`` (default ``config.search``): rounds of candidates around the best so far, each read
    off by ``search.readout``; not accepted (the prediction kept) with too few returns or no
    positive λ."""
    search = config.search if search is None else search
    pred = np.asarray(prediction, dtype=np.float64).copy()
    hits, n_pts = _matched_points(em, hits_xy_m, pred, config, search)
    if hits is None:
        return MatchResult(pred, pred, 0.0, 0.0, False, n_pts, 0)
    s_xy, s_th = candidate_spread(increment, search)
    res, size = config.cell_size_m, config.window_cells
    region = candidates_region(pred.reshape(1, 3), res, size, int(math.ceil(4.0 * s_xy / res)) + 1)
    cells, sat = occupied_region(em.logodds, em.row0, em.col0, np.float32(config.maps.logodds_occupied), *region)
    best, best_lam, lam_pred, scored, scale = pred.copy(), -np.inf, 0.0, 0, 1.0
    top_mean = search.readout == "top_mean" and search.readout_k > 1
    for r in range(search.rounds):
        cand = sample_candidates(best, s_xy * scale, s_th * scale, search.n_candidates, rng, sampling)
        lam = score_in_region(cells, sat, region, hits, cand, res, size, scored)[0]
        scored += cand.shape[0]
        if r == 0:
            lam_pred = best_lam = float(lam[0])
        k = int(np.argmax(lam))  # first maximum: candidate 0 (the current best) wins ties
        if lam[k] > best_lam:
            best_lam = float(lam[k])
            best = cand[k].copy()
        if top_mean:
            pose, ok = top_k_centroid(cand, lam, search.readout_k)
            if ok:
                best = pose
        best[2] = wrap(best[2])
        scale *= search.round_shrink
    if not best_lam > 0.0:
        return MatchResult(pred, pred, float(best_lam), lam_pred, False, n_pts, scored)
    return MatchResult(best, pred, best_lam, lam_pred, True, n_pts, scored)


# ---------------------------------------------------------------------------- ICP refinement
@njit(cache=True)
def accumulate_hit_sums(sums, em_row0, em_col0, points, x, y, theta, res):
    """Add the returns ``points`` (robot frame) seen from pose (x, y, theta) to the per-cell sums
    ``sums[i, j] = (Σx, Σy, n)`` (grid frame; array cell ``(i, j)`` is global cell ``(em_row0 + i,
    em_col0 + j)``), in place; returns outside the array are skipped."""
    h, w = sums.shape[0], sums.shape[1]
    c = math.cos(theta)
    s = math.sin(theta)
    for p in range(points.shape[0]):
        wx = x + c * points[p, 0] - s * points[p, 1]
        wy = y + s * points[p, 0] + c * points[p, 1]
        j = int(math.floor(wx / res)) - em_col0
        i = int(math.floor(wy / res)) - em_row0
        if 0 <= i < h and 0 <= j < w:
            sums[i, j, 0] += wx
            sums[i, j, 1] += wy
            sums[i, j, 2] += 1.0


def add_hits(em: EnvironmentalMap, hits_xy_m, pose) -> None:
    """Add the returns seen from ``pose`` (grid frame) to the EM's hit sums, growing it to cover them
    (no-op without hit sums or returns)."""
    if em.hit_sums is None:
        return
    pts = np.ascontiguousarray(hits_xy_m, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] == 0:
        return
    x, y, th = (float(v) for v in pose)
    c, s = np.cos(th), np.sin(th)
    wx = x + c * pts[:, 0] - s * pts[:, 1]
    wy = y + s * pts[:, 0] + c * pts[:, 1]
    res = em.config.cell_size_m
    c0, c1 = int(np.floor(wx.min() / res)), int(np.floor(wx.max() / res))
    r0, r1 = int(np.floor(wy.min() / res)), int(np.floor(wy.max() / res))
    em.ensure(r0, c0, r1 - r0 + 1, c1 - c0 + 1)
    em._version += 1
    accumulate_hit_sums(em.hit_sums, em.row0, em.col0, pts, x, y, th, res)


@njit(cache=True)
def _nearest_centroid(logodds, sums, origin, l_occ, wx, wy, res, search, best):
    """``(found, qx, qy)``: the hit centroid of an occupied cell nearest to ``(wx, wy)`` within the
    ``(2 search + 1)²`` cells around it and closer than ``sqrt(best)``."""
    h, w = logodds.shape
    j0 = int(math.floor(wx / res)) - origin[1]
    i0 = int(math.floor(wy / res)) - origin[0]
    qx = 0.0
    qy = 0.0
    found = False
    for i in range(max(0, i0 - search), min(h, i0 + search + 1)):
        for j in range(max(0, j0 - search), min(w, j0 + search + 1)):
            cnt = sums[i, j, 2]
            if cnt > 0.0 and logodds[i, j] > l_occ:
                cx = sums[i, j, 0] / cnt
                cy = sums[i, j, 1] / cnt
                d2 = (cx - wx) * (cx - wx) + (cy - wy) * (cy - wy)
                if d2 < best:
                    best = d2
                    qx = cx
                    qy = cy
                    found = True
    return found, qx, qy


@njit(cache=True)
def icp_to_centroids(logodds, sums, origin, l_occ, points, start, res, settings):
    """Point-to-point ICP of ``points`` (robot frame) against the hit centroids of the occupied cells
    from pose ``start``; ``origin = (em_row0, em_col0)``, ``settings = (search_cells, max_pair_m,
    iterations, min_pairs)``. Returns ``(x, y, theta, ok, n_pairs)``; ``ok`` False (the start pose
    returned) when an iteration had fewer than ``min_pairs`` pairs."""
    search, max_pair_m, iterations, min_pairs = settings
    x0, y0, th0 = start[0], start[1], start[2]
    x, y, th = x0, y0, th0
    max2 = max_pair_m * max_pair_m
    n_pairs = 0
    for _ in range(iterations):
        c = math.cos(th)
        s = math.sin(th)
        n = 0
        acc = np.zeros(8)  # Σ px, py, qx, qy, px qx, px qy, py qx, py qy
        for p in range(points.shape[0]):
            wx = x + c * points[p, 0] - s * points[p, 1]
            wy = y + s * points[p, 0] + c * points[p, 1]
            found, qx, qy = _nearest_centroid(logodds, sums, origin, l_occ, wx, wy, res, search, max2)
            if found:
                n += 1
                acc[0] += wx
                acc[1] += wy
                acc[2] += qx
                acc[3] += qy
                acc[4] += wx * qx
                acc[5] += wx * qy
                acc[6] += wy * qx
                acc[7] += wy * qy
        n_pairs = n
        if n < min_pairs or n == 0:
            return x0, y0, th0, False, n
        x, y, th, ang, step = rigid_step(n, acc[0], acc[1], acc[2], acc[3], acc[4], acc[5], acc[6], acc[7], x, y, th)
        if abs(ang) < 1e-6 and step < 1e-5:
            break
    return x, y, th, True, n_pairs


def refine_pose(em: EnvironmentalMap, hits_xy_m, pose, config: SlamConfig) -> tuple[np.ndarray, bool]:
    """``(pose, refined)``: ``pose`` (grid frame) refined by :func:`icp_to_centroids`, or unchanged
    with ``refined=False`` (refinement off, no hit sums, too few pairs, moved beyond the limits)."""
    start = np.asarray(pose, dtype=np.float64)
    ref = config.refine
    if ref.iterations <= 0 or em.hit_sums is None or em.is_empty:
        return start.copy(), False
    pts = np.ascontiguousarray(hits_xy_m, dtype=np.float64).reshape(-1, 2)
    x, y, th, ok, _ = icp_to_centroids(em.logodds, em.hit_sums, (em.row0, em.col0),
                                       np.float32(config.maps.logodds_occupied), pts, start, config.cell_size_m,
                                       (ref.search_cells, ref.max_pair_m, ref.iterations, ref.min_pairs))
    if not ok:
        return start.copy(), False
    if math.hypot(x - start[0], y - start[1]) > ref.max_shift_cells * config.cell_size_m \
            or abs(wrap(th - start[2])) > ref.max_rotation_rad:
        return start.copy(), False
    return np.array([x, y, wrap(th)]), True


# ---------------------------------------------------------------------------- one robot's tracker
def as_pose(value, what: str) -> np.ndarray:
    p = np.array(value, dtype=np.float64)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{what} must be a finite (x, y, theta) pose, got {value!r}")
    return p


class PoseTracker:
    """One robot's estimate and last odometry: predicts ``estimate ⊕ relative(prev_odom, odom)``,
    matches (:func:`match_scan`), searches again wider after a poor match (``config.recovery``) and
    refines an accepted match (``config.refine``)."""

    def __init__(self, pose0, odom0, sampling: str = "halton") -> None:
        self.pose = as_pose(pose0, "initial pose")
        self.odom = as_pose(odom0, "odometry pose")
        self.sampling = sampling
        self._recent_lambda: deque[float] = deque()

    def step(self, odom_pose, hits_xy_m, em, config: SlamConfig, rng) -> MatchResult:
        odom = as_pose(odom_pose, "odometry pose")
        increment = relative3(self.odom, odom)
        prediction = compose3(self.pose, increment)
        result = match_scan(em, hits_xy_m, prediction, increment, config, rng, sampling=self.sampling)
        if config.recovery.enabled:
            result = self._recover(result, em, hits_xy_m, prediction, increment, config, rng)
        if result.accepted and config.refine.iterations > 0:
            pose, refined = refine_pose(em, hits_xy_m, result.pose, config)
            if refined:
                result = replace(result, pose=pose, refined=True)
        self.pose = result.pose
        self.odom = odom
        return result

    def _recover(self, result, em, hits_xy_m, prediction, increment, config: SlamConfig, rng) -> MatchResult:
        recent, rec = self._recent_lambda, config.recovery
        if len(recent) >= rec.min_history and result.lam < rec.lambda_ratio * float(np.median(recent)):
            wide = match_scan(em, hits_xy_m, prediction, increment, config, rng, config.recovery_search,
                              self.sampling)
            if wide.lam > result.lam:
                result = replace(wide, n_scored=wide.n_scored + result.n_scored, recovered=True)
        if result.accepted:
            recent.append(result.lam)
            while len(recent) > rec.history:
                recent.popleft()
        return result


# ---------------------------------------------------------------------------- the two estimators
def _initial_frame(pose_world, hits_xy_m, config: SlamConfig) -> GridFrame:
    if not config.align_grid:
        return GridFrame(0.0, config.grid_offset_m)
    return GridFrame.from_scan(pose_world, hits_xy_m, 1.5 * config.cell_size_m, config.grid_offset_m)


def _to_world(match: MatchResult | None, frame: GridFrame) -> MatchResult | None:
    if match is None or (frame.yaw_rad == 0.0 and frame.offset_m == 0.0):
        return match
    return replace(match, pose=frame.to_world(match.pose), prediction=frame.to_world(match.prediction))


def _merge(em: EnvironmentalMap, pts, pose, config: SlamConfig, p_add: float) -> None:
    em.merge(build_measurement_map(pts, pose, config, p_add))
    add_hits(em, pts.hits_xy_m, pose)


class ScanMatcherOracle:
    """:class:`~platoon_env.slam.estimators.ScanMatcherSLAM` of the candidates front end."""

    def __init__(self, config: SlamConfig, geometry: ScanGeometry, *, rng: np.random.Generator,
                 sampling: str = "halton") -> None:
        self.config, self.geometry, self._rng, self.sampling = config, geometry, rng, sampling
        self._p_add = effective_p_add(config, geometry)
        self.reset(np.zeros(3))

    def reset(self, initial_pose=(0.0, 0.0, 0.0), rng: np.random.Generator | None = None) -> None:
        self._initial = as_pose(initial_pose, "initial_pose")
        self._rng = self._rng if rng is None else rng
        self.env_map = EnvironmentalMap(self.config, offset_m=self.config.grid_offset_m)
        self.grid_frame = GridFrame(0.0, self.config.grid_offset_m)
        self._tracker: PoseTracker | None = None

    @property
    def pose(self) -> np.ndarray:
        return self._initial.copy() if self._tracker is None else self.grid_frame.to_world(self._tracker.pose)

    def update(self, ranges_m, odom_pose) -> SlamStep:
        pts = scan_points(ranges_m, self.geometry, self.config)
        match = None
        if self._tracker is None:
            self.grid_frame = _initial_frame(self._initial, pts.hits_xy_m, self.config)
            self._tracker = PoseTracker(self.grid_frame.to_grid(self._initial), odom_pose, self.sampling)
        else:
            match = self._tracker.step(odom_pose, pts.hits_xy_m, self.env_map, self.config, self._rng)
        _merge(self.env_map, pts, self._tracker.pose, self.config, self._p_add)
        return SlamStep(self.pose, _to_world(match, self.grid_frame))


class FollowerOracle:
    """:class:`~platoon_env.slam.estimators.FollowerSLAM`: steps 2-5 of §3.1 per update."""

    def __init__(self, config: SlamConfig, leader_geometry: ScanGeometry, *, rng: np.random.Generator,
                 own_geometry: ScanGeometry | None = None, sampling: str = "halton") -> None:
        self.config, self._rng, self.sampling = config, rng, sampling
        self.leader_geometry = leader_geometry
        self.own_geometry = leader_geometry if own_geometry is None else own_geometry
        self._leader_p_add = effective_p_add(config, leader_geometry)
        self.reset(np.zeros(3), np.zeros(3))

    def reset(self, own_pose0, leader_pose0, rng: np.random.Generator | None = None) -> None:
        self._own0 = as_pose(own_pose0, "own_pose0")
        self._leader0 = as_pose(leader_pose0, "leader_pose0")
        self._rng = self._rng if rng is None else rng
        self.env_map = EnvironmentalMap(self.config, offset_m=self.config.grid_offset_m)
        self.grid_frame = GridFrame(0.0, self.config.grid_offset_m)
        self._leader: PoseTracker | None = None
        self._own: PoseTracker | None = None
        self._track: list[np.ndarray] = []
        self.last_update: FollowerUpdate | None = None

    @property
    def leader_pose(self) -> np.ndarray:
        t = self._leader
        return self._leader0.copy() if t is None else self.grid_frame.to_world(t.pose)

    @property
    def own_pose(self) -> np.ndarray:
        return self._own0.copy() if self._own is None else self.grid_frame.to_world(self._own.pose)

    @property
    def leader_track(self) -> np.ndarray:
        return np.array(self._track, dtype=np.float64).reshape(-1, 3)

    def update(self, leader_ranges, leader_odom_pose, own_ranges, own_odom_pose) -> FollowerUpdate:
        cfg = self.config
        leader_match = own_match = None
        own_hits = scan_hits(own_ranges, self.own_geometry)
        if leader_ranges is not None:
            lmm_pts = scan_points(leader_ranges, self.leader_geometry, cfg)
            if self._leader is None:
                if self._own is None:  # the very first update: orient the EM grid
                    self.grid_frame = _initial_frame(self._leader0, lmm_pts.hits_xy_m, cfg)
                self._leader = PoseTracker(self.grid_frame.to_grid(self._leader0), leader_odom_pose, self.sampling)
            else:
                leader_match = self._leader.step(leader_odom_pose, lmm_pts.hits_xy_m, self.env_map, cfg, self._rng)
            _merge(self.env_map, lmm_pts, self._leader.pose, cfg, self._leader_p_add)
            self._track.append(self.leader_pose)
        if self._own is None:
            self._own = PoseTracker(self.grid_frame.to_grid(self._own0), own_odom_pose, self.sampling)
        else:
            own_match = self._own.step(own_odom_pose, own_hits, self.env_map, cfg, self._rng)
        self.last_update = FollowerUpdate(self.leader_pose, self.own_pose, _to_world(leader_match, self.grid_frame),
                                          _to_world(own_match, self.grid_frame))
        return self.last_update

    def update_own(self, own_ranges, own_odom_pose) -> np.ndarray:
        return self.update(None, None, own_ranges, own_odom_pose).own_pose
