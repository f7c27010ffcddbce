"""Correlation-based map matching (§3.3, eqs. 2-5) over random candidate poses (Fig. 4).

λ is exactly eq. (2) with b̄ of eq. (5) on the ``window_cells x window_cells`` measurement map of
each candidate. What the paper leaves open — how the candidates are drawn (``SlamConfig.sampling``)
and how the pose is read off their scores (``SlamConfig.readout``) — is documented in
:mod:`platoon_env.slam.config`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.special import ndtri
from scipy.stats import qmc

from platoon_env.slam._se2 import wrap
from platoon_env.slam.config import SlamConfig
from platoon_env.slam.envmap import EnvironmentalMap
from platoon_env.slam.kernels import (
    candidates_region,
    known_points_mask,
    lambda_from_sums,
    occupied_region,
    score_candidates_kernel,
    score_in_region,
    top_k_centroid,
)

__all__ = [
    "correlation",
    "correlation_from_sums",
    "CandidateScores",
    "score_candidates",
    "candidate_spread",
    "sample_candidates",
    "halton_points",
    "MatchResult",
    "match_scan",
]


def correlation(b_m: np.ndarray, b_e: np.ndarray) -> float:
    """Eq. (2) computed densely over two equal-shape binary maps (eqs. 3-5), the reference formula.

    ``b̄ = (Σb_M + Σb_E) / (2N)``, ``λ = Σ(b_M-b̄)(b_E-b̄) / sqrt(Σ(b_M-b̄)² Σ(b_E-b̄)²)``; 0 if a
    variance is zero.
    """
    bm = np.asarray(b_m, dtype=np.float64)
    be = np.asarray(b_e, dtype=np.float64)
    if bm.shape != be.shape:
        raise ValueError(f"b_m and b_e must have the same shape, got {bm.shape} and {be.shape}")
    b = (bm.sum() + be.sum()) / (2.0 * bm.size)
    dm, de = bm - b, be - b
    vm, ve = float((dm * dm).sum()), float((de * de).sum())
    if vm <= 1e-12 * bm.size or ve <= 1e-12 * bm.size:
        return 0.0
    return float((dm * de).sum() / np.sqrt(vm * ve))


def correlation_from_sums(s_m: float, s_e: float, s_me: float, n_cells: int) -> float:
    """Eq. (2) from ``S_M = Σb_M``, ``S_E = Σb_E``, ``S_ME = Σb_M·b_E`` over ``n_cells`` = N cells."""
    return float(lambda_from_sums(float(s_m), float(s_e), float(s_me), int(n_cells)))


@dataclass(frozen=True, eq=False)
class CandidateScores:
    """Per-candidate λ and the sums it came from (all ``(K,)``)."""

    lam: np.ndarray
    s_m: np.ndarray
    s_e: np.ndarray
    s_me: np.ndarray


def score_candidates(em: EnvironmentalMap, hits_xy_m: np.ndarray, candidates: np.ndarray,
                     config: SlamConfig) -> CandidateScores:
    """λ (eq. 2) of the scan returns ``hits_xy_m`` (robot frame) at each candidate pose ``(K, 3)``."""
    cand = np.ascontiguousarray(candidates, dtype=np.float64).reshape(-1, 3)
    pts = np.ascontiguousarray(hits_xy_m, dtype=np.float64).reshape(-1, 2)
    logodds = em.logodds if not em.is_empty else np.zeros((1, 1), dtype=np.float32)
    lam, s_m, s_e, s_me = score_candidates_kernel(logodds, em.row0, em.col0,
                                                  np.float32(config.logodds_occupied), pts, cand,
                                                  config.cell_size_m, config.window_cells)
    return CandidateScores(lam, s_m, s_e, s_me)


def candidate_spread(increment, config: SlamConfig) -> tuple[float, float]:
    """``(sigma_xy_m, sigma_theta_rad)`` of the candidates for an odometry increment (dx, dy, dθ);
    see :mod:`platoon_env.slam.config` for the formula."""
    d = math.hypot(float(increment[0]), float(increment[1]))
    a = abs(float(increment[2]))
    s_xy = config.spread_xy_base_m + config.spread_xy_per_m * d + config.spread_xy_per_rad * a
    s_th = config.spread_theta_base_rad + config.spread_theta_per_rad * a + config.spread_theta_per_m * d
    return s_xy, s_th


@lru_cache(maxsize=16)
def halton_points(n: int) -> np.ndarray:
    """The first ``n`` non-zero points ``(n, 3)`` of the 3-D Halton sequence (bases 2, 3, 5), in
    (0, 1)^3 (``scipy.stats.qmc.Halton``, unscrambled; read-only, cached)."""
    h = qmc.Halton(d=3, scramble=False).random(n + 1)[1:]
    h.setflags(write=False)
    return h


def sample_candidates(center, sigma_xy_m: float, sigma_theta_rad: float, n: int,
                      rng: np.random.Generator, method: str = "gaussian") -> np.ndarray:
    """``(n, 3)`` poses: row 0 is ``center`` itself, the others random draws of
    ``center + N(0, diag(σxy², σxy², σθ²))`` (isotropic in x/y, so the frame of the offsets does
    not matter).

    ``method="gaussian"``: i.i.d. draws. ``method="halton"``: randomised quasi-Monte Carlo — the
    first ``n - 1`` Halton points shifted by one uniform random vector modulo 1 (Cranley-Patterson
    rotation) and mapped through the Gaussian quantile function: each draw is still distributed as
    the Gaussian, but together they cover it evenly. Headings are *not* wrapped (only their sine and
    cosine are used); :func:`match_scan` wraps the pose it returns."""
    if method == "halton" and n > 1:
        u = halton_points(n - 1) + rng.random(3)
        u -= np.floor(u)
        np.clip(u, 1e-12, 1.0 - 1e-12, out=u)
        out = np.empty((n, 3), dtype=np.float64)
        out[0] = center
        out[1:] = np.asarray(center, dtype=np.float64) + ndtri(u) * np.array([sigma_xy_m, sigma_xy_m, sigma_theta_rad])
        return out
    out = np.empty((n, 3), dtype=np.float64)
    out[0] = center
    if n > 1:
        if method != "gaussian":
            raise ValueError(f"unknown sampling method {method!r}")
        z = rng.standard_normal((n - 1, 3))
        z *= np.array([sigma_xy_m, sigma_xy_m, sigma_theta_rad])
        z += np.asarray(center, dtype=np.float64)
        out[1:] = z
    return out


@dataclass(frozen=True, eq=False)
class MatchResult:
    """Outcome of one map matching.

    Attributes:
        pose: the estimate ``(3,)``: the pose read off the scored candidates (``config.readout``) if
            the match was accepted, else the prediction.
        prediction: the dead-reckoning prediction ``(3,)``.
        lam: best λ among the scored candidates (the λ of ``pose`` itself with ``readout="argmax"``;
            0 if not scored).
        lam_prediction: λ of the prediction (0 if not scored).
        accepted: the match was informative (enough returns in the window and best λ > 0), so the
            pose is the match result (it equals the prediction when no candidate beat it strictly).
        n_points: scan returns used.
        n_scored: candidate poses scored (all rounds).
        recovered: the pose comes from the wider recovery search (``SlamConfig.recovery_*``; set by
            :class:`~platoon_env.slam.tracker.PoseTracker`).
        refined: the pose was refined below the cell size (``SlamConfig.refine_*``, set by the
            tracker); ``lam`` is still the best candidate's.
        uncertainty_m: 1-sigma position uncertainty [m] of the pose after this match (the guard's,
            ``SlamConfig.guard``; NaN without it).
        quality: the guard's quality of the match (NaN without the guard): with the candidates
            front end, the z-score of the scan's support by the map at the match over the z-score the
            best of that many candidates reaches by chance (>= 1: taken; ``fused._guard_test``); with
            the correlative one, the mean likelihood-field value at the returns (0..1).
        rejected: the guard did not take the match (the pose is the prediction).
    """

    pose: np.ndarray
    prediction: np.ndarray
    lam: float
    lam_prediction: float
    accepted: bool
    n_points: int
    n_scored: int
    recovered: bool = False
    refined: bool = False
    uncertainty_m: float = math.nan
    quality: float = math.nan
    rejected: bool = False

    @classmethod
    def _of(cls, pose, prediction, lam, lam_prediction, accepted, n_points, n_scored, recovered,
            refined, uncertainty_m=math.nan, quality=math.nan, rejected=False) -> MatchResult:
        """The same as the constructor, without the frozen dataclass's per-field ``__setattr__``
        (the fused estimators build two per update)."""
        m = object.__new__(cls)
        m.__dict__.update(pose=pose, prediction=prediction, lam=lam, lam_prediction=lam_prediction,
                          accepted=accepted, n_points=n_points, n_scored=n_scored, recovered=recovered,
                          refined=refined, uncertainty_m=uncertainty_m, quality=quality, rejected=rejected)
        return m


def match_scan(em: EnvironmentalMap, hits_xy_m: np.ndarray, prediction, increment, config: SlamConfig,
               rng: np.random.Generator) -> MatchResult:
    """Pose maximising λ among random candidates around ``prediction`` (§3.3).

    Round 0 scores the prediction plus ``n_candidates - 1`` draws (``config.sampling``) with the
    spread of :func:`candidate_spread`; the pose is then read off the scores (``config.readout``:
    the best candidate, or the λ-weighted mean of the ``readout_k`` best — see
    :mod:`platoon_env.slam.config`). Each further round (``config.rounds``) redraws around that
    pose with the spread times ``round_shrink``. A flat (uninformative) λ keeps the prediction:
    the best candidate replaces it only if its λ is strictly larger, and the weighted mean has all
    weights zero. The match is not accepted — the prediction is returned — when there are fewer
    than ``min_valid_points`` returns or the best λ is not positive (empty EM, featureless window).
    ``MatchResult.lam`` is the best candidate's λ (the read-off pose itself is not scored).
    """
    pred = np.asarray(prediction, dtype=np.float64).copy()
    if config.match_range_m > 0.0:
        r2 = config.match_range_m * config.match_range_m
        hits_xy_m = hits_xy_m[hits_xy_m[:, 0] ** 2 + hits_xy_m[:, 1] ** 2 <= r2]
    n_pts = int(hits_xy_m.shape[0])
    if n_pts < max(1, config.min_valid_points) or em.is_empty:
        return MatchResult(pred, pred, 0.0, 0.0, False, n_pts, 0)
    if config.match_known_only:
        keep = known_points_mask(em.logodds, em.row0, em.col0, hits_xy_m, pred[0], pred[1], pred[2],
                                 config.cell_size_m, np.float32(-config.known_free_logodds),
                                 np.float32(config.logodds_occupied))
        hits_xy_m = hits_xy_m[keep]
        if hits_xy_m.shape[0] < max(1, config.min_valid_points):
            return MatchResult(pred, pred, 0.0, 0.0, False, int(hits_xy_m.shape[0]), 0)
    s_xy, s_th = candidate_spread(increment, config)
    hits_xy_m = np.ascontiguousarray(hits_xy_m, dtype=np.float64)
    # b_E and its summed-area table once for all rounds (the distinct-cell tags of score_in_region
    # continue across rounds): the prediction's window grown by 4 sigma (candidates whose window
    # falls outside, farther than ~4 sigma, are not scored)
    res, size = config.cell_size_m, config.window_cells
    margin = int(math.ceil(4.0 * s_xy / res)) + 1
    region = candidates_region(pred.reshape(1, 3), res, size, margin)
    cells, sat = occupied_region(em.logodds, em.row0, em.col0, np.float32(config.logodds_occupied), *region)
    best = pred.copy()
    best_lam = -np.inf
    lam_pred = 0.0
    scored = 0
    scale = 1.0
    top_mean = config.readout == "top_mean" and config.readout_k > 1
    for r in range(config.rounds):
        cand = sample_candidates(best, s_xy * scale, s_th * scale, config.n_candidates, rng, config.sampling)
        lam = score_in_region(cells, sat, *region, hits_xy_m, cand, res, size, scored)[0]
        scored += cand.shape[0]
        if r == 0:
            lam_pred = float(lam[0])
            best_lam = lam_pred
        k = int(np.argmax(lam))  # first maximum: candidate 0 (the current best) wins ties
        if lam[k] > best_lam:
            best_lam = float(lam[k])
            best = cand[k].copy()
        if top_mean:
            pose, ok = top_k_centroid(cand, lam, config.readout_k)
            if ok:
                best = pose
        best[2] = wrap(best[2])
        scale *= config.round_shrink
    if not best_lam > 0.0:
        return MatchResult(pred, pred, float(best_lam), lam_pred, False, n_pts, scored)
    return MatchResult(best, pred, best_lam, lam_pred, True, n_pts, scored)
