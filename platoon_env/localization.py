"""Per-follower localisation: what a follower believes about where it is and where the leader went.

Each follower owns one :class:`Localizer`. At every scan period it is given the leader's
broadcast (or ``None`` if the message was lost), its own scan and its own odometry, and it turns
them into an estimate of its own pose and one new pose on the *leader track* (the sequence of
estimated leader poses, one per scan, from which the target path is built). Between scans the
own pose is carried forward with the follower's odometry.

Three modes (``EnvConfig.localization``):

- ``"ground_truth"``: true poses (what a motion-capture system would give); the baseline check.
- ``"odometry"``: dead reckoning only: the follower's own odometry and the leader's broadcast
  odometry, both started at the true initial poses. Drifts without bound.
- ``"slam"``: the paper's laser SLAM (§3): per scan, the leader pose from matching the leader's
  measurement map against the follower's environmental map, then the map update, then the own
  pose from matching its own measurement map against the new map.

Nothing here knows about PettingZoo.
"""

from __future__ import annotations

import numpy as np

from platoon_env.comms import LeaderBroadcast
from platoon_env.config import EnvConfig
from platoon_env.geometry import compose, relative

__all__ = ["LeaderTrack", "Localizer", "GroundTruthLocalizer", "OdometryLocalizer", "SlamLocalizer",
           "make_localizer", "PREHISTORY_SPACING_M"]

PREHISTORY_SPACING_M = 0.05  # [m] spacing of the assumed track behind the leader's start pose


class LeaderTrack:
    """Growing record of leader pose estimates: ``poses`` ``(n, 3)``, ``times_s`` ``(n,)`` and the
    cumulative polyline arc length ``s_m`` ``(n,)`` of the estimated positions."""

    def __init__(self, capacity: int = 4096) -> None:
        self._poses = np.zeros((capacity, 3))
        self._times = np.zeros(capacity)
        self._s = np.zeros(capacity)
        self.n = 0

    def clear(self) -> None:
        self.n = 0

    def append(self, pose: np.ndarray, time_s: float) -> None:
        if self.n == self._poses.shape[0]:
            grow = self._poses.shape[0]
            self._poses = np.vstack([self._poses, np.zeros((grow, 3))])
            self._times = np.concatenate([self._times, np.zeros(grow)])
            self._s = np.concatenate([self._s, np.zeros(grow)])
        i = self.n
        self._poses[i] = pose
        self._times[i] = time_s
        self._s[i] = 0.0 if i == 0 else self._s[i - 1] + float(
            np.hypot(pose[0] - self._poses[i - 1, 0], pose[1] - self._poses[i - 1, 1]))
        self.n += 1

    @property
    def poses(self) -> np.ndarray:
        return self._poses[: self.n]

    @property
    def times_s(self) -> np.ndarray:
        return self._times[: self.n]

    @property
    def s_m(self) -> np.ndarray:
        return self._s[: self.n]

    @property
    def latest(self) -> np.ndarray:
        return self._poses[self.n - 1]

    def seed_straight(self, pose: np.ndarray, length_m: float, time_s: float = 0.0) -> None:
        """Start the track with a straight line of ``length_m`` ending at ``pose`` (the platoon starts
        lined up behind the leader, so the followers have a path to follow from the first step)."""
        self.clear()
        n = max(int(np.ceil(length_m / PREHISTORY_SPACING_M)), 1)
        back = np.arange(n, 0, -1) * PREHISTORY_SPACING_M
        for b in back:
            self.append(np.array([pose[0] - b * np.cos(pose[2]), pose[1] - b * np.sin(pose[2]), pose[2]]),
                        time_s)
        self.append(np.asarray(pose, dtype=float), time_s)


class Localizer:
    """Base class: the interface the env uses. Subclasses fill in :meth:`_estimate`."""

    mode = ""
    leader_from_broadcast = True  # the leader estimate refers to the broadcast's time stamp

    def __init__(self) -> None:
        self.track = LeaderTrack()
        self.leader_speed_mps = 0.0
        self._pose_at_scan = np.zeros(3)
        self._odom_at_scan = np.zeros(3)
        self.leader_estimate = np.zeros(3)

    def reset(self, own_pose0: np.ndarray, leader_pose0: np.ndarray, prehistory_m: float) -> None:
        self.track.seed_straight(np.asarray(leader_pose0, dtype=float), prehistory_m)
        self.leader_speed_mps = 0.0
        self._pose_at_scan = np.array(own_pose0, dtype=float)
        self._odom_at_scan = np.array(own_pose0, dtype=float)
        self.leader_estimate = np.array(leader_pose0, dtype=float)

    def on_scan(self, time_s: float, msg: LeaderBroadcast | None, own_ranges: np.ndarray,
                own_odom: np.ndarray, true_own: np.ndarray, true_leader: np.ndarray) -> bool:
        """Process one scan period. Returns True if a new leader pose was added to the track."""
        own, leader = self._estimate(msg, own_ranges, own_odom, true_own, true_leader)
        self._pose_at_scan = np.array(own, dtype=float)
        self._odom_at_scan = np.array(own_odom, dtype=float)
        if leader is None:
            return False
        self.leader_estimate = np.array(leader, dtype=float)  # a copy: never a view of the world
        stamp = msg.stamp_s if (msg is not None and self.leader_from_broadcast) else time_s
        self.track.append(self.leader_estimate, stamp)
        self.leader_speed_mps = float(msg.speed_mps) if msg is not None else self.leader_speed_mps
        return True

    def own_pose(self, own_odom: np.ndarray, true_own: np.ndarray) -> np.ndarray:
        """Current own-pose estimate: the last scan's estimate carried forward by odometry."""
        return compose(self._pose_at_scan, relative(self._odom_at_scan, own_odom))

    def _estimate(self, msg, own_ranges, own_odom, true_own, true_leader):
        raise NotImplementedError


class GroundTruthLocalizer(Localizer):
    """True poses. The leader's speed still comes from its broadcast."""

    mode = "ground_truth"
    leader_from_broadcast = False

    def _estimate(self, msg, own_ranges, own_odom, true_own, true_leader):
        return true_own, (true_leader if msg is not None else None)

    def own_pose(self, own_odom: np.ndarray, true_own: np.ndarray) -> np.ndarray:
        return np.array(true_own, dtype=float)


class OdometryLocalizer(Localizer):
    """Dead reckoning: own odometry, and the leader's broadcast odometry."""

    mode = "odometry"

    def _estimate(self, msg, own_ranges, own_odom, true_own, true_leader):
        return own_odom, (msg.odom_pose if msg is not None else None)

    def own_pose(self, own_odom: np.ndarray, true_own: np.ndarray) -> np.ndarray:
        return np.array(own_odom, dtype=float)


class SlamLocalizer(Localizer):
    """The paper's five steps (§3.1) through :class:`platoon_env.slam.FollowerSLAM`."""

    mode = "slam"

    def __init__(self, config: EnvConfig, rng: np.random.Generator) -> None:
        from platoon_env.slam import FollowerSLAM, ScanGeometry

        super().__init__()
        geometry = ScanGeometry(angles_rad=config.laser.beam_angles_rad, max_range_m=config.laser.max_range_m,
                                min_range_m=config.laser.min_range_m, mount_xy_m=(config.laser.mount_x_m, 0.0))
        self.slam = FollowerSLAM(config.slam, geometry, rng=rng)
        self._rng = rng
        self.last_result = None

    def reset(self, own_pose0, leader_pose0, prehistory_m) -> None:
        super().reset(own_pose0, leader_pose0, prehistory_m)
        self.slam.reset(np.asarray(own_pose0, dtype=float), np.asarray(leader_pose0, dtype=float), rng=self._rng)
        self.last_result = None

    def _estimate(self, msg, own_ranges, own_odom, true_own, true_leader):
        if msg is None:
            own = self.slam.update_own(own_ranges, own_odom)
            return own, None
        res = self.slam.update(msg.ranges_m, msg.odom_pose, own_ranges, own_odom)
        self.last_result = res
        return res.own_pose, res.leader_pose

    def environment_map(self) -> tuple[np.ndarray, tuple[float, float, float, float], float] | None:
        """The follower's environmental map: occupancy probability (row 0 at the bottom), its extent
        ``(xmin, xmax, ymin, ymax)`` [m] in the EM grid frame, and that frame's yaw [rad] relative to
        the common frame (the estimator aligns its grid with the walls it first sees)."""
        em = self.slam.env_map
        if em.is_empty:
            return None
        return em.probability(), em.extent_m, float(self.slam.grid_frame.yaw_rad)


def make_localizer(config: EnvConfig, rng: np.random.Generator) -> Localizer:
    if config.localization == "ground_truth":
        return GroundTruthLocalizer()
    if config.localization == "odometry":
        return OdometryLocalizer()
    return SlamLocalizer(config, rng)
