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

:func:`governed_speed` is the rule; the paper's controller applies it (and stops integrating the
gap error while it limits the speed), and :class:`platoon_env.envs.wrappers.SafetyShield` applies it to
any policy's actions. :func:`~platoon_env.sim.scanning.forward_clearance` measures the clearance on a
scan (the simulator does it for every scan).
"""

from __future__ import annotations

import math

from numba import njit

from platoon_env.config import SafetySpec
from platoon_env.sim.scanning import CLEARANCE_MARGIN_M, forward_clearance

__all__ = ["SafetySpec", "governed_speed", "forward_clearance", "CLEARANCE_MARGIN_M"]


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
