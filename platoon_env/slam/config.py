"""Parameters of the paper's SLAM pose estimator (§3), as a frozen, validated dataclass.

The paper's values are the defaults where the paper gives one: 0.2 m cells, N = 100 x 100 cells,
p_add = 0.05, p_min = 0.0001, b_M threshold 0.5, b_E threshold 0.9, 50 random candidates, one round.
Everything the paper leaves open is documented here and per field.

**Candidate spread.** Candidate 0 is always the dead-reckoning prediction; the other
``n_candidates - 1`` are drawn from a Gaussian centred on it whose standard deviations grow with the
odometry increment ``(dx, dy, dθ)`` since the previous scan (``d = hypot(dx, dy)``)::

    σ_xy = spread_xy_base_m + spread_xy_per_m · d + spread_xy_per_rad · |dθ|
    σ_θ  = spread_theta_base_rad + spread_theta_per_rad · |dθ| + spread_theta_per_m · d

(odometry error grows with the distance rolled and the angle turned: for a robot creeping 4.5 cm
per scan σ_xy ≈ 2 cm and σ_θ ≈ 0.5°; for a logged robot moving 1 m per scan σ_xy ≈ 14 cm and
σ_θ ≈ 6° plus 0.12 of the turn). With
``rounds > 1`` the search is coarse-to-fine: round ``r`` draws ``n_candidates`` new poses around
the pose read off round ``r - 1`` with the spread times ``round_shrink ** r``.

**How the candidates are drawn** (``sampling``). ``"halton"`` (default): a randomised quasi-Monte
Carlo set — the first ``n - 1`` points of the 3-D Halton sequence (bases 2, 3, 5), shifted by one
uniform random vector modulo 1 (Cranley-Patterson rotation) and mapped through the Gaussian
quantile function. Every candidate is still a random draw from the same Gaussian, but the 49 cover
it evenly instead of clumping, so the best ones lie closer to the peak of λ (measured against a map
built from true poses: heading error of the best candidate 1.7 → 1.4 mrad). ``"gaussian"``: i.i.d.
draws.

**How the pose is read off the scored candidates** (``readout``). On 0.2 m cells λ of eq. (2) is
piecewise constant in the pose, so the single best of 50 noisy samples jumps about the top of λ
from scan to scan, and the map, built at those poses, follows. ``"top_mean"`` (default) takes the
λ-weighted mean of the ``readout_k`` best candidates, weights ``λ_i - λ_(k+1)`` (λ of the best
candidate left out): the maximum of the correlation, interpolated between the samples. When the
``k + 1`` best tie (a flat top, nothing to interpolate) the best candidate is kept — the
prediction if it ties — so an uninformative λ still keeps the prediction. ``"argmax"``: the best
candidate.

**Grid offset** (``grid_offset_m``). The EM grid lines lie at ``grid_offset_m + j · cell_size_m``
in both axes of the common frame (of the rotated frame if ``align_grid``). Buildings are
dimensioned in round numbers — the simulator's walls lie on a 5 cm lattice, 60 % of its wall
surfaces exactly on multiples of 0.2 m — and a wall on a cell boundary has its returns split
between two cells by range noise alone. Σb_M is then largest at the true pose, which makes the true
pose a local *minimum* of λ: the second scan of the paper scenario already matches 20 mrad off,
and the map drifts to 0.2-0.3 m RMS. The default 0.125 m keeps every multiple of 5 cm at least
2.5 cm (2.5 σ of the range noise) from a boundary, for 0.2 m and 0.1 m cells. On real logs (walls
at arbitrary offsets) it makes no difference.

Measured in the paper scenario (recorded scans and odometry replayed through ``FollowerSLAM``;
6 seeds x 2 followers x 3 candidate-generator streams = 36 runs; "pass" = own- and leader-pose
error RMS <= 0.10 m and max <= 0.25 m), with all other defaults:

============================  ======  ==================  ===================
variant                       pass    own RMS median/max  own max (worst run)
============================  ======  ==================  ===================
defaults                      36/36   0.033 / 0.04 m      0.08 m
``readout="argmax"``          31/36   0.043 / 0.38 m      0.74 m
``readout_k=5``               36/36   0.036 / 0.06 m      0.14 m
``readout_k=20``              35/36   0.030 / 0.29 m      0.56 m
``sampling="gaussian"``       35/36   0.033 / 0.23 m      0.42 m
``free_surface_cells=2``      36/36   0.033 / 0.05 m      0.10 m
``grid_offset_m=0`` (*)       0/12    0.21 mean / 0.31 m  0.53 m
``grid_offset_m=0.1`` (*)     9/12    0.11 mean / 0.25 m  0.38 m
``grid_offset_m=0.075`` (*)   11/12   0.076 mean / 0.17   0.33 m
``grid_offset_m=0.025`` (*)   12/12   0.040 mean / 0.05   0.11 m
============================  ======  ==================  ===================

(*) one generator stream, 12 runs. (These runs used a hand-written Gaussian quantile, since replaced
by ``scipy.special.ndtri``; candidates differ at 1e-9 relative, which flips a few individual seeds
either way, not the statistics.) Before these choices (i.i.d. candidates, argmax, 2 surface cells,
no offset) the paper preset drifted to 0.2-0.5 m RMS.

**Scanner and grid resolution.** ``p_add`` is meant for the paper's LRS (0.25° beams) on 0.2 m
cells. A surface puts ``∝ cell / Δφ`` returns on a cell, so eq. (1) uses
``p_add · (Δφ / p_add_beam_spacing_rad) · (p_add_cell_size_m / cell_size_m)`` (at most 0.5): the
same evidence per cell for any scanner and grid. It is exactly 0.05 for the paper's sensor and
grid, 0.2 for a 1° scanner. Setting a reference to 0 disables its factor.

**Cap of eq. (1).** ``0.5 + p_add·n`` is capped at ``p_hit_max`` (< 1), by default ``1 - p_min``,
so a densely hit cell carries as much evidence as a traversed one.

**Free space.** Cells a beam passed through get p_min. Near grazing incidence the last
``cell / sin(α)`` metres of a beam run inside the cells of the very surface it hits; the free part
of each return's ray therefore stops ``free_margin_m + free_surface_cells · cell / sin(α)`` short
of the return, with the incidence angle α estimated from the neighbouring returns. Without this,
p_min (a log-odds of -9.2 per pass) erases walls seen at grazing angles. 4 cells (0.8 m at normal
incidence) rather than 2: the cells just in front of a wall keep what earlier scans saw, so a
single scan cannot move a wall (measured on the real aces log with the paper preset, 8 seeds: median
ratio of SLAM to dead-reckoning max position error 0.17 with 4 cells, 0.32 with 2; in the
simulator both pass).

**Grid orientation** (``align_grid``, off by default). Binary correlation rewards walls that run
along a row of cells, which slowly rotates a map built on a grid oblique to the walls towards the
grid axes. With ``align_grid`` the EM grid is oriented along the dominant wall direction of the
first scan; poses in and out stay in the caller's frame. Off by default: in the simulator the
common frame is the (axis-aligned) map frame already, and on the real logs a single cluttered first
scan gives an unreliable direction (measured: worse on aces/csail/fhw).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

from platoon_env.config import _validate as v
from platoon_env.config._validate import ConfigError

__all__ = ["SlamConfig", "PRESETS", "SAMPLINGS", "READOUTS", "preset", "logit"]

PRESETS = ("paper", "improved", "full")
FRONT_ENDS = ("candidates", "correlative")
LOOP_KERNELS = ("geman_mcclure", "cauchy")
SAMPLINGS = ("halton", "gaussian")
READOUTS = ("top_mean", "argmax")


def logit(p: float) -> float:
    """Log-odds ``log(p / (1 - p))`` of a probability in (0, 1)."""
    return math.log(p / (1.0 - p))


@dataclass(frozen=True)
class SlamConfig:
    """Every parameter of the measurement maps, the correlation matching and the EM update."""

    # --- grids (paper §3.1, §3.3)
    cell_size_m: float = 0.2  # [m] edge of a grid cell (EM and measurement maps share the grid)
    window_cells: int = 100  # [cells] measurement map is window_cells x window_cells (N = 10,000)
    # --- eq. (1) measurement map
    p_add: float = 0.05  # [-] probability added per laser return in a cell
    p_add_beam_spacing_rad: float = math.radians(0.25)  # [rad] beam spacing p_add is meant for; 0: off
    p_add_cell_size_m: float = 0.2  # [m] cell size p_add is meant for; 0: off
    p_min: float = 0.0001  # [-] probability of a cell a beam passed through (free)
    p_hit_max: float = 0.9999  # [-] cap of 0.5 + p_add*n (< 1)
    free_on_no_return: bool = True  # no-return beams mark free cells up to max range (window edge)
    free_margin_m: float = 0.0  # [m] a return's free ray stops this far short of the return ...
    free_surface_cells: float = 4.0  # [cells] ... plus this many cells / sin(incidence angle)
    # --- eqs. (3), (4) binarisation
    measurement_threshold: float = 0.5  # [-] b_M = [p_M > this]
    occupied_threshold: float = 0.9  # [-] b_E = [p_E > this]
    # --- candidate generation (§3.3, Fig. 4)
    n_candidates: int = 50  # [-] poses scored per round, the current best included
    rounds: int = 1  # [-] coarse-to-fine rounds (1 in the paper)
    round_shrink: float = 0.4  # [-] spread factor applied per extra round
    spread_xy_base_m: float = 0.015  # [m] std of the x/y offsets with no motion
    spread_xy_per_m: float = 0.12  # [m/m] extra x/y std per metre travelled
    spread_xy_per_rad: float = 0.05  # [m/rad] extra x/y std per radian turned
    spread_theta_base_rad: float = math.radians(0.25)  # [rad] heading std with no motion
    spread_theta_per_rad: float = 0.12  # [rad/rad] extra heading std per radian turned
    spread_theta_per_m: float = 0.1  # [rad/m] extra heading std per metre travelled (5.7°/m)
    sampling: str = "halton"  # "halton" (randomised quasi-Monte Carlo) | "gaussian" (i.i.d.)
    # --- reading the pose off the scored candidates
    readout: str = "top_mean"  # "top_mean" (λ-weighted mean of the best readout_k) | "argmax"
    readout_k: int = 10  # [-] candidates averaged by "top_mean"
    # --- recovery search (beyond the paper; 0 = off): a poor match is searched again, wider
    recovery_lambda_ratio: float = 0.0  # [-] re-search if best λ < this x median λ of recent matches
    recovery_history: int = 20  # [-] accepted matches that median is taken over
    recovery_min_history: int = 5  # [-] accepted matches needed before any recovery search
    recovery_spread_xy_m: float = 0.3  # [m] added to spread_xy_base_m for the recovery search
    recovery_spread_theta_rad: float = math.radians(20.0)  # [rad] added to spread_theta_base_rad
    recovery_candidates_factor: int = 4  # [-] recovery search scores this x n_candidates per round
    # --- sub-cell refinement (beyond the paper, platoon_env.slam.refinement; 0 = off)
    refine_iterations: int = 0  # [-] ICP iterations against the EM's hit centroids
    refine_search_cells: int = 2  # [cells] a return is paired within (2·this + 1)² cells around it
    refine_max_pair_m: float = 0.4  # [m] farthest centroid a return is paired with
    refine_max_shift_cells: float = 3.0  # [cells] refined pose kept only if it moved at most this ...
    refine_max_rotation_rad: float = math.radians(3.0)  # [rad] ... and turned at most this
    refine_min_pairs: int = 20  # [-] fewer pairs in an iteration: keep the matched pose
    # --- point selection and acceptance
    match_range_m: float = 0.0  # [m] score only returns within this range of the robot; 0: all
    match_known_only: bool = False  # score only returns landing on decided EM cells at the prediction
    known_free_logodds: float = 0.1  # [-] with match_known_only: a cell is decided free if l < -this
    min_valid_points: int = 10  # [-] fewer returns than this: the match is not accepted
    align_grid: bool = False  # orient the EM grid along the first scan's dominant wall direction
    # --- eqs. (6), (7) EM storage
    grid_offset_m: float = 0.125  # [m] EM grid lines at grid_offset_m + j * cell_size_m (x and y)
    logodds_min: float = -6.9  # [-] clamp of the EM log-odds (p ~ 0.001)
    logodds_max: float = 6.9  # [-] clamp of the EM log-odds (p ~ 0.999)
    em_margin_cells: int = 100  # [cells] extra room added on a side when the EM grows
    # --- the guard (beyond the paper; fused._guard_test / the submaps module): False = the estimator without it
    guard: bool = True  # master switch of everything the guard adds (gating, wide search, uncertainty)
    # [-] correlative front end: a quality below this x the median of the recent taken matches: not taken
    guard_lambda_ratio: float = 0.5
    guard_recover_after: int = 2  # [-] correlative front end: this many rejected matches in a row: a wide search
    guard_merge_after: int = 10  # [-] rejected matches in a row after which scans are merged at the prediction
    seed_own_scan: bool = True  # a follower's first own scan is merged into its EM at its known initial pose
    # a first leader message that arrives late (earlier ones lost) starts the map where the leader's
    # odometry since its known initial pose says it was (False: at that initial pose)
    leader_start_by_odometry: bool = True
    # --- front end (module docstring "Front ends"): "candidates" = the paper's sampled candidates
    front_end: str = "candidates"  # "candidates" | "correlative" (multi-resolution search, submaps; one robot)
    csm_resolution_m: float = 0.05  # [m] cell of the likelihood field and translation step of the search
    csm_sigma_m: float = 0.1  # [m] std of a return about the nearest mapped return (likelihood field)
    csm_outlier_probability: float = 0.1  # [-] likelihood floor: a return the map does not explain
    csm_effective_points: float = 40.0  # [-] independent returns a scan is worth (neighbouring beams correlate)
    csm_max_range_m: float = 30.0  # [m] returns farther than this are neither matched nor inserted
    csm_max_points: int = 400  # [-] a scan with more returns is thinned to about this many (every k-th)
    csm_min_angle_step_rad: float = math.radians(0.1)  # [rad] finest angular step of the search
    csm_degenerate_sigma_m: float = 0.15  # [m] guard: a match whose landscape spreads farther is degenerate
    csm_window_sigmas: float = 3.0  # [-] search window: this many odometry standard deviations each way
    csm_min_quality: float = 0.3  # [-] guard: mean likelihood-field value at the returns needed to take a match
    csm_recover_xy_m: float = 2.0  # [m] half width of the wide search after sustained rejections
    csm_recover_theta_rad: float = math.pi  # [rad] its half width in heading (all headings)
    csm_recover_min_ratio: float = 0.8  # [-] the wide search is taken only at this x the median recent quality
    # odometry model of the correlative front end (1 sigma per scan-to-scan increment)
    odom_xy_base_m: float = 0.03  # [m] with no motion
    odom_xy_per_m: float = 0.1  # [m/m] per metre rolled
    odom_xy_per_rad: float = 0.1  # [m/rad] per radian turned
    odom_theta_base_rad: float = math.radians(1.0)  # [rad] with no motion
    odom_theta_per_rad: float = 0.15  # [rad/rad] per radian turned
    odom_theta_per_m: float = math.radians(3.0)  # [rad/m] per metre rolled
    odom_adapt: bool = False  # scale the model to this robot's odometry (from the taken matches' corrections)
    odom_adapt_history: int = 50  # [-] corrections the scale is estimated from
    odom_adapt_min_samples: int = 10  # [-] corrections needed before it is
    odom_adapt_min: float = 0.25  # [-] smallest factor on the model's sigmas
    odom_adapt_max: float = 4.0  # [-] largest
    odom_robust_sigmas: float = 3.0  # [-] Cauchy scale of the pose graph's odometry factors (slips are outliers)
    submap_travel_m: float = 8.0  # [m] a submap is finished after this much travel ...
    submap_max_scans: int = 200  # [-] ... or this many scans
    # --- loop closure (front_end="correlative" only; needs gtsam, the "slam" extra)
    loop_closure: bool = False
    loop_every_m: float = 3.0  # [m] a loop-closure search every time the robot travelled this far
    loop_search_xy_m: float = 4.0  # [m] half width of the loop-closure search (no odometry prior)
    loop_search_theta_rad: float = math.radians(20.0)  # [rad] its half width in heading
    loop_angle_step_rad: float = math.radians(0.05)  # [rad] coarsest angular step of the loop-closure search
    loop_min_quality: float = 0.55  # [-] mean likelihood-field value a loop closure needs
    loop_max_spread_m: float = 0.15  # [m] a loop closure whose landscape spreads farther is ambiguous
    loop_unique_margin: float = 3.0  # [-] log-likelihood by which it must beat every pose 3 sigma / 3° away
    loop_max_distance_m: float = 15.0  # [m] submaps whose centre is farther than this are not searched
    loop_max_candidates: int = 2  # [-] nearest finished submaps searched per search
    loop_min_separation_m: float = 20.0  # [m] only submaps left at least this far back along the path
    loop_robust_scale: float = 1.0  # [-] robust kernel scale of loop-closure factors x the drift bound below
    loop_gate_sigmas: float = 3.0  # [-] a closure farther than this x sigma from the graph's estimate is not added
    loop_robust_kernel: str = "geman_mcclure"  # "geman_mcclure" (redescending) | "cauchy" (posegraph module docstring)
    loop_drift_base_m: float = 0.3  # [m] position drift the front end may build up: base ...
    loop_drift_per_m: float = 0.03  # [m/m] ... plus this per metre travelled between the two scans
    loop_min_sigma_xy_m: float = 0.02  # [m] floor of a constraint's position std
    loop_min_sigma_theta_rad: float = math.radians(0.5)  # [rad] floor of its heading std
    loop_extra_iterations: int = 2  # [-] extra iSAM2 relinearisations after a loop closure
    loop_rerender_m: float = 0.05  # [m] the map is re-rendered when optimised poses (or returns at max range) move more
    loop_cache_submaps: int = 12  # [-] finished submaps whose search grids are kept

    def __post_init__(self) -> None:
        o = "SlamConfig"
        v.positive(o, "cell_size_m", self.cell_size_m)
        v.positive_int(o, "window_cells", self.window_cells, minimum=2)
        v.in_range(o, "p_add", self.p_add, 0.0, 0.5, lo_open=True)
        v.non_negative(o, "p_add_beam_spacing_rad", self.p_add_beam_spacing_rad)
        v.non_negative(o, "p_add_cell_size_m", self.p_add_cell_size_m)
        v.in_range(o, "p_min", self.p_min, 0.0, 0.5, lo_open=True, hi_open=True)
        v.in_range(o, "p_hit_max", self.p_hit_max, 0.5, 1.0, lo_open=True, hi_open=True)
        v.boolean(o, "free_on_no_return", self.free_on_no_return)
        v.non_negative(o, "free_margin_m", self.free_margin_m)
        v.non_negative(o, "free_surface_cells", self.free_surface_cells)
        v.in_range(o, "measurement_threshold", self.measurement_threshold, 0.0, 1.0, lo_open=True,
                   hi_open=True)
        v.in_range(o, "occupied_threshold", self.occupied_threshold, 0.0, 1.0, lo_open=True, hi_open=True)
        v.positive_int(o, "n_candidates", self.n_candidates)
        v.positive_int(o, "rounds", self.rounds)
        v.in_range(o, "round_shrink", self.round_shrink, 0.0, 1.0, lo_open=True)
        v.positive(o, "spread_xy_base_m", self.spread_xy_base_m)  # the candidates' scale: zero divides
        for name in ("spread_xy_per_m", "spread_xy_per_rad", "spread_theta_base_rad",
                     "spread_theta_per_rad", "spread_theta_per_m"):
            v.non_negative(o, name, getattr(self, name))
        v.one_of(o, "sampling", self.sampling, SAMPLINGS)
        v.one_of(o, "readout", self.readout, READOUTS)
        v.positive_int(o, "readout_k", self.readout_k)
        v.non_negative(o, "recovery_lambda_ratio", self.recovery_lambda_ratio)
        v.positive_int(o, "recovery_history", self.recovery_history)
        v.positive_int(o, "recovery_min_history", self.recovery_min_history)
        if self.recovery_min_history > self.recovery_history:
            raise ConfigError(f"{o}.recovery_min_history must be <= recovery_history "
                              f"({self.recovery_history}), got {self.recovery_min_history!r}")
        v.non_negative(o, "recovery_spread_xy_m", self.recovery_spread_xy_m)
        v.non_negative(o, "recovery_spread_theta_rad", self.recovery_spread_theta_rad)
        v.positive_int(o, "recovery_candidates_factor", self.recovery_candidates_factor)
        v.positive_int(o, "refine_iterations", self.refine_iterations, minimum=0)
        v.positive_int(o, "refine_search_cells", self.refine_search_cells, minimum=0)
        v.positive(o, "refine_max_pair_m", self.refine_max_pair_m)
        v.non_negative(o, "refine_max_shift_cells", self.refine_max_shift_cells)
        v.non_negative(o, "refine_max_rotation_rad", self.refine_max_rotation_rad)
        v.positive_int(o, "refine_min_pairs", self.refine_min_pairs)
        v.finite(o, "grid_offset_m", self.grid_offset_m)
        v.non_negative(o, "match_range_m", self.match_range_m)
        v.boolean(o, "match_known_only", self.match_known_only)
        v.non_negative(o, "known_free_logodds", self.known_free_logodds)
        v.positive_int(o, "min_valid_points", self.min_valid_points, minimum=0)
        v.boolean(o, "align_grid", self.align_grid)
        lo = v.finite(o, "logodds_min", self.logodds_min)
        hi = v.finite(o, "logodds_max", self.logodds_max)
        if lo >= 0.0:
            raise ConfigError(f"{o}.logodds_min must be < 0, got {self.logodds_min!r}")
        if hi <= logit(self.occupied_threshold):
            raise ConfigError(
                f"{o}.logodds_max must exceed logit(occupied_threshold) = "
                f"{logit(self.occupied_threshold):.4g} or no cell can ever be occupied, got {self.logodds_max!r}")
        v.positive_int(o, "em_margin_cells", self.em_margin_cells, minimum=0)
        v.boolean(o, "guard", self.guard)
        v.boolean(o, "seed_own_scan", self.seed_own_scan)
        v.boolean(o, "leader_start_by_odometry", self.leader_start_by_odometry)
        v.in_range(o, "guard_lambda_ratio", self.guard_lambda_ratio, 0.0, 1.0)
        v.positive_int(o, "guard_recover_after", self.guard_recover_after)
        v.positive_int(o, "guard_merge_after", self.guard_merge_after)
        v.one_of(o, "front_end", self.front_end, FRONT_ENDS)
        if not 0.01 <= self.csm_resolution_m <= 1.0:
            raise ConfigError(f"{o}.csm_resolution_m must be in [0.01, 1] m, got {self.csm_resolution_m!r}")
        for name in ("csm_sigma_m", "csm_effective_points", "csm_max_range_m", "csm_window_sigmas",
                     "csm_recover_xy_m", "csm_recover_theta_rad", "submap_travel_m", "loop_search_xy_m",
                     "loop_search_theta_rad", "loop_max_distance_m", "loop_robust_scale", "loop_drift_base_m",
                     "loop_min_separation_m", "loop_rerender_m", "csm_degenerate_sigma_m", "loop_max_spread_m",
                     "odom_robust_sigmas", "loop_min_sigma_xy_m",
                     "loop_min_sigma_theta_rad"):
            v.positive(o, name, getattr(self, name))
        v.in_range(o, "csm_outlier_probability", self.csm_outlier_probability, 0.0, 1.0, lo_open=True, hi_open=True)
        v.in_range(o, "csm_min_quality", self.csm_min_quality, 0.0, 1.0)
        v.in_range(o, "loop_min_quality", self.loop_min_quality, 0.0, 1.0)
        v.non_negative(o, "loop_drift_per_m", self.loop_drift_per_m)
        v.non_negative(o, "loop_unique_margin", self.loop_unique_margin)
        v.boolean(o, "odom_adapt", self.odom_adapt)
        v.positive_int(o, "odom_adapt_history", self.odom_adapt_history)
        v.positive_int(o, "odom_adapt_min_samples", self.odom_adapt_min_samples)
        v.positive(o, "odom_adapt_min", self.odom_adapt_min)
        if self.odom_adapt_max < self.odom_adapt_min:
            raise ConfigError(f"{o}.odom_adapt_max must be >= odom_adapt_min ({self.odom_adapt_min}), got "
                              f"{self.odom_adapt_max!r}")
        for name in ("odom_xy_base_m", "odom_xy_per_m", "odom_xy_per_rad", "odom_theta_per_rad", "odom_theta_per_m"):
            v.non_negative(o, name, getattr(self, name))
        v.positive(o, "odom_theta_base_rad", self.odom_theta_base_rad)
        v.positive(o, "odom_xy_base_m", self.odom_xy_base_m)
        v.positive(o, "loop_every_m", self.loop_every_m)
        v.positive(o, "loop_angle_step_rad", self.loop_angle_step_rad)
        v.positive(o, "csm_min_angle_step_rad", self.csm_min_angle_step_rad)
        for name in ("csm_max_points", "submap_max_scans", "loop_max_candidates",
                     "loop_cache_submaps"):
            v.positive_int(o, name, getattr(self, name), minimum=2 if name == "submap_max_scans" else 1)
        v.positive_int(o, "loop_extra_iterations", self.loop_extra_iterations, minimum=0)
        v.boolean(o, "loop_closure", self.loop_closure)
        v.one_of(o, "loop_robust_kernel", self.loop_robust_kernel, LOOP_KERNELS)
        v.positive(o, "loop_gate_sigmas", self.loop_gate_sigmas)
        if self.loop_closure and self.front_end != "correlative":
            raise ConfigError(f"{o}.loop_closure needs front_end='correlative', got front_end={self.front_end!r}")
        for name, bound in (("csm_max_range_m", 200.0), ("csm_recover_xy_m", 20.0), ("loop_search_xy_m", 20.0),
                            ("csm_recover_theta_rad", math.pi), ("loop_search_theta_rad", math.pi),
                            ("submap_travel_m", 200.0), ("csm_max_points", 10_000), ("submap_max_scans", 100_000),
                            ("loop_cache_submaps", 1000), ("loop_extra_iterations", 100),
                            ("csm_sigma_m", 5.0), ("csm_window_sigmas", 20.0)):
            if getattr(self, name) > bound:
                raise ConfigError(f"{o}.{name} must be <= {bound:g}, got {getattr(self, name)!r}")
        if self.front_end == "correlative":
            cells = 2.0 * (self.csm_max_range_m + self.submap_travel_m + 2.0) / self.csm_resolution_m
            if cells > 8000:
                raise ConfigError(f"{o}: a submap of 2 x (csm_max_range_m + submap_travel_m + 2 m) at "
                                  f"csm_resolution_m={self.csm_resolution_m!r} would be {cells:.0f} cells wide "
                                  "(more than 8000); use coarser cells or a shorter range")
        for name, bound in (("guard_recover_after", 100_000), ("guard_merge_after", 100_000)):
            if getattr(self, name) > bound:
                raise ConfigError(f"{o}.{name} must be <= {bound:g}, got {getattr(self, name)!r}")
        # upper bounds: far beyond any sensible use, short of exhausting memory or time (a 2000 x 2000
        # window is 32 MB a map; a candidate spread of 100 m already needs 136 MB and 60 ms a scan;
        # 10,000 candidates take 7 ms a scan). The recovery search's config (base + recovery spread,
        # n_candidates x factor, recovery off) must pass them too.
        if not 0.01 <= self.cell_size_m <= 5.0:
            raise ConfigError(f"{o}.cell_size_m must be in [0.01, 5] m, got {self.cell_size_m!r}")
        for name, bound in (("window_cells", 2000), ("n_candidates", 100_000), ("rounds", 10),
                            ("readout_k", 100_000), ("recovery_history", 100_000),
                            ("recovery_candidates_factor", 100), ("refine_iterations", 1000),
                            ("refine_search_cells", 20), ("em_margin_cells", 2000),
                            ("spread_xy_base_m", 10.0), ("spread_xy_per_m", 2.0), ("spread_xy_per_rad", 5.0),
                            ("spread_theta_base_rad", 2 * math.pi), ("spread_theta_per_rad", 5.0),
                            ("spread_theta_per_m", 5.0), ("recovery_spread_xy_m", 10.0),
                            ("recovery_spread_theta_rad", 2 * math.pi)):
            if getattr(self, name) > bound:
                raise ConfigError(f"{o}.{name} must be <= {bound:g}, got {getattr(self, name)!r}")
        if self.recovery_lambda_ratio > 0.0 or self.guard:  # the guard's wide search is the recovery search
            if self.n_candidates * self.recovery_candidates_factor > 100_000:
                raise ConfigError(f"{o}.recovery_candidates_factor x n_candidates must be <= 100000, got "
                                  f"{self.recovery_candidates_factor!r} x {self.n_candidates}")
            if self.spread_xy_base_m + self.recovery_spread_xy_m > 10.0:
                raise ConfigError(f"{o}.spread_xy_base_m + recovery_spread_xy_m must be <= 10, got "
                                  f"{self.spread_xy_base_m!r} + {self.recovery_spread_xy_m!r}")
            if self.spread_theta_base_rad + self.recovery_spread_theta_rad > 2 * math.pi:
                raise ConfigError(f"{o}.spread_theta_base_rad + recovery_spread_theta_rad must be <= 2 pi, got "
                                  f"{self.spread_theta_base_rad!r} + {self.recovery_spread_theta_rad!r}")

    # ------------------------------------------------------------------ derived values
    @property
    def n_window(self) -> int:
        """N of eq. (5): number of cells of a measurement map."""
        return self.window_cells * self.window_cells

    @property
    def window_m(self) -> float:
        """Edge length [m] of a measurement map."""
        return self.window_cells * self.cell_size_m

    @property
    def logodds_occupied(self) -> float:
        """``logit(occupied_threshold)``: b_E = 1 where the EM log-odds exceed this (eq. 4)."""
        return logit(self.occupied_threshold)

    @property
    def recovery_search(self) -> SlamConfig:
        """The configuration of the recovery search: base spreads widened by
        ``recovery_spread_xy_m`` / ``recovery_spread_theta_rad``, ``recovery_candidates_factor`` times
        the candidates per round, recovery off (cached per configuration)."""
        return _recovery_search(self)

    def with_cell_size(self, cell_size_m: float) -> SlamConfig:
        """Same configuration on a grid of ``cell_size_m`` cells, keeping the window's size in metres
        (and, through ``p_add_cell_size_m``, the evidence per cell)."""
        v.positive("SlamConfig", "cell_size_m", cell_size_m)
        cells = max(2, int(round(self.window_m / float(cell_size_m))))
        return replace(self, cell_size_m=float(cell_size_m), window_cells=cells)

    # ------------------------------------------------------------------ presets
    @classmethod
    def paper(cls) -> SlamConfig:
        """The paper's settings (= ``SlamConfig()``): 0.2 m cells, 100 x 100 window, p_add 0.05,
        p_min 0.0001, one round of 50 random candidates."""
        return cls()

    @classmethod
    def improved(cls) -> SlamConfig:
        """Beyond the paper, chosen by measurement (simulator and real logs):

        * 0.1 m cells (λ is flat over about half a cell, so finer cells mean finer poses);
        * a 40 m window (400 x 400 cells): far walls and corridor ends constrain the along-track
          position;
        * 3 coarse-to-fine rounds of 50 candidates (150 scored poses, spread x0.4 per round);
        * stronger hits and weaker free space (p_add 0.1 per 0.25° beam on 0.2 m cells, p_min 0.3),
          so one scan cannot erase what earlier scans saw: the EM keeps a memory;
        * a recovery search (``recovery_lambda_ratio=0.5``): a match whose best λ is below half the
          median of the last 20 is searched again with +0.3 m / +20° of spread and 200 candidates
          per round (:class:`~platoon_env.slam.tracker.PoseTracker`);
        * a sub-cell refinement (``refine_iterations=10``): point-to-point ICP of the returns
          against the hit centroids of the EM's occupied cells (:mod:`platoon_env.slam.refinement`);
        * everything else as the paper preset (Halton candidates, top-10 read-out per round, grid
          offset, 4 surface cells).

        It costs about 7x the paper preset per update (``benchmarks/bench_slam.py``, fused kernel:
        1.3 ms vs 0.18 ms, of which ICP 0.28 ms per match). On the real logs it is the accurate preset. Ratio
        of SLAM to dead-reckoning max position error over candidate-generator seeds 0..15
        (``python benchmarks/bench_slam_logs.py``, = ``platoon slam-log LOG --preset P --seed N``):

        ========  ========  =====  ======  =====
        preset    log       <=0.1  median  worst
        ========  ========  =====  ======  =====
        improved  aces      15/16  0.058   0.111
        improved  csail     16/16  0.030   0.054
        improved  fhw       16/16  0.012   0.021
        paper     aces       4/16  0.171   0.842
        paper     csail      0/16  0.360   0.906
        paper     fhw       14/16  0.017   0.178
        ========  ========  =====  ======  =====

        (Seeds 16..31, improved: 16/16 on each log, aces worst 0.097.) What each addition did
        (8 seeds 0..7, seeds passing / median ratio): without either, aces 1/8 0.147, csail 7/8
        0.026, fhw 8/8 0.007 — aces drifted slowly in heading (-4° to -8° by the end, a fraction of
        a degree per matched scan: 440 scans a metre apart, each new stretch of corridor seen by a
        few scans, λ resolving the heading to about half a degree); csail's failures were single
        wheel slips (odometry turning -11° where the robot turned +12°), 10 σ outside the
        candidates. Recovery alone: csail 8/8 (0.026), aces unchanged (1/8). Refinement alone
        (1-cell search): aces 6/8 (0.070), csail 5/8 (slips again). Both with the 2-cell search:
        8/8 on each log. Refinement variants that did worse on aces: point-to-line ICP with normals
        from the map's centroids (3/8) or from the scan (1/16), Gauss-Newton on the bilinearly
        interpolated (optionally blurred) EM as in Hector SLAM (0/4), accepting the ICP pose only
        if λ does not drop (2/8). Before the two additions none of these single changes fixed aces:
        100 or 200 candidates, 4-5 rounds, round_shrink 0.6, readout_k 5 or 20, p_min 0.2 or 0.4,
        p_add 0.05 or lower (slow map build-up: 0/8), 30 m or 60 m windows, 0.05 m or 0.2 m cells,
        free_surface_cells 2, 6 or 8, other spreads, align_grid.
        """
        return replace(cls(), rounds=3, window_cells=200, p_add=0.1, p_min=0.3, recovery_lambda_ratio=0.5,
                       refine_iterations=10).with_cell_size(0.1)


    @classmethod
    def full(cls) -> SlamConfig:
        """The correlative front end with submaps and loop closure (``front_end="correlative"``,
        ``loop_closure=True``; :mod:`platoon_env.slam.submaps`): the preset for real logs."""
        return replace(cls.improved(), front_end="correlative", loop_closure=True)


@lru_cache(maxsize=8)
def _recovery_search(config: SlamConfig) -> SlamConfig:
    return replace(config, recovery_lambda_ratio=0.0, guard=False,
                   spread_xy_base_m=config.spread_xy_base_m + config.recovery_spread_xy_m,
                   spread_theta_base_rad=config.spread_theta_base_rad + config.recovery_spread_theta_rad,
                   n_candidates=config.n_candidates * config.recovery_candidates_factor)


def preset(name: str) -> SlamConfig:
    """The named preset: ``"paper"``, ``"improved"`` or ``"full"``. Raises ConfigError for any other
    name."""
    if name == "paper":
        return SlamConfig.paper()
    if name == "improved":
        return SlamConfig.improved()
    if name == "full":
        return SlamConfig.full()
    raise ConfigError(f"unknown SLAM preset {name!r}; choose one of {PRESETS}")
