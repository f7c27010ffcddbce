"""Scenario objects: what an episode is (map, leader route and speed, duration, formation schedule)
and which of it is drawn anew every episode.

A :class:`Scenario` is a named family of episodes; :meth:`Scenario.build` draws one episode's
:class:`Setup` from the world's generator (the episode's scenario stream). Most scenarios are a
:class:`RouteScenario`: a map (a built-in one by name, a ROS ``map.yaml`` file or an
:class:`~platoon_env.maps.OccupancyMap`), the leader's waypoints, its speed, the formation — any of
them a :mod:`sampler <platoon_env.task.scenarios.samplers>`. A scenario whose every field is fixed
is built once and shared by every world.

The platoon starts at rest, lined up on the first straight of the route: the leader at arc length
``start_s_m``, follower ``k`` at its initial gap behind it and its initial offset beside it.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from platoon_env.config import ConfigError
from platoon_env.control.path import PathSamples, fillet_polyline
from platoon_env.maps.builtin import BUILTIN_MAPS, builtin_map, builtin_route
from platoon_env.maps.grid import OccupancyMap
from platoon_env.maps.ros import load_ros_map
from platoon_env.task.formation import FormationSchedule, column_schedule, paper_schedule
from platoon_env.task.scenarios.samplers import Sampler, sample

__all__ = ["Scenario", "Setup", "RouteScenario", "route_from_waypoints", "ROUTE_FILLET_RADIUS_M",
           "ROUTE_SAMPLE_SPACING_M", "START_MARGIN_M"]

ROUTE_FILLET_RADIUS_M = 2.0  # [m] radius of the leader's turns at route corners
ROUTE_SAMPLE_SPACING_M = 0.05  # [m]
START_MARGIN_M = 1.0  # [m] free route behind the last follower at the start
END_MARGIN_M = 1.0  # [m] an open route's episode ends this far before its end


@dataclass(frozen=True, eq=False)
class Setup:
    """One episode's scenario, as drawn. ``route`` is the leader's path (a loop is unrolled for
    enough laps)."""

    name: str
    occ_map: OccupancyMap
    route: PathSamples
    leader_speed_mps: float
    duration_s: float
    schedule: FormationSchedule
    start_s_m: float
    closed_route: bool

    @property
    def n_followers(self) -> int:
        return self.schedule.n_followers

    def initial_poses(self) -> np.ndarray:
        """True initial poses ``(1 + n, 3)``: the leader, then the followers at their first set-points."""
        d1, d2 = self.schedule.setpoints(0.0)
        s = np.concatenate([[self.start_s_m], self.start_s_m - d2])
        if s[-1] < 0:
            raise ValueError(f"scenario {self.name!r}: the route is too short behind the start for gap {d2.max()}")
        xy = self.route.point_at(s)
        hd = self.route.heading_at(s)
        off = np.concatenate([[0.0], d1])
        xy[:, 0] -= off * np.sin(hd)
        xy[:, 1] += off * np.cos(hd)
        return np.column_stack([xy, hd])


class Scenario:
    """A named family of episodes. Subclasses set ``name`` and ``n_followers`` (the default platoon
    size) and implement :meth:`build`; ``randomized`` says whether :meth:`build` draws anything (a
    fixed scenario is built once and shared by every world)."""

    name: str = "scenario"
    n_followers: int = 2

    @property
    def randomized(self) -> bool:
        return True

    def build(self, rng: np.random.Generator, n_followers: int | None = None) -> Setup:  # pragma: no cover
        raise NotImplementedError


def route_from_waypoints(waypoints: np.ndarray, closed: bool, speed_mps: float, duration_s: float,
                         start_s_m: float, fillet_radius_m: float = ROUTE_FILLET_RADIUS_M) -> PathSamples:
    """The leader's route through ``waypoints`` with rounded corners; a closed route is unrolled
    for as many laps as the episode needs."""
    laps = 1
    if closed:
        one = fillet_polyline(waypoints, fillet_radius_m, ROUTE_SAMPLE_SPACING_M, True, 1)
        needed = start_s_m + speed_mps * duration_s + 5.0
        laps = max(1, int(math.ceil(needed / one.length_m)))
        if laps == 1:
            return one
    return fillet_polyline(waypoints, fillet_radius_m, ROUTE_SAMPLE_SPACING_M, closed, laps)


def start_arc_length(schedule: FormationSchedule) -> float:
    """Where the leader starts on its route: behind it room for the first phase's gaps."""
    return float(max(schedule.phases[0].d2_m)) + START_MARGIN_M


_ROS_MAPS: dict[tuple[str, float], OccupancyMap] = {}


def _load_map(spec: Any) -> OccupancyMap:
    if isinstance(spec, OccupancyMap):
        return spec
    if isinstance(spec, (str, os.PathLike)):
        text = os.fspath(spec)
        if text in BUILTIN_MAPS:
            return builtin_map(text)
        path = Path(text)
        if path.suffix in (".yaml", ".yml"):
            key = (str(path.resolve()), path.stat().st_mtime if path.exists() else 0.0)
            if key not in _ROS_MAPS:
                _ROS_MAPS[key] = load_ros_map(path)
            return _ROS_MAPS[key]
    raise ConfigError(f"RouteScenario.map must be a built-in map name {BUILTIN_MAPS}, a ROS map .yaml file or an "
                      f"OccupancyMap, got {spec!r}")


@dataclass(frozen=True)
class RouteScenario(Scenario):
    """The leader drives ``route`` on ``map``; the followers keep ``formation``.

    Args:
        name: the name it is registered and run by.
        map: a built-in map name, a ROS map_server ``.yaml`` file or an ``OccupancyMap``.
        route: the map's built-in route by name, or the leader's waypoints ``[(x, y), ...]`` [m]
            (corners rounded with ``fillet_radius_m``).
        closed: whether the waypoints form a loop (None: the built-in route's own; False for
            waypoints); a loop is driven for as many laps as ``duration_s`` needs.
        leader_speed_mps: the leader's speed [m/s].
        duration_s: the episode's length [s]; None: until the leader is ``END_MARGIN_M`` before the
            end of an open route.
        formation: ``"paper"`` (Table 1, continued for more followers), ``"column"`` (one file
            ``column_gap_m`` apart), a :class:`FormationSchedule`, or a function
            ``n_followers -> FormationSchedule``.
        column_gap_m: the gap between followers of a column [m].
        n_followers: the default platoon size.
        fillet_radius_m: radius of the leader's turns at the route's corners [m].

    Every field but ``name`` and ``n_followers`` may be a sampler (drawn per episode, in the order
    of the fields).
    """

    name: str
    map: Any = "lab"
    route: Any = "default"
    closed: bool | None = None
    leader_speed_mps: Any = 0.15
    duration_s: Any = None
    formation: Any = "column"
    column_gap_m: Any = 1.5
    n_followers: int = 2
    fillet_radius_m: Any = ROUTE_FILLET_RADIUS_M

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or ":" in self.name:
            raise ConfigError(f"RouteScenario.name must be a non-empty string without ':', got {self.name!r}")
        if isinstance(self.n_followers, bool) or not isinstance(self.n_followers, int) or self.n_followers < 1:
            raise ConfigError(f"RouteScenario.n_followers must be an integer >= 1, got {self.n_followers!r}")
        if not isinstance(self.map, Sampler):
            _load_map(self.map)
        if not isinstance(self.route, (str, Sampler)):
            pts = np.asarray(self.route, dtype=float)
            if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2 or not np.all(np.isfinite(pts)):
                raise ConfigError(f"RouteScenario.route must be a built-in route name or finite (x, y) waypoints "
                                  f"(at least 2), got {self.route!r}")
            object.__setattr__(self, "route", tuple(map(tuple, pts.tolist())))
        if self.closed is not None and not isinstance(self.closed, bool):
            raise ConfigError(f"RouteScenario.closed must be None or a bool, got {self.closed!r}")
        for name in ("leader_speed_mps", "column_gap_m", "fillet_radius_m"):
            value = getattr(self, name)
            low = value.bounds()[0] if isinstance(value, Sampler) else value
            if isinstance(low, bool) or not isinstance(low, (int, float)) or not math.isfinite(low) or low <= 0:
                raise ConfigError(f"RouteScenario.{name} must be a positive number or a sampler of them, got "
                                  f"{value!r}")
        d = self.duration_s
        if d is not None:
            low = d.bounds()[0] if isinstance(d, Sampler) else d
            if isinstance(low, bool) or not isinstance(low, (int, float)) or not math.isfinite(low) or low <= 0:
                raise ConfigError(f"RouteScenario.duration_s must be None, a positive number or a sampler, got {d!r}")
        f = self.formation
        if not (f in ("paper", "column") or isinstance(f, (FormationSchedule, Sampler)) or callable(f)):
            raise ConfigError(f"RouteScenario.formation must be 'paper', 'column', a FormationSchedule or a "
                              f"function n_followers -> FormationSchedule, got {f!r}")

    @property
    def randomized(self) -> bool:
        return any(isinstance(getattr(self, fl.name), Sampler) for fl in fields(self))

    def _schedule(self, formation: Any, gap_m: float, n: int) -> FormationSchedule:
        if formation == "paper":
            schedule = paper_schedule()
            return schedule.with_followers(n) if n != schedule.n_followers else schedule
        if formation == "column":
            return column_schedule(n, gap_m)
        schedule = formation if isinstance(formation, FormationSchedule) else formation(n)
        if not isinstance(schedule, FormationSchedule):
            raise ConfigError(f"scenario {self.name!r}: formation({n}) must return a FormationSchedule, got "
                              f"{schedule!r}")
        return schedule.with_followers(n) if schedule.n_followers != n else schedule

    def build(self, rng: np.random.Generator, n_followers: int | None = None) -> Setup:
        n = int(n_followers or self.n_followers)
        drawn = {fl.name: sample(getattr(self, fl.name), rng) for fl in fields(self)}
        occ = _load_map(drawn["map"])
        route_spec = drawn["route"]
        if isinstance(route_spec, str):
            waypoints, closed = builtin_route(occ.name, route_spec)
            closed = closed if self.closed is None else self.closed
        else:
            waypoints, closed = np.asarray(route_spec, dtype=float), bool(self.closed)
        schedule = self._schedule(drawn["formation"], float(drawn["column_gap_m"]), n)
        start = start_arc_length(schedule)
        speed = float(drawn["leader_speed_mps"])
        duration = drawn["duration_s"]
        if duration is None and closed:
            raise ConfigError(f"scenario {self.name!r}: a closed route needs duration_s")
        route = route_from_waypoints(waypoints, closed, speed, 1e9 if duration is None else float(duration), start,
                                     float(drawn["fillet_radius_m"]))
        if duration is None:
            duration = (route.length_m - start - END_MARGIN_M) / speed
            if duration <= 0:
                raise ConfigError(f"scenario {self.name!r}: the route ({route.length_m:.1f} m) is too short for the "
                                  f"platoon's start ({start:.1f} m)")
        return Setup(self.name, occ, route, speed, float(duration), schedule, start, closed)
