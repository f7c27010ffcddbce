"""Named bundles of the batched simulator's arrays, as the compiled kernels take them.

Each bundle is a ``collections.namedtuple`` of arrays (numba types them as named tuples, so a
kernel reads ``episode.time_s[e]`` instead of taking dozens of positional arrays). They hold views
of :class:`platoon_env.core.BatchSim`'s arrays and are rebuilt whenever it reallocates one.

A caveat of numba 0.68 that every kernel here respects: inside a ``prange`` loop body, an in-place
update written directly on a bundle's attribute (``b.x[e] += 1``) is silently lost; the kernels do
the per-world work in an ``@njit`` function called from the loop, where it is not.

``E`` worlds, ``R = 1 + F`` robots (row 0 the leader), ``F`` followers.
"""

from __future__ import annotations

from collections import namedtuple

from platoon_env.task.record import INDEX

__all__ = ["Episode", "Bodies", "LeaderState", "Formation", "MotionParams", "Grids", "Disturbances", "Estimates",
           "Paths", "Truth", "Sensing", "Actions", "RecordInputs", "RecordArrays", "TaskArrays", "TaskOut", "Columns",
           "COLUMNS"]

#: clock and formation: ``steps, max_steps (E,) int64; time_s (E,); leader_finished, new_scan (E,)
#: bool; d1, d2 (E, F)`` set-points [m]
Episode = namedtuple("Episode", ["steps", "time_s", "max_steps", "leader_finished", "new_scan", "d1", "d2"])
#: the robots' truth and odometry: ``poses, odom (E, R, 3); vels, own_vel (E, R, 2)`` (own_vel from
#: odometry); ``collided (E, R)``; ``travelled (E, R)`` odometry distance since the reset [m];
#: ``odom_prev (E, R, 3)`` the odometry at the previous step; ``radii (E, R)`` [m]
Bodies = namedtuple("Bodies", ["poses", "vels", "odom", "collided", "own_vel", "travelled", "odom_prev", "radii"])
#: the scripted leaders: each world's route (packed ``(5, n)``: x, y, s, heading, curvature, as the
#: ``routes_d, routes_o, routes_s`` triple of :mod:`platoon_env.util.packed`), its projection hint,
#: arc length, ``finished`` and speed ``(E,)``; eq. 8's gains. (Bundles hold arrays and numbers only:
#: numba's parallel kernels take no tuple nested in a tuple.)
LeaderState = namedtuple("LeaderState", ["routes_d", "routes_o", "routes_s", "hint", "s", "finished", "speed", "k1",
                                         "k2"])
#: each world's formation schedule as arrays: phase starts ``start (E, P)``, targets ``d1, d2 (E, P,
#: F)``, phases used ``n (E,)``, ramp rates ``rates (E, 2)`` [m/s]
Formation = namedtuple("Formation", ["start", "d1", "d2", "n", "rates"])
#: what the motion needs besides the state: the control period and sub-step [s], steps per scan, the
#: odometry model (variance per metre, scale errors) and the governor's parameters (brake
#: deceleration, standoff, ttc, track-end margin)
MotionParams = namedtuple("MotionParams", ["dt", "sub_dt", "steps_per_scan", "odo", "safety"])
#: each world's occupancy grid (packed ``blocked_d, blocked_o, blocked_s``), its cell size and origin ``(E,)``
Grids = namedtuple("Grids", ["blocked_d", "blocked_o", "blocked_s", "res", "ox", "oy"])
#: the motion's random inputs and realism, world first: the encoders' standard normals ``noise (E,
#: substeps, R, 2)`` and the fields of :data:`platoon_env.sim.world.Realism` with a world axis
Disturbances = namedtuple("Disturbances", ["noise", "act", "gains", "gm", "slip_u", "slip", "slip_par", "people"])
#: each follower's localisation (:class:`platoon_env.core.localization.LocalizationBatch`)
#: (``clearance_at_scan`` / ``travelled_at_scan``: the forward clearance and the odometry distance at
#: the latest scan; ``odom_at_seen`` / ``travelled_at_seen``: the odometry pose and distance at the
#: last scan that saw ahead; ``travelled_at_match``: the odometry distance at the last scan SLAM
#: matched; ``seeing``: the latest scan did; ``pred (E, F, 3)`` and
#: ``pred_stamp (E, F)``: the predecessor's latest broadcast (x, y, sigma) and when it was sent)
Estimates = namedtuple("Estimates", ["mode", "pose_at_scan", "odom_at_scan", "leader_est", "leader_speed",
                                     "track_time", "track_seq", "track_n", "sigma", "clearance_at_scan",
                                     "travelled_at_scan", "odom_at_seen", "travelled_at_seen", "travelled_at_match",
                                     "seeing", "pred", "pred_stamp"])
#: each follower's target and leader paths (:class:`platoon_env.control.navigator.PathBatch`)
Paths = namedtuple("Paths", ["target", "leader", "n_target", "n_leader", "same", "lookahead_s"])
#: the leader's true track every control step and its true pose at every broadcast, and each
#: follower's projection hint on it (:mod:`platoon_env.core.truth`)
Truth = namedtuple("Truth", ["tt_x", "tt_y", "tt_s", "tt_n", "hint", "leader_truth"])
#: the latest scans ``ranges (E, R, B)``, the robot each beam hit ``hits (E, R, B)``; each robot's
#: sector edges of the observation's scan reduction ``(R, S + 1)`` and its laser's maximum range
#: ``(R,)``; the fraction of each robot's forward beams with a valid reading ``valid (E, R)``; the
#: governor's blind-safety parameters ``governor`` = (min forward valid, max pose sigma [m], blind
#: drift per metre, peer max age [s], peer sigmas, trail tolerance [m], max unmatched [m]) of
#: :class:`platoon_env.config.SafetySpec`; each follower's last scan that saw ahead ``seen (E, F, B)``
#: and the lasers' beam directions ``cos_b, sin_b (R, B)``, beam counts ``n_beams (R,)`` and mount
#: offsets ``mount_x (R,)`` [m]
Sensing = namedtuple("Sensing", ["ranges", "hits", "sector_edges", "max_range", "valid", "governor", "seen", "cos_b",
                                 "sin_b", "n_beams", "mount_x"])
#: the normalised actions of this step and of the previous one ``(E, F, 2)``
Actions = namedtuple("Actions", ["now", "prev"])
#: the record kernel's inputs together (built inside the kernel: a parallel kernel's arguments
#: cannot be nested tuples)
RecordInputs = namedtuple("RecordInputs", ["ep", "bd", "es", "pt", "tr", "sn", "ac"])
#: the per-step record (:mod:`platoon_env.task.record`): ``table (E, F, K)``, ``lookahead (E, F, P,
#: 2)``, ``sectors (E, F, S)``; ``ends (E,)`` a world's episode ends at this step
RecordArrays = namedtuple("RecordArrays", ["table", "lookahead", "sectors", "ends"])
#: the compiled default task (:class:`platoon_env.task.task.TaskPlan`)
TaskArrays = namedtuple("TaskArrays", ["gather_kind", "gather_index", "low", "high", "weights"])
#: what the default task writes: ``obs (E, F, D) float32``, the weighted compiled reward terms
#: ``terms (E, F, 6)``, ``reward (E, F)``, ``terminated``, ``truncated (E, F) bool``
TaskOut = namedtuple("TaskOut", ["obs", "terms", "reward", "terminated", "truncated"])
#: the record's columns by name, passed to the kernels as a value (not a compile-time constant, so a
#: cached kernel never reads a stale column number)
Columns = namedtuple("Columns", list(INDEX))
COLUMNS = Columns(*range(len(INDEX)))
