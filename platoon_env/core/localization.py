"""Per-follower localisation: what each follower believes about where it is and where the leader went.

At every scan period a follower is given the leader's broadcast (or nothing if the message was
lost or is late), its own scan and its own odometry, and turns them into an estimate of its own
pose and one new pose on its *leader track* (the sequence of estimated leader poses, one per
scan, from which the target path is built). Between scans the own pose is carried forward with
the follower's odometry.

Three modes (``EnvConfig.localization``):

- ``"ground_truth"``: true poses (what a motion-capture system would give); the baseline check.
- ``"odometry"``: dead reckoning only: the follower's own odometry and the leader's broadcast
  odometry, both started at the true initial poses. Drifts without bound.
- ``"slam"``: the paper's laser SLAM (§3), one :class:`platoon_env.slam.FollowerSLAM` per follower:
  per scan, the leader pose from matching the leader's measurement map against the follower's
  environmental map, then the map update, then the own pose from matching its own measurement
  map against the new map.

:class:`LocalizationBatch` holds the estimates of every follower of every world as arrays (the
batched simulator's state); :class:`Localizer` is one follower's view of it. Nothing here knows
about PettingZoo.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit, prange

from platoon_env.config import EnvConfig
from platoon_env.util.geometry import compose1, relative1
from platoon_env.util.kernels import world_kernel
from platoon_env.util.threads import run_chunked

__all__ = ["LeaderTrack", "Localizer", "LocalizationBatch", "PREHISTORY_SPACING_M", "MODES", "own_pose_estimate",
           "own_positions", "leader_track_append", "leader_track_seed", "leader_track_seed_points", "Received",
           "ScanEstimates", "LeaderTracks"]

PREHISTORY_SPACING_M = 0.05  # [m] spacing of the assumed track behind the leader's start pose
MODES = {"ground_truth": 0, "odometry": 1, "slam": 2}
THREADED_MIN_UPDATES = 8  # SLAM updates per scan from which they run in a thread pool


@njit(cache=True)
def leader_track_append(track, times, ss, seqs, n, x, y, th, time_s, seq):
    """Append the pose ``(x, y, th)`` stamped ``time_s`` (broadcast number ``seq``) to a leader track
    (``track (3, cap)`` rows x, y, heading; ``times``, ``ss`` arc length, ``seqs`` ``(cap,)``) holding
    ``n`` poses; returns the new count."""
    track[0, n] = x
    track[1, n] = y
    track[2, n] = th
    times[n] = time_s
    seqs[n] = seq
    ss[n] = 0.0 if n == 0 else ss[n - 1] + math.hypot(x - track[0, n - 1], y - track[1, n - 1])
    return n + 1


@njit(cache=True)
def leader_track_seed_points(track, times, ss, seqs, poses, time_s):
    """Start a leader track with ``poses (n, 3)`` (oldest first, broadcast number 0); returns the count."""
    n = 0
    for k in range(poses.shape[0]):
        n = leader_track_append(track, times, ss, seqs, n, poses[k, 0], poses[k, 1], poses[k, 2], time_s, 0)
    return n


@njit(cache=True)
def leader_track_seed(track, times, ss, seqs, x, y, th, length_m, time_s):
    """Start a leader track with a straight line of ``length_m`` ending at ``(x, y, th)`` (the platoon
    starts lined up behind the leader, so the followers have a path to follow from the first
    step); returns the count."""
    n_back = max(int(math.ceil(length_m / PREHISTORY_SPACING_M)), 1)
    c = math.cos(th)
    s = math.sin(th)
    n = 0
    for k in range(n_back, 0, -1):
        b = k * PREHISTORY_SPACING_M
        n = leader_track_append(track, times, ss, seqs, n, x - b * c, y - b * s, th, time_s, 0)
    return leader_track_append(track, times, ss, seqs, n, x, y, th, time_s, 0)


@njit(cache=True)
def own_pose_estimate(mode, true_pose, odom, pose_at_scan, odom_at_scan):
    """The follower's current own-pose estimate as a tuple: the true pose (ground truth), its
    odometry (odometry), or the last scan's estimate carried forward by the odometry since (SLAM)."""
    if mode == 0:
        return true_pose[0], true_pose[1], true_pose[2]
    if mode == 1:
        return odom[0], odom[1], odom[2]
    ix, iy, ith = relative1(odom_at_scan[0], odom_at_scan[1], odom_at_scan[2], odom[0], odom[1], odom[2])
    return compose1(pose_at_scan[0], pose_at_scan[1], pose_at_scan[2], ix, iy, ith)


@njit(cache=True)
def own_positions(process, mode, poses, odom, pose_at_scan, odom_at_scan, out_xy):
    """Own-position estimates ``out_xy[e, f]`` of the followers ``process[e, f]``
    (:func:`own_pose_estimate`)."""
    for e in range(process.shape[0]):
        for f in range(process.shape[1]):
            if process[e, f]:
                x, y, _ = own_pose_estimate(mode, poses[e, f + 1], odom[e, f + 1], pose_at_scan[e, f],
                                            odom_at_scan[e, f])
                out_xy[e, f, 0] = x
                out_xy[e, f, 1] = y


#: the leader messages of one scan period: ``delivered (E, F)`` whether follower ``f`` got one,
#: ``slot (E, F)`` where it is in the channel's ring buffer of broadcasts ``odom (E, S, 3)``,
#: ``speed``, ``stamp`` [s], ``seq (E, S)`` (:class:`platoon_env.sim.channel.ChannelBatch`)
Received = namedtuple("Received", ["delivered", "slot", "odom", "speed", "stamp", "seq"])
#: what a scan updates of each follower's estimates: ``pose_at_scan``, ``odom_at_scan``,
#: ``leader_est (E, F, 3)``, ``leader_speed (E, F)`` [m/s]
ScanEstimates = namedtuple("ScanEstimates", ["pose_at_scan", "odom_at_scan", "leader_est", "leader_speed"])
#: the followers' leader tracks: ``track (E, F, 3, cap)`` rows x, y, heading; ``time_s``, arc length
#: ``s_m`` and broadcast number ``seq (E, F, cap)``; pose count ``n (E, F)``
LeaderTracks = namedtuple("LeaderTracks", ["track", "time_s", "s_m", "seq", "n"])


@njit(cache=True)
def _dead_reckoning_world(e, process, mode, poses, odom, time_s, scan_seq, rx, est, tracks):
    """:func:`_dead_reckoning_scan` of world ``e``."""
    for f in range(process.shape[1]):
        if not process[e, f]:
            continue
        r = f + 1
        for q in range(3):
            est.pose_at_scan[e, f, q] = poses[e, r, q] if mode == 0 else odom[e, r, q]
            est.odom_at_scan[e, f, q] = odom[e, r, q]
        if not rx.delivered[e, f]:
            continue
        k = rx.slot[e, f]
        if mode == 0:  # the true leader now (the message only brings the speed)
            lx, ly, lth, stamp, seq = poses[e, 0, 0], poses[e, 0, 1], poses[e, 0, 2], time_s[e], scan_seq[e]
        else:
            lx, ly, lth = rx.odom[e, k, 0], rx.odom[e, k, 1], rx.odom[e, k, 2]
            stamp, seq = rx.stamp[e, k], rx.seq[e, k]
        est.leader_est[e, f, 0] = lx
        est.leader_est[e, f, 1] = ly
        est.leader_est[e, f, 2] = lth
        tracks.n[e, f] = leader_track_append(tracks.track[e, f], tracks.time_s[e, f], tracks.s_m[e, f],
                                             tracks.seq[e, f], tracks.n[e, f], lx, ly, lth, stamp, seq)
        est.leader_speed[e, f] = rx.speed[e, k]


@world_kernel
def _dead_reckoning_scan(worlds, process, mode, poses, odom, time_s, scan_seq, rx, est, tracks):
    """Scan update of the ground-truth (``mode`` 0) and odometry modes for followers ``process[e,
    f]`` of the worlds ``worlds``, from the true ``poses`` and the ``odom`` readings ``(E, R, 3)``,
    the worlds' clocks ``time_s`` and scan numbers ``scan_seq (E,)`` and the leader messages ``rx``
    (:data:`Received`); writes ``est`` (:data:`ScanEstimates`) and appends to ``tracks``
    (:data:`LeaderTracks`)."""
    for w in prange(worlds.shape[0]):
        _dead_reckoning_world(worlds[w], process, mode, poses, odom, time_s, scan_seq, rx, est, tracks)


class LocalizationBatch:
    """The estimates of ``n_followers`` followers in each of ``n_worlds`` worlds.

    Arrays (``E`` worlds, ``F`` followers): ``pose_at_scan``, ``odom_at_scan``, ``leader_estimate``
    ``(E, F, 3)``; ``leader_speed_mps`` ``(E, F)``; leader tracks ``track`` ``(E, F, 3, cap)`` (x, y,
    heading), ``track_time_s``, ``track_s_m``, ``track_seq`` (broadcast number of each pose, 0 for
    the assumed straight start) ``(E, F, cap)``, ``track_n`` ``(E, F)``. In SLAM mode ``slam[e][f]``
    is that follower's :class:`~platoon_env.slam.FollowerSLAM`.
    """

    def __init__(self, config: EnvConfig, n_worlds: int, n_followers: int, lasers=None,
                 capacity: int = 1024) -> None:
        self.config = config
        self.mode = MODES[config.localization]
        self.n_worlds, self.n_followers = n_worlds, n_followers
        e, f = n_worlds, n_followers
        self.pose_at_scan = np.zeros((e, f, 3))
        self.odom_at_scan = np.zeros((e, f, 3))
        self.leader_estimate = np.zeros((e, f, 3))
        self.leader_speed_mps = np.zeros((e, f))
        self.track = np.zeros((e, f, 3, capacity))
        self.track_time_s = np.zeros((e, f, capacity))
        self.track_s_m = np.zeros((e, f, capacity))
        self.track_seq = np.zeros((e, f, capacity), dtype=np.int64)
        self.track_n = np.zeros((e, f), dtype=np.int64)
        # what the follower measured at its latest scan: forward clearance [m] and its odometry
        # distance then [m] (the observation subtracts what it drove since)
        self.clearance_at_scan = np.zeros((e, f))
        self.travelled_at_scan = np.zeros((e, f))
        self.seeing = np.ones((e, f), dtype=bool)  # the latest scan saw ahead
        # the last scan that saw ahead and the odometry pose it was taken at (the blind governor
        # re-reads it from where odometry says the follower is now)
        # [m] position uncertainty (1 sigma) of the own-pose and the newest leader-pose estimate
        self.sigma = np.zeros((e, f, 2))
        self.slam: list[list] = [[None] * f for _ in range(e)]
        self.last_result: list[list] = [[None] * f for _ in range(e)]
        # each follower's scan geometry and the leader's (whose broadcast scans it matches)
        lasers = tuple(lasers) if lasers is not None else config.laser_specs(1 + n_followers)
        # the last scan that saw ahead and the odometry pose it was taken at (the blind governor
        # re-reads it from where odometry says the follower is now)
        self.seen_ranges = np.zeros((e, f, max(las.n_beams for las in lasers)))
        self.odom_at_seen = np.zeros((e, f, 3))
        self.travelled_at_seen = np.zeros((e, f))
        self.travelled_at_match = np.zeros((e, f))  # [m] ... at the last scan SLAM matched (accepted)
        self._geometries: list = []
        if self.mode == 2:
            leader = slam_geometry(lasers[0])
            own = [slam_geometry(las) for las in lasers[1:]]
            if any(las != lasers[0] for las in lasers[1:]):
                from platoon_env.config import ConfigError

                raise ConfigError("EnvConfig.lasers: SLAM matches the leader's scans with the follower's own laser "
                                  "geometry; followers with lasers unlike the leader's need SLAM with separate scan "
                                  "geometries")
            self._geometries = [(leader, g) for g in own]

    def ensure_capacity(self, needed: int) -> None:
        """Room for ``needed`` poses in every track (grows the arrays, keeping their contents)."""
        cap = self.track.shape[3]
        if needed <= cap:
            return
        new_cap = max(needed, 2 * cap)
        for name in ("track", "track_time_s", "track_s_m", "track_seq"):
            old = getattr(self, name)
            new = np.zeros(old.shape[:-1] + (new_cap,), dtype=old.dtype)
            new[..., :cap] = old
            setattr(self, name, new)

    def reset_world(self, e: int, own_poses0: np.ndarray, leader_pose0: np.ndarray, prehistory: np.ndarray,
                    slam_rngs) -> None:
        """Start world ``e``'s followers at their known initial poses with the leader's path behind
        its start, ``prehistory (n, 3)`` (oldest first, ending at the leader's start pose), as the
        known leader track."""
        self.ensure_capacity(prehistory.shape[0] + 2)
        for f in range(self.n_followers):
            self.track_n[e, f] = leader_track_seed_points(self.track[e, f], self.track_time_s[e, f],
                                                          self.track_s_m[e, f], self.track_seq[e, f], prehistory, 0.0)
            self.leader_speed_mps[e, f] = 0.0
            self.pose_at_scan[e, f] = own_poses0[f]
            self.odom_at_scan[e, f] = own_poses0[f]
            self.leader_estimate[e, f] = leader_pose0
            self.last_result[e][f] = None
            self.sigma[e, f] = 0.0
            self.clearance_at_scan[e, f] = 0.0
            self.travelled_at_scan[e, f] = 0.0
            self.seeing[e, f] = True
            self.seen_ranges[e, f] = -1.0  # nothing seen yet: no clearance to vouch for
            self.odom_at_seen[e, f] = own_poses0[f]
            self.travelled_at_seen[e, f] = 0.0
            self.travelled_at_match[e, f] = 0.0
            if self.mode == 2:
                from platoon_env.slam import FollowerSLAM

                slam = self.slam[e][f]
                if slam is None:
                    lead_geometry, own_geometry = self._geometries[f]
                    slam = FollowerSLAM(self.config.slam, lead_geometry, rng=slam_rngs[f], own_geometry=own_geometry)
                    self.slam[e][f] = slam
                # odometry reads the true poses at the reset: the leader's reading then is its pose
                lead0 = np.asarray(leader_pose0, dtype=float)
                slam.reset(np.asarray(own_poses0[f], dtype=float), lead0, rng=slam_rngs[f],
                           leader_odom0=lead0 if self.config.slam.leader_start_by_odometry else None)

    def on_scan(self, parallel: bool, worlds: np.ndarray, process: np.ndarray, channel, poses: np.ndarray,
                odom: np.ndarray, scans, time_s: np.ndarray, scan_seq: np.ndarray, travelled: np.ndarray) -> None:
        """One scan period of followers ``process[e, f]`` of the worlds ``worlds``. ``scans`` holds the
        latest scans (:data:`platoon_env.sim.scanning.ScanOut`: ``ranges (E, R, B)``, each robot's
        forward ``clearance`` and the ``valid`` fraction of its forward beams ``(E, R)``); the leader message delivered to follower
        ``(e, f)`` (if ``channel.delivered[e, f]``) is in ``channel``'s ring buffer at
        ``channel.slot[e, f]``; ``travelled (E, R)`` is every robot's odometry distance. The last scan
        that saw ahead (``seeing``) is kept with the odometry pose and distance it was taken at. ``parallel``: run
        the dead-reckoning kernel parallel over worlds."""
        self.ensure_capacity(int(self.track_n.max()) + 1)
        ch = channel
        delivered, slot, own_ranges = ch.delivered, ch.slot, scans.ranges
        sel = process[worlds]
        sees = scans.valid[worlds, 1:] >= self.config.safety.min_forward_valid
        self.seeing[worlds] = np.where(sel, sees, self.seeing[worlds])
        seen = sel & sees
        self.clearance_at_scan[worlds] = np.where(sel, scans.clearance[worlds, 1:], self.clearance_at_scan[worlds])
        self.travelled_at_scan[worlds] = np.where(sel, travelled[worlds, 1:], self.travelled_at_scan[worlds])
        e_i, f_i = np.nonzero(seen)
        if e_i.size:
            e_i = worlds[e_i]
            self.seen_ranges[e_i, f_i] = own_ranges[e_i, f_i + 1, :self.seen_ranges.shape[2]]
            self.odom_at_seen[e_i, f_i] = odom[e_i, f_i + 1]
            self.travelled_at_seen[e_i, f_i] = travelled[e_i, f_i + 1]
        if self.mode == 1:  # dead reckoning: a first-order bound from the encoder model
            od = self.config.odometry
            scale = 0.5 * (abs(od.left_scale_error) + abs(od.right_scale_error))
            s_own = travelled[worlds, 1:]
            self.sigma[worlds, :, 0] = np.sqrt(od.wheel_noise_var_per_m * s_own) + scale * s_own
            s_lead = travelled[worlds, :1]
            self.sigma[worlds, :, 1] = np.sqrt(od.wheel_noise_var_per_m * s_lead) + scale * s_lead
        if self.mode != 2:
            _dead_reckoning_scan(
                parallel, worlds, process, self.mode, poses, odom, time_s, scan_seq,
                Received(delivered, slot, ch.odom, ch.speed, ch.stamp, ch.seq),
                ScanEstimates(self.pose_at_scan, self.odom_at_scan, self.leader_estimate, self.leader_speed_mps),
                LeaderTracks(self.track, self.track_time_s, self.track_s_m, self.track_seq, self.track_n))
            return
        jobs = [(int(e), f) for e in worlds for f in range(self.n_followers) if process[e, f]]

        def update(job):
            e, f = job
            slam, r = self.slam[e][f], f + 1
            if delivered[e, f]:
                k = slot[e, f]
                return slam.update(ch.ranges[e, k], ch.odom[e, k], own_ranges[e, r], odom[e, r])
            slam.update_own(own_ranges[e, r], odom[e, r])
            return slam.last_update

        results = run_chunked(update, jobs, THREADED_MIN_UPDATES)  # each update releases the GIL
        for (e, f), res in zip(jobs, results):
            r = f + 1
            leader = res.leader_pose if delivered[e, f] else None
            self.last_result[e][f] = res
            self.sigma[e, f, 0] = getattr(res, "own_uncertainty_m", np.nan)
            self.sigma[e, f, 1] = getattr(res, "leader_uncertainty_m", np.nan)
            match = getattr(res, "own_match", None)
            if match is None or match.accepted:
                self.travelled_at_match[e, f] = travelled[e, r]
            self.pose_at_scan[e, f] = res.own_pose
            self.odom_at_scan[e, f] = odom[e, r]
            if leader is None:
                continue
            k = slot[e, f]
            self.leader_estimate[e, f] = leader
            self.track_n[e, f] = leader_track_append(
                self.track[e, f], self.track_time_s[e, f], self.track_s_m[e, f], self.track_seq[e, f],
                int(self.track_n[e, f]), float(leader[0]), float(leader[1]), float(leader[2]),
                float(ch.stamp[e, k]), int(ch.seq[e, k]))
            self.leader_speed_mps[e, f] = ch.speed[e, k]

    def own_pose(self, e: int, f: int, true_pose: np.ndarray, odom: np.ndarray) -> np.ndarray:
        return np.array(own_pose_estimate(self.mode, true_pose, odom, self.pose_at_scan[e, f],
                                          self.odom_at_scan[e, f]))


def slam_geometry(laser):
    """The :class:`platoon_env.slam.ScanGeometry` of every robot's scans for a ``LaserSpec``."""
    from platoon_env.slam import ScanGeometry

    return ScanGeometry(angles_rad=laser.beam_angles_rad, max_range_m=laser.max_range_m,
                        min_range_m=laser.min_range_m, mount_xy_m=(laser.mount_x_m, 0.0))


class LeaderTrack:
    """One follower's leader track: ``poses`` ``(n, 3)``, ``times_s``, ``s_m`` ``(n,)`` (views into a
    :class:`LocalizationBatch`)."""

    def __init__(self, batch: LocalizationBatch, e: int, f: int) -> None:
        self._b, self._e, self._f = batch, e, f

    @property
    def n(self) -> int:
        return int(self._b.track_n[self._e, self._f])

    @property
    def poses(self) -> np.ndarray:
        return self._b.track[self._e, self._f, :, : self.n].T

    @property
    def times_s(self) -> np.ndarray:
        return self._b.track_time_s[self._e, self._f, : self.n]

    @property
    def s_m(self) -> np.ndarray:
        return self._b.track_s_m[self._e, self._f, : self.n]

    @property
    def latest(self) -> np.ndarray:
        return self._b.track[self._e, self._f, :, self.n - 1].copy()


class Localizer:
    """One follower's localisation state (a view into a :class:`LocalizationBatch`): ``track``,
    ``leader_estimate``, ``leader_speed_mps``, :meth:`own_pose`; in SLAM mode ``slam`` (its
    :class:`~platoon_env.slam.FollowerSLAM`), ``last_result`` and :meth:`environment_map`."""

    def __init__(self, batch: LocalizationBatch, e: int, f: int) -> None:
        self._b, self._e, self._f = batch, e, f
        self.mode = batch.config.localization
        self.track = LeaderTrack(batch, e, f)

    @property
    def leader_estimate(self) -> np.ndarray:
        return self._b.leader_estimate[self._e, self._f]

    @property
    def leader_speed_mps(self) -> float:
        return float(self._b.leader_speed_mps[self._e, self._f])

    @property
    def slam(self):
        return self._b.slam[self._e][self._f]

    @property
    def last_result(self):
        return self._b.last_result[self._e][self._f]

    def own_pose(self, own_odom: np.ndarray, true_own: np.ndarray) -> np.ndarray:
        """Current own-pose estimate: the last scan's estimate carried forward by odometry (the true
        pose in ground-truth mode, the odometry in odometry mode)."""
        return self._b.own_pose(self._e, self._f, np.asarray(true_own, dtype=float), np.asarray(own_odom, dtype=float))

    def environment_map(self) -> tuple[np.ndarray, tuple[float, float, float, float], float] | None:
        """SLAM mode: the follower's environmental map: occupancy probability (row 0 at the bottom),
        its extent ``(xmin, xmax, ymin, ymax)`` [m] in the EM grid frame, and that frame's yaw [rad]
        relative to the common frame. None in the other modes or before the first scan."""
        slam = self.slam
        if slam is None or slam.env_map.is_empty:
            return None
        em = slam.env_map
        return em.probability(), em.extent_m, float(slam.grid_frame.yaw_rad)
