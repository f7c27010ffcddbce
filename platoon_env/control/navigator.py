"""A follower's view of its target: the path built from the leader track and its errors on it.

:class:`FollowerNavigator` holds, for one follower, the two smoothed cubic splines of §4.1 built
from its *estimated* leader track: the leader's own path (knots not offset) along which the gap
``l_t`` is measured, and the target path (knots offset by ``d1``) that the follower tracks. It
gives the errors that enter eq. (8) and eq. (9) and a few target points ahead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from platoon_env.config import ObservationConfig, PathConfig
from platoon_env.control.path import PathSamples, generate_target_path, project_polyline
from platoon_env.geometry import to_frame

__all__ = ["FollowerNavigator", "PathErrors"]

_TRACK_WINDOW = 200  # [track poses] searched around the previous projection on the raw track


@dataclass(frozen=True)
class PathErrors:
    """Errors of one pose estimate with respect to its target path (all from estimates)."""

    lateral_m: float  # y_d, positive = left of the target path
    heading_rad: float  # theta_d = own heading - path heading
    curvature_per_m: float  # curvature of the target path at the projection (1/rho_d)
    gap_m: float  # l_t: arc length along the leader's path from the projection to the leader
    lookahead_xy_m: np.ndarray  # (K, 2) target-path points ahead, in the follower's frame


class FollowerNavigator:
    """Target path and errors of one follower."""

    def __init__(self, path: PathConfig, observation: ObservationConfig) -> None:
        self.cfg = path
        self.lookahead_s = observation.lookahead_spacing_m * np.arange(1, observation.lookahead_points + 1)
        self.leader_path: PathSamples | None = None
        self.target_path: PathSamples | None = None
        self.knots: np.ndarray | None = None
        self._track_hint = 0
        self._d1 = 0.0

    def reset(self) -> None:
        self.leader_path = self.target_path = self.knots = None
        self._track_hint = 0

    def update_path(self, track_poses: np.ndarray, track_s: np.ndarray, own_pose: np.ndarray, d1_m: float) -> None:
        """Rebuild both splines from the leader track (call when the track or ``d1`` changed)."""
        n_seg = track_poses.shape[0] - 1
        i0 = max(0, min(self._track_hint, n_seg - 1) - _TRACK_WINDOW)
        i1 = min(n_seg, self._track_hint + _TRACK_WINDOW + 1)
        xs = np.ascontiguousarray(track_poses[:, 0])
        ys = np.ascontiguousarray(track_poses[:, 1])
        i, t, _ = project_polyline(xs, ys, float(own_pose[0]), float(own_pose[1]), i0, i1)
        self._track_hint = int(i)
        s_own = track_s[i] + t * (track_s[i + 1] - track_s[i])
        c = self.cfg
        s_from = s_own - c.behind_m
        self.leader_path, _ = generate_target_path(track_poses, track_s, s_from, 0.0, c.knot_spacing_m,
                                                   c.smoothing_std_m, c.sample_spacing_m, c.max_curvature_per_m)
        if d1_m == 0.0:
            self.target_path = self.leader_path
            self.knots = None
        else:
            self.target_path, self.knots = generate_target_path(
                track_poses, track_s, s_from, d1_m, c.knot_spacing_m, c.smoothing_std_m,
                c.sample_spacing_m, c.max_curvature_per_m)
        self._d1 = d1_m

    def errors(self, own_pose: np.ndarray, leader_advance_m: float = 0.0) -> PathErrors:
        """Errors of ``own_pose``; ``leader_advance_m`` is how far the leader is believed to have
        moved since its last pose on the track (speed x time since the broadcast)."""
        if self.target_path is None or self.leader_path is None:
            raise RuntimeError("FollowerNavigator.errors called before update_path")
        x, y, th = float(own_pose[0]), float(own_pose[1]), float(own_pose[2])
        pt = self.target_path.project(x, y, th)
        pl = pt if self.leader_path is self.target_path else self.leader_path.project(x, y, th)
        gap = self.leader_path.length_m - pl.s_m + leader_advance_m
        ahead = self.target_path.point_at(pt.s_m + self.lookahead_s)
        return PathErrors(pt.lateral_m, pt.heading_error_rad, pt.curvature_per_m, gap,
                          to_frame(own_pose, ahead))
