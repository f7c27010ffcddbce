"""The two pose estimators: single-robot scan-to-map SLAM and the paper's per-follower SLAM (§3.1).

Neither knows about the simulator: they take range arrays and cumulative dead-reckoning poses.

An update runs as one compiled call with the GIL released (:mod:`platoon_env.slam.fused`), so the
updates of different estimators can run in threads (each with its own generator; an estimator's
generator is locked during its update). ``ScanMatcherSLAM`` with ``SlamConfig.front_end ==
"correlative"`` runs the correlative front end (:class:`~platoon_env.slam.submaps.SubmapSLAM`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from platoon_env.slam import fused
from platoon_env.slam._se2 import compose3, relative3
from platoon_env.slam.alignment import GridFrame
from platoon_env.slam.config import SlamConfig
from platoon_env.slam.envmap import EnvironmentalMap
from platoon_env.slam.matching import MatchResult
from platoon_env.slam.measurement import effective_p_add
from platoon_env.slam.scan import ScanGeometry, scan_points

__all__ = ["ScanMatcherSLAM", "SlamStep", "FollowerSLAM", "FollowerUpdate"]


def _initial_frame(pose_world: np.ndarray, hits_xy_m: np.ndarray, config: SlamConfig) -> GridFrame:
    if not config.align_grid:
        return GridFrame(0.0, config.grid_offset_m)
    return GridFrame.from_scan(pose_world, hits_xy_m, 1.5 * config.cell_size_m, config.grid_offset_m)


def as_pose(value, what: str) -> np.ndarray:
    """``value`` as a finite float64 ``(3,)`` pose (a copy); raises ValueError naming ``what``
    otherwise."""
    p = np.array(value, dtype=np.float64)
    if p.shape != (3,) or not (math.isfinite(p[0]) and math.isfinite(p[1]) and math.isfinite(p[2])):
        raise ValueError(f"{what} must be a finite (x, y, theta) pose, got {value!r}")
    return p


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


def _odometry(value) -> np.ndarray:
    """``value`` as a writable float64 ``(3,)`` pose for the fused kernel; ValueError as
    :func:`as_pose`."""
    p = np.asarray(value, dtype=np.float64)
    if p.shape != (3,) or not (math.isfinite(p[0]) and math.isfinite(p[1]) and math.isfinite(p[2])):
        raise ValueError(f"odometry pose must be a finite (x, y, theta) pose, got {value!r}")
    return p if p.flags.writeable and p.flags.c_contiguous else p.copy()


def _ranges(geometry: ScanGeometry, ranges_m) -> np.ndarray:
    """:meth:`ScanGeometry.check_ranges`, and writable: a read-only array is a different numba
    type, whose first use would compile the whole kernel again."""
    r = geometry.check_ranges(ranges_m)
    return r if r.flags.writeable else r.copy()


def _match_result(core, t: int, row, guard: bool) -> MatchResult:
    """The :class:`MatchResult` of tracker ``t``'s output ``row`` (:class:`~platoon_env.slam.fused.OutRow`,
    world frame)."""
    nan = math.nan
    return MatchResult._of(core.pose_of(t, fused.POSE), core.pose_of(t, fused.PREDICTION), row.lam,
                           row.lam_prediction, row.accepted != 0.0, int(row.n_points), int(row.n_scored),
                           row.recovered != 0.0, row.refined != 0.0, row.sigma if guard else nan,
                           row.quality if guard else nan, row.rejected != 0.0)


def _scanner(config: SlamConfig, geometry: ScanGeometry):
    return fused.scanner_of(geometry, effective_p_add(config, geometry), config.maps.p_hit_max)


_NO_ODOM = np.zeros(3)


@dataclass(frozen=True, eq=False)
class SlamStep:
    """Result of :meth:`ScanMatcherSLAM.update`: the pose estimate and the match behind it
    (``match`` is None on the first scan, which only initialises the EM). ``uncertainty_m``: 1-sigma
    position uncertainty [m] of ``pose`` (0 at the known first pose; NaN without
    ``SlamConfig.guard``)."""

    pose: np.ndarray
    match: MatchResult | None
    uncertainty_m: float = math.nan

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
        self.submap_slam = None
        if self.config.front_end == "correlative":
            from platoon_env.slam.submaps import SubmapSLAM

            self.submap_slam = SubmapSLAM(self.config, self.geometry)
        self._core = None
        if self.submap_slam is None:
            scanner = _scanner(self.config, self.geometry)
            self._core = fused.FusedCore(self.config, scanner, scanner, self._rng)
        self._initial = np.zeros(3)
        self.reset(np.zeros(3))

    def reset(self, initial_pose=(0.0, 0.0, 0.0), rng: np.random.Generator | None = None) -> None:
        """Forget the map; the next scan is taken at ``initial_pose`` and initialises the EM."""
        self._initial = as_pose(initial_pose, "initial_pose")
        if rng is not None:
            self._rng = _check_rng(rng)
            if self._core is not None:
                self._core.set_rng(self._rng)
        self.env_map = EnvironmentalMap(self.config, offset_m=self.config.grid_offset_m)
        self.grid_frame = GridFrame(0.0, self.config.grid_offset_m)
        if self._core is not None:
            self._core.clear(self.grid_frame)
        if self.submap_slam is not None:
            self.grid_frame = GridFrame(0.0, 0.0)
            self.submap_slam.reset(self._initial)

    def trajectory(self) -> np.ndarray | None:
        """With ``front_end="correlative"``: the ``(n, 3)`` estimate of every scan so far, optimised
        with every loop closure (common frame); None for the candidate front end (whose estimates
        are final when made)."""
        return None if self.submap_slam is None else self.submap_slam.trajectory()

    def rendered_map(self) -> EnvironmentalMap:
        """The EM: with ``front_end="correlative"`` re-rendered from every scan at its optimised pose
        (:meth:`SubmapSLAM.render`), else ``env_map``."""
        return self.env_map if self.submap_slam is None else self.submap_slam.render()

    @property
    def pose(self) -> np.ndarray:
        """Current estimate (the initial pose before the first scan)."""
        if self.submap_slam is not None:
            return self.submap_slam.pose
        core = self._core
        return self.grid_frame.to_world(core.pose(0)) if core.init[0] else self._initial.copy()

    def update(self, ranges_m, odom_pose, odometry_known: bool = True) -> SlamStep:
        """Process one scan with the cumulative dead-reckoning pose ``odom_pose`` at that scan.

        ``odometry_known=False``: the odometry step since the previous scan is unknown (an
        implausible jump of a logged odometry): the prediction is the previous pose, searched with
        the recovery search's spread (``SlamConfig.recovery_search``; the correlative front end:
        its ``csm.recover_*`` window), the uncertainty grown by that spread."""
        if self.submap_slam is not None:
            return self._update_submaps(ranges_m, odom_pose, odometry_known)
        core = self._core
        r = _ranges(self.geometry, ranges_m)
        odom = _odometry(odom_pose)
        first = not core.init[0]
        if first:
            if self.config.align_grid:
                self.grid_frame = _initial_frame(self._initial, scan_points(r, self.geometry, self.config).hits_xy_m,
                                                 self.config)
                core.set_frame(self.grid_frame)
            core.pose(0)[:] = as_pose(self.grid_frame.to_grid(self._initial), "initial pose")
        if odometry_known or first:
            row = core.run(self.env_map, True, r, odom, False, r, _NO_ODOM)[0]
        else:
            row = core.run_without_odometry(self.env_map, r, odom)
        guard = self.config.guard.enabled
        sigma = (0.0 if first else row.sigma) if guard else math.nan
        return SlamStep(core.pose_of(0, fused.TRACK), None if first else _match_result(core, 0, row, guard), sigma)

    def _update_submaps(self, ranges_m, odom_pose, odometry_known: bool = True) -> SlamStep:
        """:meth:`update` with the correlative front end (:class:`SubmapSLAM`); the match's ``lam`` is
        its quality (mean likelihood-field value at the returns, 0..1)."""
        first = not self.submap_slam.poses
        st = self.submap_slam.update(_ranges(self.geometry, ranges_m), _odometry(odom_pose), odometry_known)
        if first:
            return SlamStep(st.pose, None, 0.0)
        m = MatchResult._of(st.pose.copy(), st.prediction, st.quality, math.nan, st.accepted, 0, 0, st.recovered,
                            False, st.uncertainty_m, st.quality, st.rejected)
        return SlamStep(st.pose, m, st.uncertainty_m)


@dataclass(frozen=True, eq=False)
class FollowerUpdate:
    """Result of :meth:`FollowerSLAM.update`.

    ``leader_match`` / ``own_match`` are None when that match did not run (first update: the known
    initial poses are returned; a missing leader message: the leader pose is kept).
    ``own_uncertainty_m`` / ``leader_uncertainty_m``: 1-sigma position uncertainty [m] of the own
    estimate and of the newest leader estimate (``SlamConfig.guard``; NaN without it). While leader
    messages are lost the leader's grows by the distance it drove per scan in its last message (the
    kept estimate falls behind the moving leader).
    """

    leader_pose: np.ndarray
    own_pose: np.ndarray
    leader_match: MatchResult | None
    own_match: MatchResult | None
    own_uncertainty_m: float = math.nan
    leader_uncertainty_m: float = math.nan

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

    Thread safety: updates of different instances may run concurrently (the compiled update
    releases the GIL and shares no state); one instance must not be updated from two threads at
    once. The generator is locked (``rng.bit_generator.lock``) during an update, so instances that
    share one generator are serialised, in whatever order the threads come.

    Args:
        config: SLAM parameters (None: the paper's, ``SlamConfig()``).
        leader_geometry: the scanner of the scans the leader broadcasts.
        rng: the generator candidate poses are drawn from (the update draws from its bit
            generator directly, exactly what ``rng.random()`` would return).
        own_geometry: the follower's own scanner (default: the leader's). The two may differ in
            everything (beam count, field of view, range limits, mount): each scan is read with its
            own laser, and the p_add of eq. (1) follows each laser's beam spacing.
    """

    def __init__(self, config: SlamConfig | None, leader_geometry: ScanGeometry, *, rng: np.random.Generator,
                 own_geometry: ScanGeometry | None = None) -> None:
        self.leader_geometry = _check_geometry(leader_geometry, "leader_geometry")
        self.own_geometry = self.leader_geometry if own_geometry is None \
            else _check_geometry(own_geometry, "own_geometry")
        self.config = _check_config(config)
        self._rng = _check_rng(rng)
        # the own scan's p_add matters only for seed_own_scan (matching uses its returns alone)
        self._core = fused.FusedCore(self.config, _scanner(self.config, self.leader_geometry),
                                     _scanner(self.config, self.own_geometry), self._rng)
        self.reset(np.zeros(3), np.zeros(3))

    def reset(self, own_pose0, leader_pose0, rng: np.random.Generator | None = None, *,
              leader_odom0=None) -> None:
        """Forget the map. ``own_pose0`` and ``leader_pose0`` are the known poses, in the common
        frame, at the first update (whose leader scan initialises the EM). ``leader_odom0``: the
        leader's odometry reading when it was at ``leader_pose0``; given, the first leader message to
        arrive is placed where the leader's odometry since says (with the first messages lost, the
        leader may have set off; :attr:`platoon_env.config.CommsSpec.reliable_start` avoids that)."""
        self._own0 = as_pose(own_pose0, "own_pose0")
        self._leader0 = as_pose(leader_pose0, "leader_pose0")
        self._leader_odom0 = None if leader_odom0 is None else as_pose(leader_odom0, "leader_odom0")
        if rng is not None:
            self._rng = _check_rng(rng)
            self._core.set_rng(self._rng)
        self.env_map = EnvironmentalMap(self.config, offset_m=self.config.grid_offset_m)
        self.grid_frame = GridFrame(0.0, self.config.grid_offset_m)
        self._track: list[np.ndarray] = []
        self.last_update: FollowerUpdate | None = None
        self._leader_sigma = 0.0  # [m] of the newest leader estimate, when it was made
        self._leader_step_m = 0.0  # [m] the leader's odometry increment of its newest message
        self._leader_odom: np.ndarray | None = None
        self._missed = 0  # leader messages lost since the newest
        self._core.clear(self.grid_frame)

    def _leader_start(self, leader_odom) -> np.ndarray:
        """The leader's pose when it sent the first message to arrive (odometry ``leader_odom``)."""
        if self._leader_odom0 is None:
            return self._leader0
        return compose3(self._leader0, relative3(self._leader_odom0, _odometry(leader_odom)))

    def _pose_of(self, t: int, pose0: np.ndarray) -> np.ndarray:
        core = self._core
        return self.grid_frame.to_world(core.pose(t)) if core.init[t] else pose0.copy()

    @property
    def leader_pose(self) -> np.ndarray:
        """Leader pose estimate in the common frame."""
        return self._pose_of(0, self._leader0)

    @property
    def own_pose(self) -> np.ndarray:
        """Own pose estimate in the common frame."""
        return self._pose_of(1, self._own0)

    @property
    def leader_track(self) -> np.ndarray:
        """``(k, 3)`` estimated leader pose (common frame) at every update with a leader message."""
        return np.array(self._track, dtype=np.float64).reshape(-1, 3)

    def update(self, leader_ranges, leader_odom_pose, own_ranges, own_odom_pose) -> FollowerUpdate:
        """Steps 2-5 for one scan period. Pass ``leader_ranges = leader_odom_pose = None`` when the
        leader's message was lost: steps 3-4 are skipped and the leader pose is kept."""
        have_leader = leader_ranges is not None
        if have_leader != (leader_odom_pose is not None):
            raise ValueError("leader_ranges and leader_odom_pose must be given together (or both None)")
        core = self._core
        own_r = _ranges(self.own_geometry, own_ranges)
        leader_first = own_first = False
        if have_leader:
            lead_r = _ranges(self.leader_geometry, leader_ranges)
            lead_odom = _odometry(leader_odom_pose)
            if not core.init[0]:
                leader_first = True
                start = self._leader_start(lead_odom)
                if not core.init[1] and self.config.align_grid:  # the very first update
                    hits = scan_points(lead_r, self.leader_geometry, self.config).hits_xy_m
                    self.grid_frame = _initial_frame(start, hits, self.config)
                    core.set_frame(self.grid_frame)
                core.pose(0)[:] = self.grid_frame.to_grid(start)
        else:
            lead_r, lead_odom = own_r, _NO_ODOM
        own_odom = _odometry(own_odom_pose)
        if not core.init[1]:
            own_first = True
            core.pose(1)[:] = self.grid_frame.to_grid(self._own0)
        lead, own = core.run(self.env_map, have_leader, lead_r, lead_odom, True, own_r, own_odom)
        if have_leader:
            self._track.append(core.pose_of(0, fused.TRACK))
        leader_pose = core.pose_of(0, fused.TRACK) if core.init[0] else self._leader0.copy()
        guard = self.config.guard.enabled
        own_sigma = lead_sigma = math.nan
        if guard:
            own_sigma = 0.0 if own_first else own.sigma
            lead_sigma = self._leader_uncertainty(have_leader, leader_first, lead, lead_odom)
        self.last_update = FollowerUpdate(
            leader_pose, core.pose_of(1, fused.TRACK),
            None if not have_leader or leader_first else _match_result(core, 0, lead, guard),
            None if own_first else _match_result(core, 1, own, guard), own_sigma, lead_sigma)
        return self.last_update

    def _leader_uncertainty(self, have_leader: bool, leader_first: bool, lead, lead_odom) -> float:
        """1-sigma [m] of the newest leader estimate: the match's; with messages lost, grown by the
        distance the leader drove per scan in its last message, once per lost message."""
        if have_leader:
            if self._leader_odom is not None:
                self._leader_step_m = math.hypot(lead_odom[0] - self._leader_odom[0],
                                                 lead_odom[1] - self._leader_odom[1])
            self._leader_odom = np.array(lead_odom, dtype=np.float64)
            self._leader_sigma = 0.0 if leader_first else lead.sigma
            self._missed = 0
            return self._leader_sigma
        if self._leader_odom is None:  # no message yet: the known initial pose, and the leader may move
            self._missed += 1
            return 0.0
        self._missed += 1
        return math.hypot(self._leader_sigma, self._missed * self._leader_step_m)

    def update_own(self, own_ranges, own_odom_pose) -> np.ndarray:
        """Step 5 only, for a scan period whose leader message was lost: returns the own pose
        (``last_update`` holds the full :class:`FollowerUpdate`). Same as
        ``update(None, None, own_ranges, own_odom_pose).own_pose``."""
        return self.update(None, None, own_ranges, own_odom_pose).own_pose
