"""Dead-reckoning prediction + map matching of one robot's pose: the step shared by both estimators."""

from __future__ import annotations

import math

import numpy as np

from platoon_env.slam._se2 import compose3, relative3
from platoon_env.slam.config import SlamConfig
from platoon_env.slam.envmap import EnvironmentalMap
from platoon_env.slam.matching import MatchResult, match_scan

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
    and corrects it by matching the scan returns against an EM."""

    def __init__(self, pose0, odom0) -> None:
        self.pose = as_pose(pose0, "initial pose")
        self.odom = as_pose(odom0, "odometry pose")

    def step(self, odom_pose, hits_xy_m: np.ndarray, em: EnvironmentalMap, config: SlamConfig,
             rng: np.random.Generator) -> MatchResult:
        odom = as_pose(odom_pose, "odometry pose")
        increment = relative3(self.odom, odom)
        prediction = compose3(self.pose, increment)
        result = match_scan(em, hits_xy_m, prediction, increment, config, rng)
        self.pose = result.pose
        self.odom = odom
        return result
