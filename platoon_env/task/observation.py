"""Observation terms, the observation layout and action scaling.

An observation is a concatenation of named **terms** (:class:`ObservationTerm`). A term is either a
column of the per-step record (the default entries: :mod:`platoon_env.task.record`), one of the
record's vector quantities (the lookahead points, the scan sectors), or a user function of the
record returning ``(E, F)`` or ``(E, F, size)`` numpy arrays::

    @observation_term("leader_speed_est", low=0.0, high=2.0, unit="m/s")
    def leader_speed(rec):
        return rec.leader_speed_mps

Policies (the paper's controller in ``baselines`` included) read observation entries by name
through :class:`ObservationLayout`, so they never depend on hard-coded indices. The Gymnasium
spaces are built from the layout's bounds by :mod:`platoon_env.envs.spaces`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from dataclasses import field as dataclass_field
from typing import Any

import numpy as np

from platoon_env.config import ConfigError, ObservationConfig, RobotSpec
from platoon_env.task.record import INDEX

__all__ = ["ObservationTerm", "observation_term", "default_observation", "ObservationLayout", "BoundContext",
           "ActionScaler", "MIN_GAP_BOUND_M", "MIN_LOOKAHEAD_BOUND_M", "MAX_LEADER_AGE_S", "VECTOR_SOURCES"]

MAX_LEADER_AGE_S = 60.0  # [s] upper bound of leader_age (older is clipped)
MIN_GAP_BOUND_M = 10.0  # [m] smallest bound of the gap set-point and gap error
MIN_LOOKAHEAD_BOUND_M = 10.0  # [m] smallest bound of the lookahead point coordinates
#: the record's vector quantities a term may copy
VECTOR_SOURCES = ("lookahead", "scan")

#: a bound: a number, or ``(factor, key)`` = factor x a quantity of the :class:`BoundContext`
Bound = float | tuple[float, str]


@dataclass(frozen=True)
class BoundContext:
    """The quantities the default terms' bounds scale with (one env configuration)."""

    max_speed_mps: float = RobotSpec().max_speed_mps  # fastest robot of the platoon
    max_yaw_rate_radps: float = RobotSpec().max_yaw_rate_radps
    gap_bound_m: float = MIN_GAP_BOUND_M  # covers the scenario's gap set-points with room for transients
    max_range_m: float = 30.0  # the longest laser range (bound of forward_clearance)
    lookahead_bound_m: float = MIN_LOOKAHEAD_BOUND_M

    def value(self, bound: Bound) -> float:
        if isinstance(bound, tuple):
            factor, key = bound
            return float(factor) * float(getattr(self, key))
        return float(bound)


@dataclass(frozen=True)
class ObservationTerm:
    """One named part of the observation.

    Exactly one source: ``field`` (a record column, size 1), ``vector`` (``"lookahead"``: the
    ``2 P`` lookahead coordinates; ``"scan"``: the ``S`` scan sectors) or ``fn`` (a function of the
    :class:`~platoon_env.task.record.Record` returning ``(E, F)`` for size 1 or ``(E, F, size)``).
    ``low`` / ``high``: numbers or ``(factor, key)`` scaled by the :class:`BoundContext`; values are
    clipped to them.
    """

    name: str
    size: int = 1
    low: Bound = -math.inf
    high: Bound = math.inf
    unit: str = "-"
    meaning: str = ""
    field: str | None = None
    vector: str | None = None
    fn: Callable[[Any], np.ndarray] | None = dataclass_field(default=None, compare=False)

    def __post_init__(self) -> None:
        where = f"ObservationTerm {self.name!r}"
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"ObservationTerm.name must be a non-empty string, got {self.name!r}")
        if sum(x is not None for x in (self.field, self.vector, self.fn)) != 1:
            raise ConfigError(f"{where}: give exactly one of field, vector, fn")
        if self.field is not None and self.field not in INDEX:
            raise ConfigError(f"{where}: field must be a record field, got {self.field!r}")
        if self.vector is not None and self.vector not in VECTOR_SOURCES:
            raise ConfigError(f"{where}: vector must be one of {VECTOR_SOURCES}, got {self.vector!r}")
        if self.fn is not None and not callable(self.fn):
            raise ConfigError(f"{where}: fn must be callable, got {self.fn!r}")
        if isinstance(self.size, bool) or not isinstance(self.size, int) or self.size < 1:
            raise ConfigError(f"{where}: size must be an integer >= 1, got {self.size!r}")
        if self.field is not None and self.size != 1:
            raise ConfigError(f"{where}: a record field has size 1, got {self.size!r}")

    @property
    def builtin(self) -> bool:
        """Whether the compiled default task fills it (a record field or vector)."""
        return self.fn is None


def observation_term(name: str, *, size: int = 1, low: Bound = -math.inf, high: Bound = math.inf,
                     unit: str = "-", meaning: str = "") -> Callable[[Callable], ObservationTerm]:
    """Decorator: a function of the record as an :class:`ObservationTerm` named ``name``."""

    def wrap(fn: Callable) -> ObservationTerm:
        return ObservationTerm(name, size, low, high, unit, meaning or (fn.__doc__ or "").strip().split("\n")[0],
                               fn=fn)

    return wrap


def default_observation(config: ObservationConfig) -> tuple[ObservationTerm, ...]:
    """The default observation for ``config``: everything from the follower's *estimates*."""
    T = ObservationTerm
    terms = [
        T("own_speed", low=(-2.0, "max_speed_mps"), high=(2.0, "max_speed_mps"), unit="m/s",
          meaning="own linear speed from wheel odometry", field="own_speed_mps"),
        T("own_yaw_rate", low=(-2.0, "max_yaw_rate_radps"), high=(2.0, "max_yaw_rate_radps"), unit="rad/s",
          meaning="own yaw rate from wheel odometry", field="own_yaw_rate_radps"),
        T("leader_speed", low=(-2.0, "max_speed_mps"), high=(2.0, "max_speed_mps"), unit="m/s",
          meaning="leader speed v_t from its latest broadcast", field="leader_speed_mps"),
        T("offset_setpoint", low=-3.0, high=3.0, unit="m",
          meaning="formation offset d1 (positive = left of the leader's track)", field="d1_m"),
        T("gap_setpoint", low=0.0, high=(1.0, "gap_bound_m"), unit="m", meaning="formation gap d2", field="d2_m"),
        T("lateral_error", low=-3.0, high=3.0, unit="m",
          meaning="y_d: lateral error from the target path (positive = left)", field="path_lateral_error_m"),
        T("heading_error", low=-math.pi, high=math.pi, unit="rad",
          meaning="theta_d: own heading minus target-path heading", field="path_heading_error_rad"),
        T("path_curvature", low=-5.0, high=5.0, unit="1/m",
          meaning="target-path curvature at the projection (1/rho_d)", field="path_curvature_per_m"),
        T("gap_error", low=(-1.0, "gap_bound_m"), high=(1.0, "gap_bound_m"), unit="m",
          meaning="l_t - d2: gap along the leader's track minus the set-point", field="gap_error_estimate_m"),
    ]
    if config.safety:
        terms += [
            T("path_remaining", low=0.0, high=(1.0, "gap_bound_m"), unit="m",
              meaning="known target path ahead of the projection, to the newest leader pose",
              field="path_remaining_m"),
            T("forward_clearance", low=0.0, high=(1.0, "max_range_m"), unit="m",
              meaning="free distance straight ahead before the disc touches a return of the own latest scan",
              field="forward_clearance_m"),
            T("leader_age", low=0.0, high=MAX_LEADER_AGE_S, unit="s",
              meaning="age of the newest leader pose on the track (since its scan was taken)", field="leader_age_s"),
        ]
    if config.lookahead_points:
        terms.append(T("lookahead", size=2 * config.lookahead_points, low=(-1.0, "lookahead_bound_m"),
                       high=(1.0, "lookahead_bound_m"), unit="m",
                       meaning=f"{config.lookahead_points} target-path points every {config.lookahead_spacing_m} m "
                               "ahead, (x, y) in the follower's frame", vector="lookahead"))
    if config.include_scan:
        terms.append(T("scan", size=config.scan_sectors, low=0.0, high=1.0,
                       meaning=f"own scan reduced to {config.scan_sectors} sector minima / max range",
                       vector="scan"))
    return tuple(terms)


class ObservationLayout:
    """Names, bounds and slices of the observation vector: the concatenation of ``terms``.

    ``index[name]`` is the position of a size-1 term (the start of a larger one); ``slices[name]``
    the slice of any term; :meth:`bounds` the float32 low/high arrays with the bounds resolved
    against ``context``.
    """

    def __init__(self, terms: Sequence[ObservationTerm], context: BoundContext | None = None) -> None:
        self.terms = tuple(terms)
        self.context = context or BoundContext()
        names = [t.name for t in self.terms]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigError(f"observation term names must be unique, got {dup} more than once")
        self.slices: dict[str, slice] = {}
        start = 0
        for t in self.terms:
            self.slices[t.name] = slice(start, start + t.size)
            start += t.size
        self.size = start
        self.index: dict[str, int] = {t.name: self.slices[t.name].start for t in self.terms}

    @classmethod
    def default(cls, config: ObservationConfig | None = None, context: BoundContext | None = None
                ) -> ObservationLayout:
        """The default observation's layout for ``config`` (bounds with ``context``)."""
        return cls(default_observation(config or ObservationConfig()), context)

    @property
    def fields(self) -> tuple[tuple[str, float, float, str, str], ...]:
        """``(name, low, high, unit, meaning)`` of the size-1 terms, in order."""
        c = self.context
        return tuple((t.name, c.value(t.low), c.value(t.high), t.unit, t.meaning) for t in self.terms if t.size == 1)

    @property
    def lookahead_slice(self) -> slice:
        """The lookahead coordinates ``x0, y0, x1, y1, ...`` (empty when the observation has none)."""
        return self._vector_slice("lookahead")

    @property
    def scan_slice(self) -> slice:
        return self._vector_slice("scan")

    def _vector_slice(self, source: str) -> slice:
        t = next((t for t in self.terms if t.vector == source), None)
        return self.slices[t.name] if t is not None else slice(self.size, self.size)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        low = np.empty(self.size, dtype=np.float32)
        high = np.empty(self.size, dtype=np.float32)
        c = self.context
        for t in self.terms:
            sl = self.slices[t.name]
            low[sl], high[sl] = c.value(t.low), c.value(t.high)
        return low, high

    def get(self, obs: np.ndarray, name: str) -> float:
        """The named size-1 entry of an observation vector."""
        return float(obs[self.index[name]])

    def markdown(self) -> str:
        """The layout as a Markdown table (index, name, unit, bounds, meaning)."""
        rows = ["| index | name | unit | bounds | meaning |", "|---|---|---|---|---|"]
        c = self.context
        for t in self.terms:
            sl = self.slices[t.name]
            where = str(sl.start) if t.size == 1 else f"{sl.start}-{sl.stop - 1}"
            rows.append(f"| {where} | `{t.name}` | {t.unit} | [{c.value(t.low):g}, {c.value(t.high):g}] | "
                        f"{t.meaning} |")
        return "\n".join(rows)


@dataclass(frozen=True)
class ActionScaler:
    """Maps the normalised action ``a`` in [-1, 1]^2 to the body-velocity command and back:
    ``v = a[0] * max_speed_mps``, ``omega = a[1] * max_yaw_rate_radps``."""

    robot: RobotSpec

    def to_command(self, action: np.ndarray) -> tuple[float, float]:
        a0, a1 = min(max(float(action[0]), -1.0), 1.0), min(max(float(action[1]), -1.0), 1.0)
        return a0 * self.robot.max_speed_mps, a1 * self.robot.max_yaw_rate_radps

    def to_action(self, v_mps: float, omega_radps: float) -> np.ndarray:
        a0 = min(max(v_mps / self.robot.max_speed_mps, -1.0), 1.0)
        a1 = min(max(omega_radps / self.robot.max_yaw_rate_radps, -1.0), 1.0)
        return np.array([a0, a1], dtype=np.float32)
