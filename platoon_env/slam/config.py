"""Parameters of the paper's SLAM pose estimator (§3), as a frozen, validated dataclass.

Defaults are the paper's values where the paper gives one (cell 0.2 m, N = 100 x 100 cells,
p_add = 0.05, p_min = 0.0001, b_E threshold 0.9, 50 random candidates); everything the paper leaves
open (candidate spread, clamping, the cap of eq. (1)) is documented per field.

Candidate spread. Candidate 0 is always the dead-reckoning prediction; the others are drawn from a
Gaussian centred on it, in the robot frame of the prediction, with standard deviations that grow
with the odometry increment ``(dx, dy, dtheta)`` since the previous scan (``d = hypot(dx, dy)``)::

    sigma_xy    = spread_xy_base_m + spread_xy_per_m * d + spread_xy_per_rad * |dtheta|
    sigma_theta = spread_theta_base_rad + spread_theta_per_rad * |dtheta| + spread_theta_per_m * d

(odometry error grows with the distance rolled and the angle turned).

Scanner resolution. ``p_add`` is the paper's value for its 270° LRS with 0.25° beams
(``p_add_beam_spacing_rad``). A scanner with beams ``Δφ`` apart puts ``0.25°/Δφ`` times fewer
returns on a cell, so eq. (1) uses ``p_add · Δφ / p_add_beam_spacing_rad`` for it (capped at 0.5):
the same evidence per cell whatever the angular resolution (p_add = 0.05 exactly for the paper's
sensor; 0.2 for a 1° scanner). Set ``p_add_beam_spacing_rad = 0`` to use ``p_add`` as is. With ``rounds > 1`` the
search is coarse-to-fine: round ``r`` draws ``n_candidates`` new poses around the best pose so far
with the spread multiplied by ``round_shrink ** r`` (the best so far is kept as candidate 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from platoon_env import _validate as v
from platoon_env._validate import ConfigError

__all__ = ["SlamConfig", "PRESETS", "preset", "logit"]

PRESETS = ("paper", "improved")


def logit(p: float) -> float:
    """Log-odds ``log(p / (1 - p))`` of a probability in (0, 1)."""
    return math.log(p / (1.0 - p))


@dataclass(frozen=True)
class SlamConfig:
    """Every parameter of the measurement maps, the correlation matching and the EM update."""

    # --- grids (paper §3.1, §3.3)
    cell_size_m: float = 0.2  # [m] edge of a grid cell (EM and measurement maps share the grid)
    window_cells: int = 100  # [cells] the measurement map is window_cells x window_cells (N = 10,000)
    # --- eq. (1) measurement map
    p_add: float = 0.05  # [-] probability added per laser return in a cell
    p_add_beam_spacing_rad: float = math.radians(0.25)  # [rad] beam spacing p_add is meant for; 0: off
    p_min: float = 0.0001  # [-] probability of a cell a beam passed through (free)
    p_hit_max: float = 0.9999  # [-] cap of 0.5 + p_add*n (must stay < 1); 1 - p_min by default
    free_on_no_return: bool = True  # no-return beams mark free cells up to max range / window edge
    free_margin_m: float = 0.0  # [m] a return's free-space ray stops this far short of the return
    free_surface_cells: float = 1.0  # [cells] ... and short by this many cells / sin(incidence angle)
    # --- eqs. (3), (4) binarisation
    measurement_threshold: float = 0.5  # [-] b_M = [p_M > this]
    occupied_threshold: float = 0.9  # [-] b_E = [p_E > this]
    # --- candidate generation (§3.3, Fig. 4)
    n_candidates: int = 50  # [-] poses scored per round, the prediction included
    rounds: int = 1  # [-] coarse-to-fine rounds (1 in the paper)
    round_shrink: float = 0.4  # [-] spread factor applied per extra round
    spread_xy_base_m: float = 0.03  # [m] std of the x/y offsets with no motion
    spread_xy_per_m: float = 0.12  # [m/m] extra x/y std per metre travelled
    spread_xy_per_rad: float = 0.05  # [m/rad] extra x/y std per radian turned
    spread_theta_base_rad: float = math.radians(0.5)  # [rad] heading std with no motion
    spread_theta_per_rad: float = 0.12  # [rad/rad] extra heading std per radian turned
    spread_theta_per_m: float = math.radians(3.0)  # [rad/m] extra heading std per metre travelled
    scan_disc: bool = False  # score only returns inside the disc inscribed in the window
    shared_window: bool = False  # one window (around candidate 0) for all candidates of a round
    match_known_only: bool = False  # score only returns that land on observed EM cells at the prediction
    # --- acceptance
    min_valid_points: int = 10  # [-] fewer in-window returns than this: the match is ignored
    # --- eqs. (6), (7) EM storage
    logodds_min: float = -6.9  # [-] clamp of the EM log-odds (p ~ 0.001)
    logodds_max: float = 6.9  # [-] clamp of the EM log-odds (p ~ 0.999)
    em_margin_cells: int = 100  # [cells] extra room added on each side when the EM grows

    def __post_init__(self) -> None:
        o = "SlamConfig"
        v.positive(o, "cell_size_m", self.cell_size_m)
        v.positive_int(o, "window_cells", self.window_cells, minimum=2)
        v.in_range(o, "p_add", self.p_add, 0.0, 0.5, lo_open=True)
        v.non_negative(o, "p_add_beam_spacing_rad", self.p_add_beam_spacing_rad)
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
        for name in ("spread_xy_base_m", "spread_xy_per_m", "spread_xy_per_rad", "spread_theta_base_rad",
                     "spread_theta_per_rad", "spread_theta_per_m"):
            v.non_negative(o, name, getattr(self, name))
        v.positive_int(o, "min_valid_points", self.min_valid_points, minimum=0)
        v.boolean(o, "match_known_only", self.match_known_only)
        v.boolean(o, "shared_window", self.shared_window)
        v.boolean(o, "scan_disc", self.scan_disc)
        lo = v.finite(o, "logodds_min", self.logodds_min)
        hi = v.finite(o, "logodds_max", self.logodds_max)
        if lo >= 0.0:
            raise ConfigError(f"{o}.logodds_min must be < 0, got {self.logodds_min!r}")
        if hi <= logit(self.occupied_threshold):
            raise ConfigError(
                f"{o}.logodds_max must exceed logit(occupied_threshold) = "
                f"{logit(self.occupied_threshold):.4g} or no cell can ever be occupied, got {self.logodds_max!r}")
        v.positive_int(o, "em_margin_cells", self.em_margin_cells, minimum=0)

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

    def with_cell_size(self, cell_size_m: float) -> SlamConfig:
        """Same configuration on a grid of ``cell_size_m`` cells, keeping the window's size in metres."""
        v.positive("SlamConfig", "cell_size_m", cell_size_m)
        cells = max(2, int(round(self.window_m / float(cell_size_m))))
        return replace(self, cell_size_m=float(cell_size_m), window_cells=cells)

    # ------------------------------------------------------------------ presets
    @classmethod
    def paper(cls) -> SlamConfig:
        """The paper's settings (= ``SlamConfig()``): 0.2 m cells, 100 x 100 window, 50 candidates."""
        return cls()

    @classmethod
    def improved(cls) -> SlamConfig:
        """Beyond the paper: 0.1 m cells over the same 20 m window and a 3-round coarse-to-fine
        search of 50 candidates per round (150 scored poses), which gives sub-cell accuracy."""
        return replace(cls(), rounds=3).with_cell_size(0.1)


def preset(name: str) -> SlamConfig:
    """The named preset: ``"paper"`` or ``"improved"``. Raises ConfigError for any other name."""
    if name == "paper":
        return SlamConfig.paper()
    if name == "improved":
        return SlamConfig.improved()
    raise ConfigError(f"unknown SLAM preset {name!r}; choose one of {PRESETS}")

