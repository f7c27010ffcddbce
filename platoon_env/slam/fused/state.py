"""The named state of the compiled update, and its construction from a configuration.

One :class:`KernelState` (a numba structref: a mutable record of named fields that numba passes as
one pointer) per estimator holds everything :func:`~platoon_env.slam.fused.update.slam_update`
reads and writes besides the scans of the update:

* ``params`` (:class:`Params`): the configuration as the kernel reads it, one namedtuple per stage
  (:class:`Grid`, :class:`Search` twice: the normal and the wide search, :class:`Recovery`,
  :class:`Guard`, :class:`Refine`), every derived value computed here exactly as it was specified
  (:func:`params_of`);
* ``frame`` (:class:`Frame`): the grid frame, set when the first scan fixes it;
* ``leader``, ``own`` (:class:`Scanner`): the two scanners (a follower's leader and its own laser
  may differ: beam count, field of view, range, mount);
* ``em`` (:class:`EMArrays`): the EM's log-odds, hit sums and origin (shared with the
  :class:`~platoon_env.slam.envmap.EnvironmentalMap`, replaced when the map grows) and beside them
  the b_E bitmap and the hit centroids that the kernel keeps up to date;
* ``trackers`` (:data:`TRACKER`, one record per tracker: 0 = the leader of a follower or the single
  robot, 1 = the follower itself), ``recent`` (the ring buffers of recent accepted λ), ``out``
  (:data:`OUTPUT`, what the last update found);
* ``scratch`` (:class:`Scratch`): window-sized int32 scratch, never cleared (stamps and tags only
  grow and start over before they overflow), ``counters`` (:data:`COUNTERS`) and ``rng``
  (:data:`RNG`: the generator's C addresses, retaken whenever the generator changes).

Nothing is shared between estimators, so updates of different estimators may run concurrently.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit, types
from numba.experimental import structref

from platoon_env.slam.config import SearchConfig, SlamConfig
from platoon_env.slam.fused.exact import NDTRI_ADDRESS
from platoon_env.slam.matching import halton_points

__all__ = ["Grid", "Search", "Recovery", "Guard", "Refine", "Params", "Frame", "Scanner", "EMArrays", "Scratch",
           "TRACKER", "OUTPUT", "COUNTERS", "RNG", "KernelState", "params_of", "frame_of", "scanner_of",
           "scratch_of", "hit_logit_table", "new_state", "set_frame", "set_params", "attach_em", "em_arrays",
           "tag_layout"]

# ---------------------------------------------------------------------------- parameters
#: the grid and the EM: cell size [m], window cells, b_E threshold (a float32 value), clamps and
#: probabilities of eqs. (1), (6)-(7), free-space margins [m], growth margin [cells], hit sums kept
Grid = namedtuple("Grid", ["res", "size", "l_occ", "lo_min", "lo_max", "p_min", "p_hit_max", "free_margin",
                           "surface_margin", "free_no_return", "em_margin", "has_sums"])
#: one candidate search: candidates per round (and their Halton points), rounds, spreads, read-out,
#: point selection (``known_free``: a float32 value), fewest points for a match
Search = namedtuple("Search", ["n_candidates", "halton", "rounds", "round_shrink", "xy_base", "xy_per_m",
                               "xy_per_rad", "th_base", "th_per_rad", "th_per_m", "readout_k", "top_mean",
                               "match_range", "known_only", "known_free", "min_valid"])
Recovery = namedtuple("Recovery", ["enabled", "ratio", "history", "min_history"])
Guard = namedtuple("Guard", ["enabled", "merge_after"])
#: ICP: iterations, search cells, farthest pair [m], largest shift [m] and turn [rad], fewest pairs
Refine = namedtuple("Refine", ["iterations", "search_cells", "max_pair", "max_shift", "max_rot", "min_pairs"])
#: ``wide``: the recovery search (also the guard's wide search); ``ndtri``: its C address
Params = namedtuple("Params", ["grid", "search", "wide", "recovery", "guard", "refine", "seed_own", "ndtri"])
#: :class:`~platoon_env.slam.alignment.GridFrame`: grid offset [m], yaw [rad] and its cos, sin
Frame = namedtuple("Frame", ["offset", "yaw", "cos", "sin"])
#: a scanner: mount [m], range limits [m], p_add of eq. (1), the beams' cos and sin (robot frame), and
#: the log-odds increment of a cell with 0 .. n returns (:func:`hit_logit_table`)
Scanner = namedtuple("Scanner", ["mount_x", "mount_y", "min_range", "max_range", "p_add", "cos", "sin", "d_hit"])
#: the EM (``logodds``, ``sums`` (Σx, Σy, n) per cell, ``origin`` global (row, col) of cell (0, 0))
#: and the kernel's b_E bitmap ``bits`` (``bits[i, j >> 6] >> (j & 63)``) and hit centroids ``cent``
EMArrays = namedtuple("EMArrays", ["logodds", "sums", "bits", "cent", "origin"])
#: views of one int32 buffer: free-cell stamps and hit counts (window rows of ``2**stride`` cells),
#: the free- and hit-cell lists, and the int16 scoring tags (:func:`tag_layout`)
Scratch = namedtuple("Scratch", ["stride", "stamps", "counts", "free_list", "hit_list", "tags"])

# ---------------------------------------------------------------------------- records
#: one tracker's state: pose (grid frame), last odometry, whether initialised, the guard's position
#: variance [m²], the count and next slot of its ring buffer of λ, the guard's rejections in a row
TRACKER = np.dtype([("pose", np.float64, (3,)), ("odom", np.float64, (3,)), ("initialised", np.bool_),
                    ("var", np.float64), ("n_recent", np.int64), ("head", np.int64), ("rejects", np.int64)], align=True)
#: what an update found for one tracker (``has``: it ran; world frame): the match's pose ``x, y,
#: th`` and prediction and its :class:`~platoon_env.slam.matching.MatchResult` fields, the tracked
#: pose, the guard's uncertainty [m] and quality, and its evidence (the landscape of the match).
#: Every field is a float64 (flags 0 / 1), so that Python reads a record as one row of floats
#: (:class:`~.core.OutRow`)
OUTPUT = np.dtype([(name, np.float64) for name in (
    "has", "x", "y", "th", "pred_x", "pred_y", "pred_th", "lam", "lam_prediction", "accepted", "n_points", "n_scored",
    "recovered", "refined", "track_x", "track_y", "track_th", "sigma", "quality", "rejected", "s_me", "excess",
    "s_me_pred", "excess_pred", "scored", "var_minor", "direction")])
#: scratch counters: last scoring tag, last merge stamp, whether the tags are initialised, the EM
#: version the bitmap and centroids reflect (-1: rebuild them)
COUNTERS = np.dtype([("tag", np.int64), ("stamp", np.int64), ("tags_ready", np.bool_), ("em_version", np.int64)],
                    align=True)
#: the generator's ``next_double`` and state addresses (:func:`~platoon_env.slam.fused.exact.rng_addresses`)
RNG = np.dtype([("next_double", np.int64), ("state", np.int64)], align=True)


# ---------------------------------------------------------------------------- from the configuration
def _search(s: SearchConfig, n_candidates: int, xy_base: float, th_base: float) -> Search:
    return Search(int(n_candidates), np.ascontiguousarray(halton_points(max(0, n_candidates - 1))),
                  int(s.rounds), float(s.round_shrink), float(xy_base), float(s.spread_xy_per_m),
                  float(s.spread_xy_per_rad), float(th_base), float(s.spread_theta_per_rad),
                  float(s.spread_theta_per_m), int(s.readout_k), bool(s.readout == "top_mean" and s.readout_k > 1),
                  float(s.match_range_m), bool(s.match_known_only), float(np.float32(-s.known_free_logodds)),
                  int(max(1, s.min_valid_points)))


def params_of(cfg: SlamConfig) -> Params:
    """The configuration as :func:`slam_update` reads it (every leaf of a fixed type, so that every
    configuration runs the same compiled code)."""
    m, s, r, g, f = cfg.maps, cfg.search, cfg.recovery, cfg.guard, cfg.refine
    grid = Grid(float(cfg.cell_size_m), int(cfg.window_cells), float(np.float32(m.logodds_occupied)),
                float(np.float32(m.logodds_min)), float(np.float32(m.logodds_max)), float(m.p_min),
                float(m.p_hit_max), float(m.free_margin_m), float(m.free_surface_cells * cfg.cell_size_m),
                bool(m.free_on_no_return), int(cfg.em_margin_cells), bool(f.iterations > 0))
    wide_on = r.enabled or g.enabled  # the wide search runs for either (unused without both)
    w = cfg.recovery_search if wide_on else s
    return Params(grid, _search(s, s.n_candidates, s.spread_xy_base_m, s.spread_theta_base_rad),
                  _search(s, w.n_candidates if wide_on else 1, w.spread_xy_base_m, w.spread_theta_base_rad),
                  Recovery(bool(r.enabled), float(r.lambda_ratio), int(r.history), int(r.min_history)),
                  Guard(bool(g.enabled), int(g.merge_after)),
                  Refine(int(f.iterations), int(f.search_cells), float(f.max_pair_m),
                         float(f.max_shift_cells * cfg.cell_size_m), float(f.max_rotation_rad), int(f.min_pairs)),
                  bool(cfg.seed_own_scan), int(NDTRI_ADDRESS))


def frame_of(frame) -> Frame:
    """A :class:`~platoon_env.slam.alignment.GridFrame` as the kernel reads it."""
    return Frame(float(frame.offset_m), float(frame.yaw_rad), float(frame._c), float(frame._s))


@njit(cache=True)
def hit_logit_table(p_add, p_hit_max, n_max):
    """``logit(min(0.5 + p_add·n, p_hit_max))`` for ``n = 0 .. n_max`` (entry 0 unused): the
    log-odds increment of a cell with n returns, computed as :func:`kernels.merge_window` does."""
    out = np.zeros(n_max + 1)
    for n in range(1, n_max + 1):
        p = 0.5 + p_add * n
        if p > p_hit_max:
            p = p_hit_max
        out[n] = math.log(p / (1.0 - p))
    return out


def scanner_of(geometry, p_add: float, p_hit_max: float) -> Scanner:
    """A :class:`~platoon_env.slam.scan.ScanGeometry` with the p_add of eq. (1) for it."""
    return Scanner(float(geometry.mount_x_m), float(geometry.mount_y_m), float(geometry.min_range_m),
                   float(geometry.max_range_m), float(p_add), np.ascontiguousarray(geometry.beam_cos, dtype=np.float64),
                   np.ascontiguousarray(geometry.beam_sin, dtype=np.float64),
                   hit_logit_table(float(p_add), float(p_hit_max), geometry.n_beams))


@njit(cache=True)
def tag_layout(size):
    """``(pad, shift, rows)`` of the scoring tags: a return's window cell ``(u, v)`` is stored at
    ``((v + pad) << shift) | (u + pad)``, which covers every cell a return within the window's
    half-diagonal (+1 cell, the range a match keeps) can reach from any pose:
    ``-pad <= u, v < size + pad = rows - pad``."""
    half = size // 2
    rm = int(math.ceil((half + 1.0) * 1.4142135623730951))
    pad = rm - half + 2
    rows = size + 2 * pad
    shift = 0
    while (1 << shift) < rows:
        shift += 1
    return pad, shift, rows


def stride_shift(size: int) -> int:
    """Smallest ``s`` with ``2**s >= size``: the row stride of the stamp and count scratch."""
    return max(0, int(size - 1).bit_length())


def scratch_of(size: int) -> tuple[np.ndarray, Scratch]:
    """``(buffer, views)``: the int32 scratch of ``size x size`` windows and its :class:`Scratch`."""
    n_s = size << stride_shift(size)
    _, tag_shift, tag_rows = tag_layout(size)
    n_tags = tag_rows << tag_shift
    cells = size * size
    work = np.zeros(2 * n_s + 2 * cells + (n_tags + 1) // 2, dtype=np.int32)
    lists = 2 * n_s
    return work, Scratch(stride_shift(size), work[:n_s], work[n_s:lists], work[lists:lists + cells],
                         work[lists + cells:lists + 2 * cells], work[lists + 2 * cells:].view(np.int16)[:n_tags])


# ---------------------------------------------------------------------------- the structref
@structref.register
class KernelStateType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class KernelState(structref.StructRefProxy):
    """The state of one estimator's compiled update (module docstring); made by :func:`new_state`.
    Its fields are read and written by compiled code only (:func:`set_frame`, :func:`attach_em`,
    :func:`em_arrays`); the records and arrays it was made with stay shared with the caller."""


_FIELDS = ["params", "frame", "leader", "own", "em", "trackers", "recent", "out", "scratch", "counters", "rng"]
structref.define_constructor(KernelState, KernelStateType, _FIELDS)
structref.define_boxing(KernelStateType, KernelState)


@njit(cache=True)
def new_state(params, frame, leader, own, em, trackers, recent, out, scratch, counters, rng):
    """A :class:`KernelState` of these fields (compiled and cached, unlike the proxy's constructor)."""
    return KernelState(params, frame, leader, own, em, trackers, recent, out, scratch, counters, rng)


@njit(cache=True)
def set_frame(state, frame):
    state.frame = frame


@njit(cache=True)
def set_params(state, params):
    state.params = params


@njit(cache=True)
def attach_em(state, logodds, sums, origin):
    """Point the state at the EM's arrays (a new map, or arrays replaced from Python); the bitmap and
    the centroids are rebuilt by the next update (``counters.em_version`` must differ)."""
    em = state.em
    state.em = EMArrays(logodds, sums, em.bits, em.cent, origin)


@njit(cache=True)
def em_arrays(state):
    """``(logodds, sums)`` of the state's EM (new arrays after the update grew the map)."""
    return state.em.logodds, state.em.sums
