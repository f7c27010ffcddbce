"""Parameters of the paper's SLAM pose estimator (§3), as frozen, validated dataclasses.

:class:`SlamConfig` holds the grid that every stage shares (cell size, window, grid offset and
orientation, growth margin of the EM) and one frozen dataclass per stage of an update:

* ``maps`` (:class:`MapsConfig`): the measurement maps of eq. (1), the binarisation of eqs. (3)-(4)
  and the EM's Bayes update, eqs. (6)-(7);
* ``search`` (:class:`SearchConfig`): the candidate search of §3.3 (spread, rounds, read-out, which
  returns are matched, when a match counts);
* ``recovery`` (:class:`RecoveryConfig`): the wider search after a poor match (beyond the paper);
* ``refine`` (:class:`RefineConfig`): sub-cell ICP refinement of a match (beyond the paper);
* ``guard`` (:class:`GuardConfig`): which matches are taken (beyond the paper);
* ``csm``, ``odometry``, ``loop`` (:class:`CorrelativeConfig`, :class:`OdometryModelConfig`,
  :class:`LoopClosureConfig`): the correlative front end of the ``"full"`` preset, its odometry
  model and its loop closure (:mod:`platoon_env.slam.submaps`).

Every field is validated against its domain when the dataclass is made (a real number is finite
and never a bool, a count is an ``int``; see :mod:`platoon_env.slam._fields`), and the constraints
between fields when the :class:`SlamConfig` is made; errors name the field's full path and the
value (``SlamConfig.search.spread_xy_base_m must be > 0, got 0.0``). To change fields, use
:meth:`SlamConfig.replace`: ``cfg.replace(cell_size_m=0.1)``, ``cfg.replace(**{"guard.enabled":
False})`` or, for several fields of one stage, ``cfg.replace(search={"rounds": 3, "n_candidates":
60})``.

The paper's values are the defaults where the paper gives one: 0.2 m cells, N = 100 x 100 cells,
p_add = 0.05, p_min = 0.0001, b_M threshold 0.5, b_E threshold 0.9, 50 random candidates, one round.
Everything the paper leaves open is documented here and per field.

**Candidate spread** (``search.spread_*``). Candidate 0 is always the dead-reckoning prediction; the other
``n_candidates - 1`` are drawn from a Gaussian centred on it whose standard deviations grow with the
odometry increment ``(dx, dy, dθ)`` since the previous scan (``d = hypot(dx, dy)``)::

    σ_xy = spread_xy_base_m + spread_xy_per_m · d + spread_xy_per_rad · |dθ|
    σ_θ  = spread_theta_base_rad + spread_theta_per_rad · |dθ| + spread_theta_per_m · d

(odometry error grows with the distance rolled and the angle turned: for a robot creeping 4.5 cm
per scan σ_xy ≈ 2 cm and σ_θ ≈ 0.5°; for a logged robot moving 1 m per scan σ_xy ≈ 14 cm and
σ_θ ≈ 6° plus 0.12 of the turn). With
``rounds > 1`` the search is coarse-to-fine: round ``r`` draws ``n_candidates`` new poses around
the pose read off round ``r - 1`` with the spread times ``round_shrink ** r``.

**How the candidates are drawn.** A randomised quasi-Monte Carlo set: the first ``n - 1`` points
of the 3-D Halton sequence (bases 2, 3, 5), shifted by one uniform random vector modulo 1
(Cranley-Patterson rotation) and mapped through the Gaussian quantile function. Every candidate is
still a random draw from the same Gaussian, but the 49 cover it evenly instead of clumping, so the
best ones lie closer to the peak of λ than i.i.d. Gaussian draws do (measured against a map built
from true poses: heading error of the best candidate 1.4 mrad, 1.7 mrad with i.i.d. draws).

**How the pose is read off the scored candidates** (``search.readout``). On 0.2 m cells λ of eq. (2) is
piecewise constant in the pose, so the single best of 50 noisy samples jumps about the top of λ
from scan to scan, and the map, built at those poses, follows. ``"top_mean"`` (default) takes the
λ-weighted mean of the ``search.readout_k`` best candidates, weights ``λ_i - λ_(k+1)`` (λ of the best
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
i.i.d. Gaussian candidates    35/36   0.033 / 0.23 m      0.42 m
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

**Scanner and grid resolution.** ``maps.p_add`` is meant for the paper's LRS (0.25° beams) on 0.2 m
cells. A surface puts ``∝ cell / Δφ`` returns on a cell, so eq. (1) uses
``p_add · (Δφ / p_add_beam_spacing_rad) · (p_add_cell_size_m / cell_size_m)`` (at most 0.5): the
same evidence per cell for any scanner and grid. It is exactly 0.05 for the paper's sensor and
grid, 0.2 for a 1° scanner. Setting a reference to 0 disables its factor.

**Cap of eq. (1).** ``0.5 + p_add·n`` is capped at ``maps.p_hit_max`` (< 1), by default ``1 - p_min``,
so a densely hit cell carries as much evidence as a traversed one.

**Free space.** Cells a beam passed through get p_min. Near grazing incidence the last
``cell / sin(α)`` metres of a beam run inside the cells of the very surface it hits; the free part
of each return's ray therefore stops ``maps.free_margin_m + maps.free_surface_cells · cell / sin(α)``
short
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
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from functools import lru_cache
from typing import Any, ClassVar

from platoon_env.config import _validate as v
from platoon_env.config._validate import ConfigError
from platoon_env.slam._fields import check_fields, choice, count, flag, interval, real

__all__ = ["SlamConfig", "MapsConfig", "SearchConfig", "RecoveryConfig", "RefineConfig", "GuardConfig",
           "CorrelativeConfig", "OdometryModelConfig", "LoopClosureConfig", "STAGES", "PRESETS", "READOUTS",
           "preset", "logit", "nest_flat_fields"]

PRESETS = ("paper", "improved", "full")
FRONT_ENDS = ("candidates", "correlative")
LOOP_KERNELS = ("geman_mcclure", "cauchy")
READOUTS = ("top_mean", "argmax")
_TWO_PI = 2.0 * math.pi


def logit(p: float) -> float:
    """Log-odds ``log(p / (1 - p))`` of a probability in (0, 1)."""
    return math.log(p / (1.0 - p))


class _Stage:
    """A stage's frozen dataclass: its fields are checked against their domains when it is made,
    then :meth:`_check` tests the constraints between them. ``PATH`` names it in errors."""

    PATH: ClassVar[str] = "SlamConfig"

    def __post_init__(self) -> None:
        check_fields(self, self.PATH)
        self._check()

    def _check(self) -> None:
        """Constraints between this stage's fields (none by default)."""


@dataclass(frozen=True)
class MapsConfig(_Stage):
    """Eq. (1) measurement maps, the b_M / b_E thresholds of eqs. (3)-(4) and the EM's clamped
    log-odds of eqs. (6)-(7) (module docstring: scanner and grid resolution, cap, free space)."""

    PATH: ClassVar[str] = "SlamConfig.maps"

    p_add: float = interval(0.05, 0.0, 0.5, lo_open=True)  # [-] probability added per laser return in a cell
    p_add_beam_spacing_rad: float = real(math.radians(0.25), ge=0.0, le=_TWO_PI)  # [rad] p_add's beam spacing; 0: off
    p_add_cell_size_m: float = real(0.2, ge=0.0, le=5.0)  # [m] cell size p_add is meant for; 0: off
    p_min: float = interval(0.0001, 0.0, 0.5, lo_open=True, hi_open=True)  # [-] p of a cell a beam passed through
    p_hit_max: float = interval(0.9999, 0.5, 1.0, lo_open=True, hi_open=True)  # [-] cap of 0.5 + p_add*n
    free_on_no_return: bool = flag(True)  # no-return beams mark free cells up to max range (window edge)
    free_margin_m: float = real(0.0, ge=0.0)  # [m] a return's free ray stops this far short of the return ...
    free_surface_cells: float = real(4.0, ge=0.0)  # [cells] ... plus this many cells / sin(incidence angle)
    measurement_threshold: float = interval(0.5, 0.0, 1.0, lo_open=True, hi_open=True)  # [-] b_M = [p_M > this]
    occupied_threshold: float = interval(0.9, 0.0, 1.0, lo_open=True, hi_open=True)  # [-] b_E = [p_E > this]
    logodds_min: float = real(-6.9, lt=0.0)  # [-] lower clamp of the EM log-odds (p ~ 0.001)
    logodds_max: float = real(6.9, gt=0.0)  # [-] upper clamp of the EM log-odds (p ~ 0.999)

    def _check(self) -> None:
        if self.logodds_max <= self.logodds_occupied:
            raise ConfigError(
                f"{self.PATH}.logodds_max must exceed logit(occupied_threshold) = {self.logodds_occupied:.4g} or "
                f"no cell can ever be occupied, got {self.logodds_max!r}")

    @property
    def logodds_occupied(self) -> float:
        """``logit(occupied_threshold)``: b_E = 1 where the EM log-odds exceed this (eq. 4)."""
        return logit(self.occupied_threshold)


@dataclass(frozen=True)
class SearchConfig(_Stage):
    """The candidate search of §3.3 (Fig. 4): the candidates' spread, coarse-to-fine rounds, the
    read-out, which returns are scored and when a match counts (module docstring)."""

    PATH: ClassVar[str] = "SlamConfig.search"

    n_candidates: int = count(50, le=100_000)  # [-] poses scored per round, the current best included
    rounds: int = count(1, le=10)  # [-] coarse-to-fine rounds (1 in the paper)
    round_shrink: float = interval(0.4, 0.0, 1.0, lo_open=True)  # [-] spread factor applied per extra round
    spread_xy_base_m: float = real(0.015, gt=0.0, le=10.0)  # [m] std of the x/y offsets with no motion
    spread_xy_per_m: float = real(0.12, ge=0.0, le=2.0)  # [m/m] extra x/y std per metre travelled
    spread_xy_per_rad: float = real(0.05, ge=0.0, le=5.0)  # [m/rad] extra x/y std per radian turned
    spread_theta_base_rad: float = real(math.radians(0.25), ge=0.0, le=_TWO_PI)  # [rad] heading std with no motion
    spread_theta_per_rad: float = real(0.12, ge=0.0, le=5.0)  # [rad/rad] extra heading std per radian turned
    spread_theta_per_m: float = real(0.1, ge=0.0, le=5.0)  # [rad/m] extra heading std per metre travelled
    readout: str = choice("top_mean", READOUTS)  # λ-weighted mean of the best readout_k | the best
    readout_k: int = count(10, le=100_000)  # [-] candidates averaged by "top_mean"
    match_range_m: float = real(0.0, ge=0.0)  # [m] score only returns within this range of the robot; 0: all
    match_known_only: bool = flag(False)  # score only returns landing on decided EM cells at the prediction
    known_free_logodds: float = real(0.1, ge=0.0)  # [-] with match_known_only: a cell is decided free if l < -this
    min_valid_points: int = count(10, ge=0)  # [-] fewer returns than this: the match is not accepted


@dataclass(frozen=True)
class RecoveryConfig(_Stage):
    """The recovery search (beyond the paper; ``lambda_ratio = 0``: off): a match whose best λ is
    below ``lambda_ratio`` x the median λ of the last ``history`` accepted matches (typically a wheel
    slip far outside the candidates' spread) is searched again with the base spreads widened by
    ``spread_xy_m`` / ``spread_theta_rad`` and ``candidates_factor`` x the candidates per round;
    the search with the larger λ wins. The guard's wide search (:class:`GuardConfig`) is the same
    search."""

    PATH: ClassVar[str] = "SlamConfig.recovery"

    lambda_ratio: float = interval(0.0, 0.0, 1.0)  # [-] re-search if best λ < this x median λ of recent matches
    history: int = count(20, le=100_000)  # [-] accepted matches that median is taken over
    min_history: int = count(5)  # [-] accepted matches needed before any recovery search
    spread_xy_m: float = real(0.3, ge=0.0, le=10.0)  # [m] added to search.spread_xy_base_m
    spread_theta_rad: float = real(math.radians(20.0), ge=0.0, le=_TWO_PI)  # [rad] added to spread_theta_base_rad
    candidates_factor: int = count(4, le=100)  # [-] this x search.n_candidates per round

    def _check(self) -> None:
        if self.min_history > self.history:
            raise ConfigError(f"{self.PATH}.min_history must be <= history ({self.history}), got "
                              f"{self.min_history!r}")

    @property
    def enabled(self) -> bool:
        return self.lambda_ratio > 0.0


@dataclass(frozen=True)
class RefineConfig(_Stage):
    """Sub-cell refinement (beyond the paper; ``iterations = 0``: off): point-to-point ICP of an
    accepted match's returns against the hit centroids of the EM's occupied cells
    (:mod:`platoon_env.slam.fused.refine`)."""

    PATH: ClassVar[str] = "SlamConfig.refine"

    iterations: int = count(0, ge=0, le=1000)  # [-] ICP iterations
    search_cells: int = count(2, ge=0, le=20)  # [cells] a return is paired within (2·this + 1)² cells around it
    max_pair_m: float = real(0.4, gt=0.0)  # [m] farthest centroid a return is paired with
    max_shift_cells: float = real(3.0, ge=0.0)  # [cells] refined pose kept only if it moved at most this ...
    max_rotation_rad: float = real(math.radians(3.0), ge=0.0, le=math.pi)  # [rad] ... and turned at most this
    min_pairs: int = count(20)  # [-] fewer pairs in an iteration: keep the matched pose


@dataclass(frozen=True)
class GuardConfig(_Stage):
    """The guard (beyond the paper; ``enabled = False``: the estimator without it): a match is taken
    only when the scan supports it (:mod:`platoon_env.slam.fused.guard`, and for the correlative
    front end :mod:`platoon_env.slam.submaps`); rejected scans are not merged."""

    PATH: ClassVar[str] = "SlamConfig.guard"

    enabled: bool = flag(True)  # everything the guard adds (gating, wide search, uncertainty)
    lambda_ratio: float = interval(0.5, 0.0, 1.0)  # [-] correlative front end: quality < this x median: not taken
    recover_after: int = count(2, le=100_000)  # [-] correlative front end: this many rejections in a row: a wide search
    merge_after: int = count(10, le=100_000)  # [-] rejections in a row after which scans are merged at the prediction


@dataclass(frozen=True)
class CorrelativeConfig(_Stage):
    """The correlative front end (``SlamConfig.front_end = "correlative"``, one robot): a likelihood
    field searched by exact multi-resolution search, grouped into submaps
    (:mod:`platoon_env.slam.submaps`, :mod:`platoon_env.slam.correlative`)."""

    PATH: ClassVar[str] = "SlamConfig.csm"

    resolution_m: float = interval(0.05, 0.01, 1.0, unit="m")  # [m] cell of the likelihood field and translation step
    sigma_m: float = real(0.1, gt=0.0, le=5.0)  # [m] std of a return about the nearest mapped return
    outlier_probability: float = interval(0.1, 0.0, 1.0, lo_open=True, hi_open=True)  # [-] likelihood floor
    effective_points: float = real(40.0, gt=0.0)  # [-] independent returns a scan is worth
    max_range_m: float = real(30.0, gt=0.0, le=200.0)  # [m] farther returns are neither matched nor inserted
    max_points: int = count(400, le=10_000)  # [-] a scan with more returns is thinned to about this many
    min_angle_step_rad: float = real(math.radians(0.1), gt=0.0, le=math.pi)  # [rad] finest angular step of the search
    degenerate_sigma_m: float = real(0.15, gt=0.0)  # [m] guard: a match whose landscape spreads farther is degenerate
    window_sigmas: float = real(3.0, gt=0.0, le=20.0)  # [-] search window: this many odometry stds each way
    min_quality: float = interval(0.3, 0.0, 1.0)  # [-] guard: mean likelihood-field value needed to take a match
    recover_xy_m: float = real(2.0, gt=0.0, le=20.0)  # [m] half width of the wide search after sustained rejections
    recover_theta_rad: float = real(math.pi, gt=0.0, le=math.pi)  # [rad] its half width in heading (all headings)
    recover_min_ratio: float = interval(0.8, 0.0, 1.0)  # [-] the wide search is taken only at this x the median quality
    submap_travel_m: float = real(8.0, gt=0.0, le=200.0)  # [m] a submap is finished after this much travel ...
    submap_max_scans: int = count(200, ge=2, le=100_000)  # [-] ... or this many scans


@dataclass(frozen=True)
class OdometryModelConfig(_Stage):
    """The correlative front end's odometry model: 1 sigma of a scan-to-scan increment, growing with
    the distance rolled and the angle turned, optionally scaled to the robot's odometry."""

    PATH: ClassVar[str] = "SlamConfig.odometry"

    xy_base_m: float = real(0.03, gt=0.0)  # [m] with no motion
    xy_per_m: float = real(0.1, ge=0.0)  # [m/m] per metre rolled
    xy_per_rad: float = real(0.1, ge=0.0)  # [m/rad] per radian turned
    theta_base_rad: float = real(math.radians(1.0), gt=0.0)  # [rad] with no motion
    theta_per_rad: float = real(0.15, ge=0.0)  # [rad/rad] per radian turned
    theta_per_m: float = real(math.radians(3.0), ge=0.0)  # [rad/m] per metre rolled
    adapt: bool = flag(False)  # scale the model to this robot's odometry (from the taken matches' corrections)
    adapt_history: int = count(50)  # [-] corrections the scale is estimated from
    adapt_min_samples: int = count(10)  # [-] corrections needed before it is
    adapt_min: float = real(0.25, gt=0.0)  # [-] smallest factor on the model's sigmas
    adapt_max: float = real(4.0, gt=0.0)  # [-] largest
    robust_sigmas: float = real(3.0, gt=0.0)  # [-] Cauchy scale of the pose graph's odometry factors

    def _check(self) -> None:
        if self.adapt_max < self.adapt_min:
            raise ConfigError(f"{self.PATH}.adapt_max must be >= adapt_min ({self.adapt_min}), got "
                              f"{self.adapt_max!r}")


@dataclass(frozen=True)
class LoopClosureConfig(_Stage):
    """Loop closure of the correlative front end (``enabled``; needs gtsam, the "slam" extra; the
    posegraph and submaps module docstrings)."""

    PATH: ClassVar[str] = "SlamConfig.loop"

    enabled: bool = flag(False)
    every_m: float = real(3.0, gt=0.0)  # [m] a loop-closure search every time the robot travelled this far
    search_xy_m: float = real(4.0, gt=0.0, le=20.0)  # [m] half width of the search (no odometry prior)
    search_theta_rad: float = real(math.radians(20.0), gt=0.0, le=math.pi)  # [rad] its half width in heading
    angle_step_rad: float = real(math.radians(0.05), gt=0.0, le=math.pi)  # [rad] coarsest angular step of the search
    min_quality: float = interval(0.55, 0.0, 1.0)  # [-] mean likelihood-field value a loop closure needs
    max_spread_m: float = real(0.15, gt=0.0)  # [m] a closure whose landscape spreads farther is ambiguous
    unique_margin: float = real(3.0, ge=0.0)  # [-] log-likelihood by which it must beat every pose 3 sigma / 3° away
    max_distance_m: float = real(15.0, gt=0.0)  # [m] submaps whose centre is farther are not searched
    max_candidates: int = count(2)  # [-] nearest finished submaps searched per search
    min_separation_m: float = real(20.0, gt=0.0)  # [m] only submaps left at least this far back along the path
    robust_scale: float = real(1.0, gt=0.0)  # [-] robust kernel scale of closures x the drift bound below
    gate_sigmas: float = real(3.0, gt=0.0)  # [-] a closure farther than this x sigma from the graph's: not added
    robust_kernel: str = choice("geman_mcclure", LOOP_KERNELS)  # redescending | "cauchy" (posegraph docstring)
    drift_base_m: float = real(0.3, gt=0.0)  # [m] position drift the front end may build up: base ...
    drift_per_m: float = real(0.03, ge=0.0)  # [m/m] ... plus this per metre travelled between the two scans
    min_sigma_xy_m: float = real(0.02, gt=0.0)  # [m] floor of a constraint's position std
    min_sigma_theta_rad: float = real(math.radians(0.5), gt=0.0)  # [rad] floor of its heading std
    extra_iterations: int = count(2, ge=0, le=100)  # [-] extra iSAM2 relinearisations after a loop closure
    rerender_m: float = real(0.05, gt=0.0)  # [m] map re-rendered when optimised poses move more
    cache_submaps: int = count(12, le=1000)  # [-] finished submaps whose search grids are kept


#: the stages of :class:`SlamConfig`: field name -> dataclass
STAGES: dict[str, type] = {"maps": MapsConfig, "search": SearchConfig, "recovery": RecoveryConfig,
                           "refine": RefineConfig, "guard": GuardConfig, "csm": CorrelativeConfig,
                           "odometry": OdometryModelConfig, "loop": LoopClosureConfig}


@dataclass(frozen=True)
class SlamConfig(_Stage):
    """Every parameter of the SLAM estimators: the grid shared by all stages, then one frozen
    dataclass per stage (module docstring)."""

    PATH: ClassVar[str] = "SlamConfig"

    # --- the grid (paper §3.1, §3.3): EM and measurement maps share it
    cell_size_m: float = interval(0.2, 0.01, 5.0, unit="m")  # [m] edge of a grid cell
    window_cells: int = count(100, ge=2, le=2000)  # [cells] a measurement map is window_cells² (N = 10,000)
    grid_offset_m: float = real(0.125)  # [m] EM grid lines at grid_offset_m + j * cell_size_m (x and y)
    align_grid: bool = flag(False)  # orient the EM grid along the first scan's dominant wall direction
    em_margin_cells: int = count(100, ge=0, le=2000)  # [cells] extra room added on a side when the EM grows
    # --- the estimators
    seed_own_scan: bool = flag(True)  # a follower's first own scan is merged into its EM at its known pose
    # a first leader message that arrives late (earlier ones lost) starts the map where the leader's
    # odometry since its known initial pose says it was (False: at that initial pose)
    leader_start_by_odometry: bool = flag(True)
    front_end: str = choice("candidates", FRONT_ENDS)  # the paper's sampled candidates | correlative (one robot)
    # --- the stages
    maps: MapsConfig = field(default_factory=MapsConfig)
    search: SearchConfig = field(default_factory=SearchConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    guard: GuardConfig = field(default_factory=GuardConfig)
    csm: CorrelativeConfig = field(default_factory=CorrelativeConfig)
    odometry: OdometryModelConfig = field(default_factory=OdometryModelConfig)
    loop: LoopClosureConfig = field(default_factory=LoopClosureConfig)

    def _check(self) -> None:
        for name, cls in STAGES.items():
            v.instance(self.PATH, name, getattr(self, name), cls)
        if self.loop.enabled and self.front_end != "correlative":
            raise ConfigError(f"{self.PATH}.loop.enabled needs front_end='correlative', got "
                              f"front_end={self.front_end!r}")
        if self.front_end == "correlative":
            self._check_submap_size()
        if self.recovery.enabled or self.guard.enabled:  # the guard's wide search is the recovery search
            self._check_wide_search()

    def _check_submap_size(self) -> None:
        c = self.csm
        cells = 2.0 * (c.max_range_m + c.submap_travel_m + 2.0) / c.resolution_m
        if cells > 8000:
            raise ConfigError(f"{self.PATH}.csm: a submap of 2 x (max_range_m + submap_travel_m + 2 m) at "
                              f"resolution_m={c.resolution_m!r} would be {cells:.0f} cells wide (more than 8000); "
                              "use coarser cells or a shorter range")

    def _check_wide_search(self) -> None:
        # the recovery search's spreads and candidates must pass the search's own bounds (far beyond
        # any sensible use, short of exhausting memory or time: a candidate spread of 100 m already
        # needs 136 MB and 60 ms a scan, 10,000 candidates take 7 ms a scan)
        s, r = self.search, self.recovery
        if s.n_candidates * r.candidates_factor > 100_000:
            raise ConfigError(f"{self.PATH}.recovery.candidates_factor x search.n_candidates must be <= 100000, got "
                              f"{r.candidates_factor!r} x {s.n_candidates}")
        if s.spread_xy_base_m + r.spread_xy_m > 10.0:
            raise ConfigError(f"{self.PATH}.search.spread_xy_base_m + recovery.spread_xy_m must be <= 10, got "
                              f"{s.spread_xy_base_m!r} + {r.spread_xy_m!r}")
        if s.spread_theta_base_rad + r.spread_theta_rad > _TWO_PI:
            raise ConfigError(f"{self.PATH}.search.spread_theta_base_rad + recovery.spread_theta_rad must be <= "
                              f"2 pi, got {s.spread_theta_base_rad!r} + {r.spread_theta_rad!r}")

    # ------------------------------------------------------------------ changing fields
    def replace(self, **changes: Any) -> SlamConfig:
        """A copy with ``changes`` (validated like a new configuration): a field of the grid by its
        name (``cell_size_m=0.1``), a stage's field by its path (``**{"guard.enabled": False}``),
        several fields of a stage as a mapping (``search={"rounds": 3, "readout_k": 5}``) or a
        whole stage (``search=SearchConfig(...)``). Raises ConfigError for an unknown name."""
        top: dict[str, Any] = {}
        staged: dict[str, dict[str, Any]] = {}
        for key, value in changes.items():
            stage, _, name = key.partition(".")
            if name:
                staged.setdefault(stage, {})[name] = value
            elif stage in STAGES and isinstance(value, Mapping):
                staged.setdefault(stage, {}).update(value)
            else:
                top[key] = value
        names = {f.name for f in fields(self)}
        for key in list(top) + list(staged):
            if key not in names:
                raise ConfigError(f"{self.PATH} has no field {key!r}")
        for stage, values in staged.items():
            if stage not in STAGES:
                raise ConfigError(f"{self.PATH}.{stage} is not a stage; stages: {tuple(STAGES)}")
            current = top.get(stage, getattr(self, stage))
            unknown = sorted(set(values) - {f.name for f in fields(current)})
            if unknown:
                raise ConfigError(f"{self.PATH}.{stage} has no field(s) {unknown}")
            top[stage] = replace(current, **values)
        return replace(self, **top)

    def with_cell_size(self, cell_size_m: float) -> SlamConfig:
        """Same configuration on a grid of ``cell_size_m`` cells, keeping the window's size in metres
        (and, through ``maps.p_add_cell_size_m``, the evidence per cell)."""
        v.positive(self.PATH, "cell_size_m", cell_size_m)
        cells = max(2, int(round(self.window_m / float(cell_size_m))))
        return replace(self, cell_size_m=float(cell_size_m), window_cells=cells)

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
    def recovery_search(self) -> SearchConfig:
        """The search of the recovery search (and of the guard's wide search): base spreads widened
        by ``recovery.spread_xy_m`` / ``recovery.spread_theta_rad``, ``recovery.candidates_factor``
        times the candidates per round (cached per configuration)."""
        return _recovery_search(self.search, self.recovery)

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
        * a recovery search (``recovery.lambda_ratio=0.5``): a match whose best λ is below half the
          median of the last 20 is searched again with +0.3 m / +20° of spread and 200 candidates
          per round (:class:`RecoveryConfig`);
        * a sub-cell refinement (``refine.iterations=10``): point-to-point ICP of the returns
          against the hit centroids of the EM's occupied cells (:mod:`platoon_env.slam.fused.refine`);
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
        return cls().replace(window_cells=200, search={"rounds": 3}, maps={"p_add": 0.1, "p_min": 0.3},
                             recovery={"lambda_ratio": 0.5}, refine={"iterations": 10}).with_cell_size(0.1)

    @classmethod
    def full(cls) -> SlamConfig:
        """The correlative front end with submaps and loop closure (``front_end="correlative"``,
        ``loop.enabled``; :mod:`platoon_env.slam.submaps`): the preset for real logs."""
        return cls.improved().replace(front_end="correlative", **{"loop.enabled": True})


@lru_cache(maxsize=8)
def _recovery_search(search: SearchConfig, recovery: RecoveryConfig) -> SearchConfig:
    return replace(search, spread_xy_base_m=search.spread_xy_base_m + recovery.spread_xy_m,
                   spread_theta_base_rad=search.spread_theta_base_rad + recovery.spread_theta_rad,
                   n_candidates=search.n_candidates * recovery.candidates_factor)


#: prefixes of the single-level field names of a SlamConfig saved before it had stages -> stage
_FLAT_PREFIXES = (("recovery_", "recovery", ""), ("refine_", "refine", ""), ("guard_", "guard", ""),
                  ("csm_", "csm", ""), ("submap_", "csm", "submap_"), ("odom_", "odometry", ""),
                  ("loop_", "loop", ""))
_FLAT_NAMES = {"guard": "guard.enabled", "loop_closure": "loop.enabled"}


def nest_flat_fields(data: Mapping[str, Any]) -> dict[str, Any]:
    """The fields of a :class:`SlamConfig` written as one level of names (``guard``,
    ``refine_iterations``, ``p_add``, as configurations were saved before the stages) sorted into
    their stages, for ``SlamConfig(**...)`` with the stages made from their dicts; a dict already
    nested is returned as it is. ``sampling`` (the only candidates are Halton points) must be
    ``"halton"``; unknown names are kept at the top (the caller reports them)."""
    if not any(k in _FLAT_NAMES or k.startswith(tuple(p for p, _, _ in _FLAT_PREFIXES)) or
               k in _STAGE_FIELDS for k in data if k not in STAGES):
        return dict(data)
    out: dict[str, Any] = {}
    for key, value in data.items():
        if key == "sampling":
            if value != "halton":
                raise ConfigError(f"SlamConfig.sampling {value!r} is not available; the candidates are Halton points")
            continue
        path = _FLAT_NAMES.get(key) or _STAGE_FIELDS.get(key)
        for prefix, stage, keep in _FLAT_PREFIXES:
            if path is None and key.startswith(prefix):
                path = f"{stage}.{keep}{key[len(prefix):]}"
        if path is None:
            out[key] = value
        else:
            stage, name = path.split(".")
            out.setdefault(stage, {})[name] = value
    return out


#: the fields of the maps and search stages, which kept their names
_STAGE_FIELDS = {f.name: f"{stage}.{f.name}" for stage in ("maps", "search") for f in fields(STAGES[stage])}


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
