"""The two pose estimators: single-robot scan-to-map SLAM and the paper's per-follower SLAM (§3.1).

Neither knows about the simulator: they take range arrays and cumulative dead-reckoning poses.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from platoon_env.slam.alignment import GridFrame
from platoon_env.slam.config import SlamConfig
from platoon_env.slam.envmap import EnvironmentalMap
from platoon_env.slam.matching import MatchResult
from platoon_env.slam.measurement import build_measurement_map, effective_p_add
from platoon_env.slam.scan import ScanGeometry, scan_hits, scan_points
from platoon_env.slam.tracker import PoseTracker, as_pose

__all__ = ["ScanMatcherSLAM", "SlamStep", "FollowerSLAM", "FollowerUpdate"]


def _initial_frame(pose_world: np.ndarray, hits_xy_m: np.ndarray, config: SlamConfig) -> GridFrame:
    if not config.align_grid:
        return GridFrame(0.0, config.grid_offset_m)
    return GridFrame.from_scan(pose_world, hits_xy_m, 1.5 * config.cell_size_m, config.grid_offset_m)


def _to_world(match: MatchResult | None, frame: GridFrame) -> MatchResult | None:
    if match is None or (frame.yaw_rad == 0.0 and frame.offset_m == 0.0):
        return match
    return replace(match, pose=frame.to_world(match.pose), prediction=frame.to_world(match.prediction))


def _check_rng(rng) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return rng


def _check_config(config) -> SlamConfig:
    if config is None:
        return SlamConfig()
    if not isinstance(config, SlamConfig):
        raise TypeError(f"config must be a SlamConfig, got {type(config).__name__}")
    return config


def _check_geometry(geometry, what: str) -> ScanGeometry:
    if not isinstance(geometry, ScanGeometry):
        raise TypeError(f"{what} must be a ScanGeometry, got {type(geometry).__name__}")
    return geometry


@dataclass(frozen=True, eq=False)
class SlamStep:
    """Result of :meth:`ScanMatcherSLAM.update`: the pose estimate and the match behind it
    (``match`` is None on the first scan, which only initialises the EM)."""

    pose: np.ndarray
    match: MatchResult | None

    @property
    def lam(self) -> float:
        return 0.0 if self.match is None else self.match.lam

    @property
    def accepted(self) -> bool:
        return False if self.match is None else self.match.accepted


class ScanMatcherSLAM:
    """Single-robot SLAM with the paper's machinery: per scan, predict ``estimate ⊕ odometry
    increment``, match the scan's measurement map against the EM (eqs. 2-5), then merge the
    measurement map built at the estimate into the EM (eqs. 1, 6-7).

    Args:
        config: SLAM parameters (None: the paper's, ``SlamConfig()``).
        geometry: the scanner.
        rng: the generator candidate poses are drawn from.
    """

    def __init__(self, config: SlamConfig | None, geometry: ScanGeometry, *, rng: np.random.Generator) -> None:
        self.geometry = _check_geometry(geometry, "geometry")
        self.config = _check_config(config)
        self._rng = _check_rng(rng)
        self._p_add = effective_p_add(self.config, self.geometry)
        self._initial = np.zeros(3)
        self.reset(np.zeros(3))

    def reset(self, initial_pose=(0.0, 0.0, 0.0), rng: np.random.Generator | None = None) -> None:
        """Forget the map; the next scan is taken at ``initial_pose`` and initialises the EM."""
        self._initial = as_pose(initial_pose, "initial_pose")
        if rng is not None:
            self._rng = _check_rng(rng)
        self.env_map = EnvironmentalMap(self.config, offset_m=self.config.grid_offset_m)
        self.grid_frame = GridFrame(0.0, self.config.grid_offset_m)
        self._tracker: PoseTracker | None = None

    @property
    def pose(self) -> np.ndarray:
        """Current estimate (the initial pose before the first scan)."""
        return self._initial.copy() if self._tracker is None else self.grid_frame.to_world(self._tracker.pose)

    def update(self, ranges_m, odom_pose) -> SlamStep:
        """Process one scan with the cumulative dead-reckoning pose ``odom_pose`` at that scan."""
        pts = scan_points(ranges_m, self.geometry, self.config)
        match = None
        if self._tracker is None:
            self.grid_frame = _initial_frame(self._initial, pts.hits_xy_m, self.config)
            self._tracker = PoseTracker(self.grid_frame.to_grid(self._initial), odom_pose)
        else:
            match = self._tracker.step(odom_pose, pts.hits_xy_m, self.env_map, self.config, self._rng)
        self.env_map.merge(build_measurement_map(pts, self._tracker.pose, self.config, self._p_add))
        self.env_map.add_hits(pts.hits_xy_m, self._tracker.pose)
        return SlamStep(self.pose, _to_world(match, self.grid_frame))


@dataclass(frozen=True, eq=False)
class FollowerUpdate:
    """Result of :meth:`FollowerSLAM.update`.

    ``leader_match`` / ``own_match`` are None when that match did not run (first update: the known
    initial poses are returned; a missing leader message: the leader pose is kept).
    """

    leader_pose: np.ndarray
    own_pose: np.ndarray
    leader_match: MatchResult | None
    own_match: MatchResult | None

    @property
    def leader_lambda(self) -> float:
        return 0.0 if self.leader_match is None else self.leader_match.lam

    @property
    def own_lambda(self) -> float:
        return 0.0 if self.own_match is None else self.own_match.lam

    @property
    def leader_accepted(self) -> bool:
        return False if self.leader_match is None else self.leader_match.accepted

    @property
    def own_accepted(self) -> bool:
        return False if self.own_match is None else self.own_match.accepted


class FollowerSLAM:
    """One follower's estimator, the five steps of §3.1 per scan period:

    1. (caller) receive the leader's scan and odometry;
    2. build the LMM from the leader's scan and the FMM from the follower's own scan (eq. 1);
    3. leader pose = best of the candidates around the leader's dead-reckoning prediction, scored
       by matching the LMM against the EM (eqs. 2-5);
    4. EM ← EM ⊕ LMM (Bayes filter, eqs. 6-7, overlapping cells only);
    5. own pose = the same matching of the FMM against the *new* EM. The FMM is not merged.

    In step 2 only the returns of the FMM are needed (b_M of eq. 3); the LMM's free cells are traced
    once, at the estimated leader pose, for step 4. Poses in and out are in the common frame of
    :meth:`reset`; the EM lives in ``grid_frame`` (the common frame shifted by
    ``SlamConfig.grid_offset_m``, and rotated if ``align_grid``); ``env_map.extent_m`` is in the
    map frame (the common frame, rotated by ``grid_frame.yaw_rad`` if ``align_grid``).

    Args:
        config: SLAM parameters (None: the paper's, ``SlamConfig()``).
        leader_geometry: the leader's scanner.
        rng: the generator candidate poses are drawn from.
        own_geometry: the follower's scanner (default: same as the leader's).
    """

    def __init__(self, config: SlamConfig | None, leader_geometry: ScanGeometry, *, rng: np.random.Generator,
                 own_geometry: ScanGeometry | None = None) -> None:
        self.leader_geometry = _check_geometry(leader_geometry, "leader_geometry")
        self.own_geometry = self.leader_geometry if own_geometry is None \
            else _check_geometry(own_geometry, "own_geometry")
        self.config = _check_config(config)
        self._rng = _check_rng(rng)
        self._leader_p_add = effective_p_add(self.config, self.leader_geometry)
        self.reset(np.zeros(3), np.zeros(3))

    def reset(self, own_pose0, leader_pose0, rng: np.random.Generator | None = None) -> None:
        """Forget the map. ``own_pose0`` and ``leader_pose0`` are the known poses, in the common
        frame, at the first update (whose leader scan initialises the EM)."""
        self._own0 = as_pose(own_pose0, "own_pose0")
        self._leader0 = as_pose(leader_pose0, "leader_pose0")
        if rng is not None:
            self._rng = _check_rng(rng)
        self.env_map = EnvironmentalMap(self.config, offset_m=self.config.grid_offset_m)
        self.grid_frame = GridFrame(0.0, self.config.grid_offset_m)
        self._leader: PoseTracker | None = None
        self._own: PoseTracker | None = None
        self._track: list[np.ndarray] = []
        self.last_update: FollowerUpdate | None = None

    @property
    def leader_pose(self) -> np.ndarray:
        """Leader pose estimate in the common frame."""
        return self._leader0.copy() if self._leader is None else self.grid_frame.to_world(self._leader.pose)

    @property
    def own_pose(self) -> np.ndarray:
        """Own pose estimate in the common frame."""
        return self._own0.copy() if self._own is None else self.grid_frame.to_world(self._own.pose)

    @property
    def leader_track(self) -> np.ndarray:
        """``(k, 3)`` estimated leader pose (common frame) at every update with a leader message."""
        return np.array(self._track, dtype=np.float64).reshape(-1, 3)

    def update(self, leader_ranges, leader_odom_pose, own_ranges, own_odom_pose) -> FollowerUpdate:
        """Steps 2-5 for one scan period. Pass ``leader_ranges = leader_odom_pose = None`` when the
        leader's message was lost: steps 3-4 are skipped and the leader pose is kept."""
        cfg = self.config
        have_leader = leader_ranges is not None
        if have_leader != (leader_odom_pose is not None):
            raise ValueError("leader_ranges and leader_odom_pose must be given together (or both None)")
        leader_match = own_match = None
        own_hits = scan_hits(own_ranges, self.own_geometry)  # FMM returns (b_M of eq. 3 only)
        if have_leader:
            lmm_pts = scan_points(leader_ranges, self.leader_geometry, cfg)
            if self._leader is None:
                if self._own is None:  # the very first update: orient the EM grid
                    self.grid_frame = _initial_frame(self._leader0, lmm_pts.hits_xy_m, cfg)
                self._leader = PoseTracker(self.grid_frame.to_grid(self._leader0), leader_odom_pose)
            else:
                leader_match = self._leader.step(leader_odom_pose, lmm_pts.hits_xy_m, self.env_map, cfg,
                                                 self._rng)
            self.env_map.merge(build_measurement_map(lmm_pts, self._leader.pose, cfg, self._leader_p_add))
            self.env_map.add_hits(lmm_pts.hits_xy_m, self._leader.pose)
            self._track.append(self.leader_pose)
        if self._own is None:
            self._own = PoseTracker(self.grid_frame.to_grid(self._own0), own_odom_pose)
        else:
            own_match = self._own.step(own_odom_pose, own_hits, self.env_map, cfg, self._rng)
        self.last_update = FollowerUpdate(self.leader_pose, self.own_pose,
                                          _to_world(leader_match, self.grid_frame),
                                          _to_world(own_match, self.grid_frame))
        return self.last_update

    def update_own(self, own_ranges, own_odom_pose) -> np.ndarray:
        """Step 5 only, for a scan period whose leader message was lost: returns the own pose
        (``last_update`` holds the full :class:`FollowerUpdate`). Same as
        ``update(None, None, own_ranges, own_odom_pose).own_pose``."""
        return self.update(None, None, own_ranges, own_odom_pose).own_pose
