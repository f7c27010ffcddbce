"""The update of an estimator as one compiled call with the GIL released: :func:`slam_update`."""

from __future__ import annotations

import numpy as np
from numba import njit

from platoon_env.slam.fused.emstore import rebuild_bits, rebuild_centroids
from platoon_env.slam.fused.merge import Rays, merge_scan
from platoon_env.slam.fused.state import EMArrays
from platoon_env.slam.fused.track import to_world, track
from platoon_env.slam.kernels import scan_hits, scan_to_points

__all__ = ["slam_update"]


@njit(cache=True, inline="always")
def _sync_caches(state, em_version):
    """The b_E bitmap and the hit centroids rebuilt when the EM changed from Python (its version
    differs from the one they were built for) or they do not fit it."""
    em = state.em
    c = state.counters[0]
    if c.em_version == em_version and em.bits.shape[0] == em.logodds.shape[0] \
            and em.bits.shape[1] == (em.logodds.shape[1] + 63) >> 6:
        return
    grid = state.params.grid
    bits = rebuild_bits(em.logodds, np.float32(grid.l_occ))
    cent = rebuild_centroids(em.sums) if grid.has_sums else em.cent
    state.em = EMArrays(em.logodds, em.sums, bits, cent, em.origin)
    c.em_version = em_version


@njit(cache=True, inline="always")
def _rays(ranges, scanner, grid):
    """A scan's readings classified and projected into the robot frame (:class:`~.merge.Rays`)."""
    ends, is_hit, frac, n_hits = scan_to_points(ranges, scanner.cos, scanner.sin, scanner.mount_x, scanner.mount_y,
                                                scanner.min_range, scanner.max_range, grid.free_no_return,
                                                grid.free_margin, grid.surface_margin)
    return Rays(ends, is_hit, frac, n_hits)


@njit(cache=True, inline="always")
def _leader_step(state, ranges, odom):
    """Steps 3-4 of §3.1 (and the single robot's update): tracker 0 steps with the scan's returns (or
    is initialised), then the scan is merged into the EM at its pose; returns whether the EM grew.
    The guard merges no scan whose match it rejected, unless too many were rejected in a row (then
    the map must grow with the prediction: a place no earlier scan saw)."""
    p = state.params
    rays = _rays(ranges, state.leader, p.grid)
    track(state, np.int64(0), rays.ends[:rays.n_hits], odom)
    trk = state.trackers[0]
    if p.guard.enabled and state.out[0].rejected and trk.rejects < p.guard.merge_after:
        return False
    em, grew = merge_scan(state.em, rays, state.leader, trk.pose, p.grid, state.scratch, state.counters)
    state.em = em
    return grew


@njit(cache=True, inline="always")
def _own_step(state, ranges, odom):
    """Step 5 of §3.1: tracker 1 (the follower) steps with its own returns against the EM, which it
    does not change, except that with ``seed_own`` its first scan is merged at its known initial
    pose; returns whether the EM grew."""
    p = state.params
    own = state.own
    grew = False
    if p.seed_own and not state.trackers[1].initialised:
        em, grew = merge_scan(state.em, _rays(ranges, own, p.grid), own, state.trackers[1].pose, p.grid,
                              state.scratch, state.counters)
        state.em = em
    hits = scan_hits(ranges, own.cos, own.sin, own.mount_x, own.mount_y, own.min_range, own.max_range)
    track(state, np.int64(1), hits, odom)
    return grew


@njit(cache=True, nogil=True)
def slam_update(state, em_version, leader, leader_ranges, leader_odom, own, own_ranges, own_odom):
    """One update of the estimator whose :class:`~.state.KernelState` is ``state``, GIL released.

    With ``leader``: tracker 0 (the leader of a follower, or the single robot) steps with the
    returns of ``leader_ranges`` at odometry ``leader_odom`` (or is initialised) and that scan is
    merged into the EM at its pose (steps 3-4 of §3.1). With ``own``: tracker 1 (the follower
    itself) steps with the returns of ``own_ranges`` against the updated EM (step 5). ``em_version``
    is the EM's (bumped by every change from Python: the bitmap and the centroids are rebuilt when
    it differs from theirs). Returns whether the EM grew (``state.em`` then holds new arrays). The
    world pose of every initialised tracker is in ``state.out[t].track`` afterwards, stepped or not.
    """
    _sync_caches(state, em_version)
    for t in range(2):
        state.out[t].has = 0.0
    grew = False
    if leader:
        grew = _leader_step(state, leader_ranges, leader_odom)
    if own:
        grew_own = _own_step(state, own_ranges, own_odom)
        grew = grew or grew_own
    for t in range(2):
        trk = state.trackers[t]
        if trk.initialised:
            o = state.out[t]
            o.track_x, o.track_y, o.track_th = to_world(state.frame, trk.pose[0], trk.pose[1], trk.pose[2])
    return grew
