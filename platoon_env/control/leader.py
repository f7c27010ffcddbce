"""The scripted leader: drives the scenario's route at the scenario's speed.

The leader is part of the world, not an agent. It steers with the paper's tracking law, eq. (8),
on its own route using its true pose (its route following is not what the paper studies), and
speeds up and slows down within the robot's acceleration limit.

:func:`leader_command` is the compiled law the batched simulator calls for every world;
:class:`ScriptedLeader` is the same law for one route, from Python.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from platoon_env.config import ControllerGains
from platoon_env.control.laws import tracking_yaw_rate
from platoon_env.control.path import PathSamples, project_pose

__all__ = ["ScriptedLeader", "leader_command", "PROJECTION_WINDOW", "STOP_BEFORE_END_M"]

PROJECTION_WINDOW = 40  # [samples] route samples searched around the previous projection
STOP_BEFORE_END_M = 0.3  # [m] the leader stops this far before the end of an open route


@njit(cache=True)
def leader_command(rx, ry, rs, rh, rk, hint, x, y, theta, speed_mps, k1_per_m2, k2_per_m):
    """Command of the leader at true pose ``(x, y, theta)`` on the route ``(rx, ry, rs, rh, rk)``
    (samples: position, arc length, heading, curvature), projecting within ``PROJECTION_WINDOW``
    segments of ``hint``. Returns ``(v [m/s], omega [rad/s], new hint, arc length s [m],
    finished)``; a finished leader (within ``STOP_BEFORE_END_M`` of the route's end) is commanded
    to stand still."""
    n_seg = rx.shape[0] - 1
    i0 = max(0, min(hint, n_seg - 1) - PROJECTION_WINDOW)
    i1 = min(n_seg, hint + PROJECTION_WINDOW + 1)
    i, s, lateral, dth, kappa, _ = project_pose(rx, ry, rs, rh, rk, x, y, theta, i0, i1)
    finished = s >= rs[n_seg] - STOP_BEFORE_END_M
    if finished:
        return 0.0, 0.0, i, s, True
    return speed_mps, tracking_yaw_rate(speed_mps, lateral, dth, kappa, k1_per_m2, k2_per_m), i, s, False


class ScriptedLeader:
    """Route follower for robot 0."""

    def __init__(self, route: PathSamples, speed_mps: float, gains: ControllerGains) -> None:
        self.route = route
        self.speed_mps = float(speed_mps)
        self.gains = gains
        self._hint = 0
        self.s_m = 0.0
        self.finished = False

    def reset(self, pose: np.ndarray) -> None:
        self._hint = self.route.project(pose[0], pose[1], pose[2]).index
        self.s_m = float(self.route.s[self._hint])
        self.finished = self.s_m >= self.route.length_m - STOP_BEFORE_END_M

    def command(self, pose: np.ndarray) -> tuple[float, float]:
        """Body-velocity command ``(v [m/s], omega [rad/s])`` for the current true pose."""
        r, g = self.route, self.gains
        v, w, self._hint, self.s_m, self.finished = leader_command(
            r.x, r.y, r.s, r.heading, r.curvature, self._hint, float(pose[0]), float(pose[1]), float(pose[2]),
            self.speed_mps, g.k1_per_m2, g.k2_per_m)
        return v, w
