"""Never drive blind, never drive into what the own laser sees: the speed governor.

Two limits on a follower's forward speed, both from what it knows (its observation), none from
the true state:

- **known track**: the target path ends at the newest leader pose the follower has; past it the
  follower would drive on a guess. It may only go as fast as lets it stop
  ``track_end_margin_m`` before that end: ``v <= sqrt(2 a (remaining - margin))``. When messages
  stop (loss, outage, latency) it slows to a stop there and resumes when the track grows again.
- **own scan** (time to collision, as f1tenth's safety checks do): ``forward_clearance_m`` is how
  far its disc can move straight ahead before touching a return of its latest scan. It may only
  go as fast as lets it stop ``standoff_m`` short of that and reach it no sooner than ``ttc_s``:
  ``v <= min(sqrt(2 a (clearance - standoff)), (clearance - standoff) / ttc)``.

**Never drive on a clearance it cannot see.** The clearance the governor plans with is the one
the follower can vouch for (:func:`vouched_clearance`, the record's ``forward_clearance_m``):

1. a follower that knows it is lost stops: with SLAM, when its own-pose uncertainty exceeds
   ``SafetySpec.max_pose_sigma_m`` (blind, that uncertainty grows by ``blind_drift_per_m`` per
   metre driven since the last scan that saw ahead), or when its scan matcher has rejected every
   scan over the last ``max_unmatched_m`` driven (its pose is odometry only, whatever the
   uncertainty says);
2. while its latest scan *sees ahead* — at least ``min_forward_valid`` of the beams within
   ``forward_half_angle_rad`` of straight ahead give a valid reading (a return or a clear
   no-return; dropped beams and a dead sector of the window over the path do not) — the
   clearance of that scan, less the odometry distance driven since it was taken;
3. blind, with a fresh broadcast of the robot ahead (the leader's newest pose on its track for
   the first follower, the predecessor's own broadcast position for the others, younger than
   ``peer_max_age_s``), while the follower is on its path (estimated lateral error within
   ``trail_tolerance_m``) and that robot is ahead of it: the distance to that robot less both
   radii, the margin and ``peer_sigmas`` of both position uncertainties (:func:`peer_clearance`).
   The path is where the robots ahead drove, so the follower keeps following it without seeing,
   never closer to the robot ahead than it can prove;
4. blind otherwise: the last scan that saw, re-read from where odometry says the follower is now
   (:func:`~platoon_env.sim.scanning.clearance_from`: what that scan did not cover is not free) —
   the follower slows to a stop and waits for its laser or a broadcast to come back.

:func:`governed_speed` is the speed rule; the paper's controller applies it (and stops integrating
the gap error while it limits the speed), and :class:`platoon_env.envs.wrappers.SafetyShield`
applies it to any policy's actions. :func:`~platoon_env.sim.scanning.forward_clearance` measures
the clearance on a scan (the simulator does it for every scan).
"""

from __future__ import annotations

import math

from numba import njit

from platoon_env.config import SafetySpec
from platoon_env.sim.scanning import CLEARANCE_MARGIN_M, forward_clearance

__all__ = ["SafetySpec", "governed_speed", "vouched_clearance", "peer_clearance", "forward_clearance",
           "CLEARANCE_MARGIN_M"]


@njit(cache=True)
def governed_speed(path_remaining_m, forward_clearance_m, brake_decel_mps2, standoff_m, ttc_s, track_end_margin_m):
    """The highest forward speed [m/s] the two limits allow (>= 0)."""
    room_track = max(path_remaining_m - track_end_margin_m, 0.0)
    v_track = math.sqrt(2.0 * brake_decel_mps2 * room_track)
    room_scan = max(forward_clearance_m - standoff_m, 0.0)
    v_scan = math.sqrt(2.0 * brake_decel_mps2 * room_scan)
    if ttc_s > 0.0:
        v_scan = min(v_scan, room_scan / ttc_s)
    return min(v_track, v_scan)


@njit(cache=True)
def vouched_clearance(sees, scan_clearance_m, peer_usable, peer_clearance_m, lost):
    """The clearance [m] a follower can vouch for (the rule of the module docstring): 0 when
    ``lost``; its scan's while the scan ``sees`` ahead; blind, the clearance to the robot ahead
    from its broadcast when that is usable, else what the last scan that saw leaves."""
    if lost:
        return 0.0
    if sees:
        return scan_clearance_m
    if peer_usable:
        return peer_clearance_m
    return scan_clearance_m


@njit(cache=True)
def peer_clearance(x, y, theta, px, py, reach_m):
    """How far [m] a robot at ``(x, y)`` heading ``theta`` may drive towards the robot ahead at
    ``(px, py)`` and stay ``reach_m`` (both radii, margins and uncertainties) from it: their
    distance less ``reach_m``; ``-1`` when that robot is not ahead of it (the order of the platoon
    is not what the rule assumes: the broadcast does not bound the gap)."""
    dx = px - x
    dy = py - y
    if math.cos(theta) * dx + math.sin(theta) * dy <= 0.0:
        return -1.0
    return max(math.hypot(dx, dy) - reach_m, 0.0)
