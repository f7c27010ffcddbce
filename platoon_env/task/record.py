"""The per-step record: every per-follower quantity the simulator computes, by name, with its unit.

After each step (and at reset) the core writes one row per follower of every world into a table
``(E, F, K)`` (float64; flags are 0/1) whose columns are :data:`RECORD_FIELDS`, plus two vector
quantities: the target-path lookahead points and, when the observation asks for it, the own scan
reduced to sectors. Everything else reads it by name: the observation (the default entries are
record columns), the reward terms, the termination rules, the ``info`` dicts (:data:`INFO_FIELDS`)
and ``state()``. A user's reward term or observation entry is plain numpy over a :class:`Record`::

    def energy(rec):                      # (E, F) arrays, one per field
        return -(rec.action_v ** 2 + rec.action_omega ** 2)

Fields are grouped by who may know them: ``estimate`` (what the follower itself measures or
receives — what a deployable policy may observe), ``setpoint`` (the formation it is told),
``truth`` (the simulator's ground truth: for rewards, metrics and centralised critics, never for a
deployed policy), ``action`` (what it did this step) and ``time``.

Adding a quantity is its computation in :func:`platoon_env.core.kernels.record_kernel` plus one
line here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Field", "RECORD_FIELDS", "INDEX", "INFO_FIELDS", "FLAG_FIELDS", "Record", "ix", "fields_table"]

SOURCES = ("time", "setpoint", "estimate", "truth", "action")


@dataclass(frozen=True)
class Field:
    """One column of the record."""

    name: str
    unit: str
    meaning: str
    source: str  # one of SOURCES
    flag: bool = False  # 0/1 column (read as bool through Record)
    info: bool = False  # in every ``info[agent]``

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"Field.source must be one of {SOURCES}, got {self.source!r}")


_F = Field
#: the columns of the record, in order
RECORD_FIELDS: tuple[Field, ...] = (
    _F("time_s", "s", "simulated time of the world", "time", info=True),
    _F("d1_m", "m", "formation offset set-point (positive = left of the leader's track)", "setpoint", info=True),
    _F("d2_m", "m", "formation gap set-point (arc length behind the leader)", "setpoint", info=True),
    _F("own_speed_mps", "m/s", "own linear speed from wheel odometry", "estimate"),
    _F("own_yaw_rate_radps", "rad/s", "own yaw rate from wheel odometry", "estimate"),
    _F("leader_speed_mps", "m/s", "leader speed v_t from its latest broadcast", "estimate"),
    _F("path_lateral_error_m", "m", "y_d: lateral error from the own target path (positive = left)", "estimate"),
    _F("path_heading_error_rad", "rad", "theta_d: own heading minus the target path's heading", "estimate"),
    _F("path_curvature_per_m", "1/m", "target-path curvature at the projection (1/rho_d)", "estimate"),
    _F("gap_estimate_m", "m", "l_t: gap along the estimated leader track to the leader", "estimate"),
    _F("gap_error_estimate_m", "m", "l_t - d2: estimated gap minus the set-point", "estimate"),
    _F("path_remaining_m", "m", "known target path ahead of the projection (to the newest leader pose)",
       "estimate", info=True),
    _F("forward_clearance_m", "m", "the free distance ahead the follower can vouch for: its scan's; blind, the "
                                   "gap to the robot ahead or its last good scan re-read; 0 when lost (SafetySpec)",
       "estimate", info=True),
    _F("leader_age_s", "s", "age of the newest leader pose on the track (since its scan was taken)", "estimate",
       info=True),
    _F("time_to_collision_s", "s", "forward clearance / own speed (999 when not closing in)", "estimate", info=True),
    _F("forward_valid", "-", "fraction of the own latest scan's forward beams with a valid reading (not dropped, "
                             "not behind a dead sector)", "estimate"),
    _F("sees_ahead", "-", "the own latest scan sees ahead (forward_valid >= SafetySpec.min_forward_valid)",
       "estimate", flag=True),
    _F("scan_clearance_m", "m", "forward clearance on the latest scan less the odometry distance since; blind, "
                                "the last scan that saw re-read from the odometry pose", "estimate"),
    _F("peer_gap_m", "m", "distance to the robot ahead from its broadcast, less radii and uncertainties (999: "
                          "not usable: stale, off the path or not ahead)", "estimate"),
    _F("peer_age_s", "s", "age of what the follower knows of the robot ahead (999: nothing)", "estimate"),
    _F("pose_lost", "-", "with SLAM: the own-pose uncertainty exceeds SafetySpec.max_pose_sigma_m or no scan "
                         "matched over max_unmatched_m (it stops)",
       "estimate", flag=True),
    _F("est_x_m", "m", "own position estimate, x (map frame)", "estimate"),
    _F("est_y_m", "m", "own position estimate, y (map frame)", "estimate"),
    _F("est_theta_rad", "rad", "own heading estimate (map frame)", "estimate"),
    _F("pose_uncertainty_m", "m", "1-sigma position uncertainty of the own estimate (0 with ground truth; grows "
                                  "while blind)", "estimate", info=True),
    _F("leader_pose_uncertainty_m", "m", "1-sigma position uncertainty of the newest leader estimate", "estimate",
       info=True),
    _F("new_scan", "-", "a scan period ended this step (new scans, broadcast, localisation)", "time", flag=True,
       info=True),
    _F("tracking_error_m", "m", "true abs(y - d1): lateral distance from the leader's true track minus the offset",
       "truth", info=True),
    _F("lateral_offset_m", "m", "true signed lateral distance y from the leader's true track", "truth", info=True),
    _F("gap_error_m", "m", "true l - d2: gap along the leader's true track minus the set-point", "truth", info=True),
    _F("gap_m", "m", "true gap l along the leader's true track", "truth", info=True),
    _F("path_tracking_error_m", "m", "the paper's path-tracking error: the true pose's lateral distance from the "
                                     "own target path", "truth", info=True),
    _F("pose_error_m", "m", "own position estimate vs truth", "truth", info=True),
    _F("heading_error_rad", "rad", "abs(own heading estimate - true heading)", "truth", info=True),
    _F("leader_pose_error_m", "m", "newest leader-track pose vs the leader's true position at that scan", "truth",
       info=True),
    _F("leader_visible", "-", "the own latest scan has a beam on the leader's body", "truth", flag=True, info=True),
    _F("collided", "-", "the follower hit a wall, a robot or a person (it stops for good)", "truth", flag=True,
       info=True),
    _F("x_m", "m", "true position, x (map frame)", "truth"),
    _F("y_m", "m", "true position, y (map frame)", "truth"),
    _F("theta_rad", "rad", "true heading (map frame)", "truth"),
    _F("speed_mps", "m/s", "true linear speed", "truth"),
    _F("yaw_rate_radps", "rad/s", "true yaw rate", "truth"),
    _F("action_v", "-", "normalised speed action applied this step, in [-1, 1]", "action"),
    _F("action_omega", "-", "normalised yaw-rate action applied this step, in [-1, 1]", "action"),
    _F("action_change_sq", "-", "sum((a - a_prev)^2): squared change of the normalised action since the last step",
       "action"),
)

#: name -> column
INDEX: dict[str, int] = {f.name: i for i, f in enumerate(RECORD_FIELDS)}
if len(INDEX) != len(RECORD_FIELDS):  # pragma: no cover - a duplicated name is a programming error
    raise RuntimeError("duplicate record field names")
#: the record fields in every ``info[agent]`` (in this order)
INFO_FIELDS: tuple[str, ...] = tuple(f.name for f in RECORD_FIELDS if f.info)
#: the 0/1 fields
FLAG_FIELDS: tuple[str, ...] = tuple(f.name for f in RECORD_FIELDS if f.flag)
N_FIELDS = len(RECORD_FIELDS)


def ix(name: str) -> int:
    """The column of record field ``name`` (KeyError naming the known fields otherwise)."""
    try:
        return INDEX[name]
    except KeyError:
        raise KeyError(f"unknown record field {name!r}; fields are {list(INDEX)}") from None


class Record:
    """The record of one step of a batch: ``E`` worlds x ``F`` followers.

    ``rec.NAME`` is field ``NAME`` as an ``(E, F)`` array (a view for numbers; a new bool array for
    flags); ``rec["NAME"]`` the same. ``rec.lookahead_xy_m`` ``(E, F, P, 2)``: target-path points
    ahead in the follower's frame; ``rec.scan_sectors`` ``(E, F, S)``: the own scan reduced to
    sector minima divided by the maximum range (empty when no observation uses it); ``rec.live``
    ``(E, F)``: the followers in the episode at this step (the others' rows are stale).
    ``rec.config`` is the env's :class:`~platoon_env.config.EnvConfig`.
    """

    __slots__ = ("table", "lookahead_xy_m", "scan_sectors", "live", "config")

    def __init__(self, table: np.ndarray, lookahead_xy_m: np.ndarray, scan_sectors: np.ndarray, live: np.ndarray,
                 config: Any = None) -> None:
        self.table = table
        self.lookahead_xy_m = lookahead_xy_m
        self.scan_sectors = scan_sectors
        self.live = live
        self.config = config

    def __getattr__(self, name: str) -> np.ndarray:
        i = INDEX.get(name)
        if i is None:
            raise AttributeError(f"the record has no field {name!r}; fields are {list(INDEX)}")
        col = self.table[..., i]
        return col != 0.0 if RECORD_FIELDS[i].flag else col

    def __getitem__(self, name: str) -> np.ndarray:
        return self.__getattr__(name)

    @property
    def shape(self) -> tuple[int, int]:
        """``(E, F)``."""
        return self.table.shape[:2]

    def row(self, e: int, f: int) -> dict[str, float | bool]:
        """Follower ``f`` of world ``e`` as a dict (flags as bool)."""
        values = self.table[e, f].tolist()
        return {fl.name: (bool(v) if fl.flag else v) for fl, v in zip(RECORD_FIELDS, values)}


def fields_table(source: str | None = None) -> str:
    """The record fields (optionally of one ``source``) as a Markdown table: name, unit, source,
    in info, meaning — the table the docs and the env docstring show."""
    rows = ["| field | unit | source | in info | meaning |", "|---|---|---|---|---|"]
    for f in RECORD_FIELDS:
        if source is None or f.source == source:
            rows.append(f"| `{f.name}` | {f.unit} | {f.source} | {'yes' if f.info else ''} | {f.meaning} |")
    return "\n".join(rows)
