"""Dead-reckoning prediction + map matching of one robot's pose: the step shared by both estimators."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace

import numpy as np

from platoon_env.slam._se2 import compose3, relative3
from platoon_env.slam.config import SlamConfig
from platoon_env.slam.envmap import EnvironmentalMap
from platoon_env.slam.matching import MatchResult, match_scan
from platoon_env.slam.refinement import refine_pose

__all__ = ["as_pose", "PoseTracker"]


def as_pose(value, what: str) -> np.ndarray:
    """``value`` as a finite float64 ``(3,)`` pose (a copy); raises ValueError naming ``what``
    otherwise."""
    p = np.array(value, dtype=np.float64)
    if p.shape != (3,) or not (math.isfinite(p[0]) and math.isfinite(p[1]) and math.isfinite(p[2])):
        raise ValueError(f"{what} must be a finite (x, y, theta) pose, got {value!r}")
    return p


class PoseTracker:
    """Keeps one robot's estimate and last odometry; predicts ``estimate ⊕ relative(prev_odom, odom)``
    and corrects it by matching the scan returns against an EM (:func:`match_scan`, §3.3).

    Two steps beyond the paper, both off in the paper's preset:

    * **recovery** (``SlamConfig.recovery_lambda_ratio > 0``): when the best λ falls below that
      fraction of the median λ of the last ``recovery_history`` accepted matches — typically a
      wheel slip of tens of degrees, far outside the candidates' spread — the scan is matched again
      with the wider spread and more candidates of ``SlamConfig.recovery_search``, and the search
      with the larger λ wins;
    * **refinement** (``SlamConfig.refine_iterations > 0``): an accepted match is refined below the
      cell size against the EM's hit centroids (:mod:`platoon_env.slam.refinement`).
    """

    def __init__(self, pose0, odom0) -> None:
        self.pose = as_pose(pose0, "initial pose")
        self.odom = as_pose(odom0, "odometry pose")
        self._recent_lambda: deque[float] = deque()

    def step(self, odom_pose, hits_xy_m: np.ndarray, em: EnvironmentalMap, config: SlamConfig,
             rng: np.random.Generator) -> MatchResult:
        odom = as_pose(odom_pose, "odometry pose")
        increment = relative3(self.odom, odom)
        prediction = compose3(self.pose, increment)
        result = match_scan(em, hits_xy_m, prediction, increment, config, rng)
        if config.recovery_lambda_ratio > 0.0:
            result = self._recover(result, em, hits_xy_m, prediction, increment, config, rng)
        if result.accepted and config.refine_iterations > 0:
            pose, refined = refine_pose(em, hits_xy_m, result.pose, config)
            if refined:
                result = replace(result, pose=pose, refined=True)
        self.pose = result.pose
        self.odom = odom
        return result

    def _recover(self, result: MatchResult, em, hits_xy_m, prediction, increment, config: SlamConfig,
                 rng) -> MatchResult:
        recent = self._recent_lambda
        if len(recent) >= config.recovery_min_history \
                and result.lam < config.recovery_lambda_ratio * float(np.median(recent)):
            wide = match_scan(em, hits_xy_m, prediction, increment, config.recovery_search, rng)
            if wide.lam > result.lam:
                result = replace(wide, n_scored=wide.n_scored + result.n_scored, recovered=True)
        if result.accepted:
            recent.append(result.lam)
            while len(recent) > config.recovery_history:
                recent.popleft()
        return result
