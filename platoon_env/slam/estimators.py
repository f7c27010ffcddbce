"""The two pose estimators: single-robot scan-to-map SLAM and the paper's per-follower SLAM (§3.1).

Neither knows about the simulator: they take range arrays and cumulative dead-reckoning poses.

An update runs as one compiled call with the GIL released (:mod:`platoon_env.slam.fused`), so the
updates of different estimators can run in threads (each with its own generator; an estimator's
generator is locked during its update). ``ScanMatcherSLAM`` with ``SlamConfig.front_end ==
"correlative"`` runs the correlative front end (:class:`~platoon_env.slam.submaps.SubmapSLAM`).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from platoon_env.slam import fused
from platoon_env.slam.alignment import GridFrame
from platoon_env.slam.config import SlamConfig
from platoon_env.slam.envmap import EnvironmentalMap
from platoon_env.slam.matching import MatchResult, halton_points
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


def _match_result(v: list, guard: bool) -> MatchResult:
    """The :class:`MatchResult` of one output row of :func:`fused.slam_update` (as a list; world
    frame)."""
    nan = math.nan
    return MatchResult._of(np.array(v[fused.O_POSE:fused.O_POSE + 3]), np.array(v[fused.O_PRED:fused.O_PRED + 3]),
                           v[fused.O_LAM], v[fused.O_LAM_PRED], v[fused.O_ACCEPTED] != 0.0, int(v[fused.O_N_POINTS]),
                           int(v[fused.O_N_SCORED]), v[fused.O_RECOVERED] != 0.0, v[fused.O_REFINED] != 0.0,
                           v[fused.O_SIGMA] if guard else nan, v[fused.O_QUALITY] if guard else nan,
                           v[fused.O_REJECTED] != 0.0)


class _FusedCore:
    """What :func:`fused.slam_update` needs besides the scans, preallocated per estimator: packed
    parameters, Halton points, the two trackers' state and output rows, scratch, the generator's C
    interface (and its lock, held during the call). See :mod:`platoon_env.slam.fused`."""

    def __init__(self, config: SlamConfig, rng: np.random.Generator) -> None:
        self.fp, self.ip = fused.pack_params(config)
        halton = [halton_points(config.search.n_candidates - 1)]
        if config.recovery.lambda_ratio > 0.0 or config.guard.enabled:
            halton.append(halton_points(config.recovery_search.n_candidates - 1))
        self.halton = np.ascontiguousarray(np.concatenate(halton))
        self.tstate = np.zeros((2, fused.T_REC + config.recovery.history))
        self.trk = self.tstate[:, :fused.T_OUT]  # views
        self.out = self.tstate[:, fused.T_OUT:fused.T_REC]
        self.istate = np.zeros(fused.N_ISTATE, dtype=np.int64)
        self.addr = np.zeros(3, dtype=np.int64)
        self.addr[fused.A_NDTRI] = fused.NDTRI_ADDRESS
        self.no_sums = np.zeros((0, 0, 3))
        self.work = np.zeros(fused.work_size(config.window_cells), dtype=np.int32)
        self.bits = np.zeros((0, 0), dtype=np.uint64)
        self.cent = np.zeros((0, 0, 2))
        self.em: EnvironmentalMap | None = None
        self.init = [False, False]  # trackers initialised (mirrors tstate[:, 6])
        self.set_rng(rng)

    def set_rng(self, rng: np.random.Generator) -> None:
        self.rng = rng  # keeps the bit generator (whose state the addresses point into) alive
        self.addr[fused.A_RNG_FN], self.addr[fused.A_RNG_STATE] = fused.rng_addresses(rng)
        lock = getattr(rng.bit_generator, "lock", None)
        self.lock = lock if lock is not None else threading.Lock()

    def __getstate__(self) -> dict:
        # a copy (deepcopy, pickle) must draw from its own generator: the C addresses are
        # re-taken from the copied generator, never copied
        # (and the views into tstate are made anew)
        state = self.__dict__.copy()
        for key in ("lock", "trk", "out"):
            del state[key]
        state["addr"] = np.zeros_like(self.addr)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.trk = self.tstate[:, :fused.T_OUT]
        self.out = self.tstate[:, fused.T_OUT:fused.T_REC]
        self.addr[fused.A_NDTRI] = fused.NDTRI_ADDRESS
        self.set_rng(self.rng)

    def set_frame(self, frame: GridFrame) -> None:
        self.fp[fused.F_FRAME_OFFSET] = frame.offset_m
        self.fp[fused.F_FRAME_YAW] = frame.yaw_rad
        self.fp[fused.F_FRAME_COS] = frame._c
        self.fp[fused.F_FRAME_SIN] = frame._s

    def clear(self, frame: GridFrame) -> None:
        self.tstate[:] = 0.0
        self.istate[fused.R_COUNT:] = 0  # the scratch tags and stamps keep counting up (never reused)
        self.istate[fused.K_VERSION] = -1  # a new EM: the bitmap is rebuilt
        self.init = [False, False]
        self.set_frame(frame)

    def run(self, em: EnvironmentalMap, merge_scan: bool, m_scan, m_ranges, m_odom, match_only: bool, o_scan,
            o_ranges, o_odom) -> list:
        """One :func:`fused.slam_update` (GIL released inside), adopting a grown EM; returns the
        two output rows as lists."""
        sums = em._sums if em._sums is not None else self.no_sums
        if em is not self.em:  # not the map the bitmap was built for
            self.em = em
            self.istate[fused.K_VERSION] = -1
        with self.lock:
            lo, sums, self.bits, self.cent, grew = fused.slam_update(
                em._logodds, sums, self.bits, self.cent, em._origin, em._version, self.tstate, self.istate,
                self.fp, self.ip, self.halton, self.work, self.addr, merge_scan, m_scan, m_ranges, m_odom,
                match_only, o_scan, o_ranges, o_odom)
        if grew:
            em._adopt(lo, sums)
        if merge_scan:
            self.init[0] = True
        if match_only:
            self.init[1] = True
        return self.out.tolist()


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
        self._core = _FusedCore(self.config, self._rng) if self.submap_slam is None else None
        if self._core is not None:
            self._scan = fused.scanner_params(self.geometry, self._p_add, self.config.maps.p_hit_max)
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
        return self.grid_frame.to_world(core.trk[0, :3]) if core.init[0] else self._initial.copy()

    def update(self, ranges_m, odom_pose) -> SlamStep:
        """Process one scan with the cumulative dead-reckoning pose ``odom_pose`` at that scan."""
        if self.submap_slam is not None:
            return self._update_submaps(ranges_m, odom_pose)
        core = self._core
        r = _ranges(self.geometry, ranges_m)
        odom = _odometry(odom_pose)
        first = not core.init[0]
        if first:
            if self.config.align_grid:
                self.grid_frame = _initial_frame(self._initial, scan_points(r, self.geometry, self.config).hits_xy_m,
                                                 self.config)
                core.set_frame(self.grid_frame)
            core.trk[0, :3] = as_pose(self.grid_frame.to_grid(self._initial), "initial pose")
        row = core.run(self.env_map, True, self._scan, r, odom, False, self._scan, r, _NO_ODOM)[0]
        guard = self.config.guard.enabled
        sigma = (0.0 if first else row[fused.O_SIGMA]) if guard else math.nan
        return SlamStep(np.array(row[fused.O_TRACK:fused.O_TRACK + 3]), None if first else _match_result(row, guard),
                        sigma)

    def _update_submaps(self, ranges_m, odom_pose) -> SlamStep:
        """:meth:`update` with the correlative front end (:class:`SubmapSLAM`); the match's ``lam`` is
        its quality (mean likelihood-field value at the returns, 0..1)."""
        first = not self.submap_slam.poses
        st = self.submap_slam.update(_ranges(self.geometry, ranges_m), _odometry(odom_pose))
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
        leader_geometry: the leader's scanner.
        rng: the generator candidate poses are drawn from (the update draws from its bit
            generator directly, exactly what ``rng.random()`` would return).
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
        self._core = _FusedCore(self.config, self._rng)
        self._leader_scan = fused.scanner_params(self.leader_geometry, self._leader_p_add, self.config.maps.p_hit_max)
        # the own scan's p_add matters only for seed_own_scan (matching uses its returns alone)
        self._own_scan = fused.scanner_params(self.own_geometry, effective_p_add(self.config, self.own_geometry),
                                              self.config.maps.p_hit_max)
        self.reset(np.zeros(3), np.zeros(3))

    def reset(self, own_pose0, leader_pose0, rng: np.random.Generator | None = None) -> None:
        """Forget the map. ``own_pose0`` and ``leader_pose0`` are the known poses, in the common
        frame, at the first update (whose leader scan initialises the EM)."""
        self._own0 = as_pose(own_pose0, "own_pose0")
        self._leader0 = as_pose(leader_pose0, "leader_pose0")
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

    def _pose_of(self, t: int, pose0: np.ndarray) -> np.ndarray:
        core = self._core
        return self.grid_frame.to_world(core.trk[t, :3]) if core.init[t] else pose0.copy()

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
                if not core.init[1] and self.config.align_grid:  # the very first update
                    hits = scan_points(lead_r, self.leader_geometry, self.config).hits_xy_m
                    self.grid_frame = _initial_frame(self._leader0, hits, self.config)
                    core.set_frame(self.grid_frame)
                core.trk[0, :3] = self.grid_frame.to_grid(self._leader0)
        else:
            lead_r, lead_odom = own_r, _NO_ODOM
        own_odom = _odometry(own_odom_pose)
        if not core.init[1]:
            own_first = True
            core.trk[1, :3] = self.grid_frame.to_grid(self._own0)
        lead, own = core.run(self.env_map, have_leader, self._leader_scan, lead_r, lead_odom, True, self._own_scan,
                             own_r, own_odom)
        t0, t1 = fused.O_TRACK, fused.O_TRACK + 3
        if have_leader:
            self._track.append(np.array(lead[t0:t1]))
        leader_pose = np.array(lead[t0:t1]) if core.init[0] else self._leader0.copy()
        guard = self.config.guard.enabled
        own_sigma = lead_sigma = math.nan
        if guard:
            own_sigma = 0.0 if own_first else own[fused.O_SIGMA]
            lead_sigma = self._leader_uncertainty(have_leader, leader_first, lead, lead_odom)
        self.last_update = FollowerUpdate(
            leader_pose, np.array(own[t0:t1]),
            None if not have_leader or leader_first else _match_result(lead, guard),
            None if own_first else _match_result(own, guard), own_sigma, lead_sigma)
        return self.last_update

    def _leader_uncertainty(self, have_leader: bool, leader_first: bool, lead: list, lead_odom) -> float:
        """1-sigma [m] of the newest leader estimate: the match's; with messages lost, grown by the
        distance the leader drove per scan in its last message, once per lost message."""
        if have_leader:
            if self._leader_odom is not None:
                self._leader_step_m = math.hypot(lead_odom[0] - self._leader_odom[0],
                                                 lead_odom[1] - self._leader_odom[1])
            self._leader_odom = np.array(lead_odom, dtype=np.float64)
            self._leader_sigma = 0.0 if leader_first else lead[fused.O_SIGMA]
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
