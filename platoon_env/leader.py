"""The scripted leader: drives the scenario's route at the scenario's speed.

The leader is part of the world, not an agent. It steers with the paper's tracking law, eq. (8),
on its own route using its true pose (its route following is not what the paper studies), and
speeds up and slows down within the robot's acceleration limit.
"""

from __future__ import annotations

import numpy as np

from platoon_env.config import ControllerGains
from platoon_env.control.laws import tracking_yaw_rate
from platoon_env.control.path import PathSamples

__all__ = ["ScriptedLeader"]

_PROJECTION_WINDOW = 40  # [samples] route samples searched around the previous projection
_STOP_BEFORE_END_M = 0.3  # [m] the leader stops this far before the end of an open route


class ScriptedLeader:
    """Route follower for robot 0."""

    def __init__(self, route: PathSamples, speed_mps: float, gains: ControllerGains) -> None:
        self.route = route
        self.speed_mps = float(speed_mps)
        self.gains = gains
        self._hint = 0
        self.s_m = 0.0

    def reset(self, pose: np.ndarray) -> None:
        self._hint = self.route.project(pose[0], pose[1], pose[2]).index
        self.s_m = self.route.s[self._hint]

    @property
    def finished(self) -> bool:
        """True once the leader has reached the end of its route."""
        return self.s_m >= self.route.length_m - _STOP_BEFORE_END_M

    def command(self, pose: np.ndarray) -> tuple[float, float]:
        """Body-velocity command ``(v [m/s], omega [rad/s])`` for the current true pose."""
        pr = self.route.project(pose[0], pose[1], pose[2], hint=self._hint, window=_PROJECTION_WINDOW)
        self._hint, self.s_m = pr.index, pr.s_m
        if self.finished:
            return 0.0, 0.0
        v = self.speed_mps
        g = self.gains
        return v, tracking_yaw_rate(v, pr.lateral_m, pr.heading_error_rad, pr.curvature_per_m,
                                    g.k1_per_m2, g.k2_per_m)
