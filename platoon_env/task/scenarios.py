"""Named scenarios: map, leader route and speed, duration, formation schedule.

``"paper"`` is the paper's experiment (§5): the indoor lab loop, leader at 0.15 m/s for 722 s,
two followers with the formation of Table 1. The others exist for variety and for training:

=============  ===========================================================================
name           what it is
=============  ===========================================================================
``paper``      lab floor loop, 0.15 m/s, 722 s, Table 1 (2 followers; more continue the column)
``corridor``   long straight corridor, 0.2 m/s, to its end, followers in a column 1.5 m apart
``office``     office hallways loop, 0.15 m/s, 300 s, column with an offset phase
``random``     a procedural corridor-loop map drawn from the episode's seed, random leader
               speed (0.1-0.25 m/s) and a random formation schedule, 120 s
=============  ===========================================================================

The platoon starts at rest, lined up on the first straight of the route: the leader at arc length
``start_s_m``, follower ``k`` at its initial gap behind it and its initial offset beside it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from platoon_env.control.path import PathSamples, fillet_polyline
from platoon_env.maps.builtin import builtin_map, builtin_route
from platoon_env.maps.grid import OccupancyMap
from platoon_env.maps.procedural import generate_map
from platoon_env.task.formation import (
    PAPER_DURATION_S,
    FormationPhase,
    FormationSchedule,
    column_schedule,
    paper_schedule,
)

__all__ = ["Scenario", "SCENARIOS", "make_scenario", "ROUTE_FILLET_RADIUS_M"]

ROUTE_FILLET_RADIUS_M = 2.0  # [m] radius of the leader's turns at route corners
ROUTE_SAMPLE_SPACING_M = 0.05  # [m]
START_MARGIN_M = 1.0  # [m] free route behind the last follower at the start


@dataclass(frozen=True, eq=False)
class Scenario:
    """One episode's task. ``route`` is the leader's path (a loop is unrolled for enough laps)."""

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


def _route(map_name: str, speed_mps: float, duration_s: float, start_s_m: float,
           route_name: str = "default") -> tuple[PathSamples, bool]:
    waypoints, closed = builtin_route(map_name, route_name)
    return _route_from_waypoints(waypoints, closed, speed_mps, duration_s, start_s_m), closed


def _route_from_waypoints(waypoints: np.ndarray, closed: bool, speed_mps: float, duration_s: float,
                          start_s_m: float) -> PathSamples:
    laps = 1
    if closed:
        one = fillet_polyline(waypoints, ROUTE_FILLET_RADIUS_M, ROUTE_SAMPLE_SPACING_M, True, 1)
        needed = start_s_m + speed_mps * duration_s + 5.0
        laps = max(1, int(math.ceil(needed / one.length_m)))
        if laps == 1:
            return one
    return fillet_polyline(waypoints, ROUTE_FILLET_RADIUS_M, ROUTE_SAMPLE_SPACING_M, closed, laps)


def _start_s(schedule: FormationSchedule) -> float:
    return float(max(p.d2_m[-1] for p in schedule.phases[:1])) + START_MARGIN_M


def _paper(rng: np.random.Generator, n_followers: int | None) -> Scenario:
    schedule = paper_schedule()
    if n_followers is not None:
        schedule = schedule.with_followers(n_followers)
    start = _start_s(schedule)
    route, closed = _route("lab", 0.15, PAPER_DURATION_S, start)
    return Scenario("paper", builtin_map("lab"), route, 0.15, PAPER_DURATION_S, schedule, start, closed)


def _corridor(rng: np.random.Generator, n_followers: int | None) -> Scenario:
    schedule = column_schedule(n_followers or 2, 1.5)
    start = _start_s(schedule)
    speed = 0.2
    route, closed = _route("corridor", speed, 1e9, start)
    duration = (route.length_m - start - 1.0) / speed
    return Scenario("corridor", builtin_map("corridor"), route, speed, duration, schedule, start, closed)


def _office(rng: np.random.Generator, n_followers: int | None) -> Scenario:
    n = n_followers or 2
    base = column_schedule(n, 1.5).phases[0]
    phases = (base,
              FormationPhase(120.0, tuple(0.5 * (-1) ** k for k in range(n)), base.d2_m),
              FormationPhase(200.0, base.d1_m, tuple(2.0 * (k + 1) for k in range(n))))
    schedule = FormationSchedule(phases)
    start = _start_s(schedule)
    route, closed = _route("office", 0.15, 300.0, start)
    return Scenario("office", builtin_map("office"), route, 0.15, 300.0, schedule, start, closed)


def _random(rng: np.random.Generator, n_followers: int | None) -> Scenario:
    n = n_followers or 2
    occ_map, waypoints, closed = generate_map(rng)
    duration = 120.0
    speed = float(rng.uniform(0.1, 0.25))
    phases = []
    t = 0.0
    while t < duration:
        spacing = float(rng.uniform(1.3, 2.0))
        first = float(rng.uniform(1.5, 2.5))
        d2 = tuple(first + spacing * k for k in range(n))
        d1 = tuple(float(rng.choice([-1.0, -0.5, 0.0, 0.0, 0.5, 1.0])) if t > 0 else 0.0 for _ in range(n))
        phases.append(FormationPhase(t, d1, d2))
        t += float(rng.uniform(30.0, 60.0))
    schedule = FormationSchedule(tuple(phases))
    start = _start_s(schedule)
    route = _route_from_waypoints(waypoints, closed, speed, duration, start)
    return Scenario("random", occ_map, route, speed, duration, schedule, start, closed)


#: name -> factory(rng, n_followers or None) -> Scenario
SCENARIOS: dict[str, Callable[[np.random.Generator, int | None], Scenario]] = {
    "paper": _paper,
    "corridor": _corridor,
    "office": _office,
    "random": _random,
}


def make_scenario(name: str, rng: np.random.Generator, n_followers: int | None = None) -> Scenario:
    """Build scenario ``name``; only ``"random"`` draws from ``rng``."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; choose one of {tuple(SCENARIOS)}")
    return SCENARIOS[name](rng, n_followers)
