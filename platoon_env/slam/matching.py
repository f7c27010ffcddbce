"""Correlation-based map matching (§3.3, eqs. 2-5): λ, the candidates' Halton points, the result.

λ is exactly eq. (2) with b̄ of eq. (5) on the ``window_cells x window_cells`` measurement map of
each candidate. The match itself (candidates around the prediction, scored, read off, refined)
runs inside the compiled update (:mod:`platoon_env.slam.fused`); what the paper leaves open — how
the candidates are drawn and how the pose is read off their scores (``SlamConfig.search``) — is
documented in :mod:`platoon_env.slam.config`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.stats import qmc

from platoon_env.slam.kernels import lambda_from_sums

__all__ = ["correlation", "correlation_from_sums", "halton_points", "MatchResult"]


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


@lru_cache(maxsize=16)
def halton_points(n: int) -> np.ndarray:
    """The first ``n`` non-zero points ``(n, 3)`` of the 3-D Halton sequence (bases 2, 3, 5), in
    (0, 1)^3 (``scipy.stats.qmc.Halton``, unscrambled; read-only, cached)."""
    h = qmc.Halton(d=3, scramble=False).random(n + 1)[1:]
    h.setflags(write=False)
    return h


@dataclass(frozen=True, eq=False)
class MatchResult:
    """Outcome of one map matching.

    Attributes:
        pose: the estimate ``(3,)``: the pose read off the scored candidates (``SlamConfig.search``) if
            the match was accepted, else the prediction.
        prediction: the dead-reckoning prediction ``(3,)``.
        lam: best λ among the scored candidates (the λ of ``pose`` itself with ``readout="argmax"``;
            0 if not scored).
        lam_prediction: λ of the prediction (0 if not scored).
        accepted: the match was informative (enough returns in the window and best λ > 0), so the
            pose is the match result (it equals the prediction when no candidate beat it strictly).
        n_points: scan returns used.
        n_scored: candidate poses scored (all rounds).
        recovered: the pose comes from the wider recovery search (``SlamConfig.recovery``, or the
            guard's wide search).
        refined: the pose was refined below the cell size (``SlamConfig.refine``); ``lam`` is still
            the best candidate's.
        uncertainty_m: 1-sigma position uncertainty [m] of the pose after this match (the guard's,
            ``SlamConfig.guard``; NaN without it).
        quality: the guard's quality of the match (NaN without the guard): with the candidates
            front end, the z-score of the scan's support by the map at the match over the z-score the
            best of that many candidates reaches by chance (>= 1: taken; :mod:`platoon_env.slam.fused.guard`); with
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
