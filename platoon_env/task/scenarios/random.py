"""``random``: a procedural corridor-loop floor drawn from the episode's seed
(:func:`platoon_env.maps.generate_map`), a random leader speed in [0.1, 0.25) m/s and a random
formation schedule (a new phase every 30-60 s: gaps 1.5-2.5 m then 1.3-2 m apart, offsets of up to
1 m), 120 s."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from platoon_env.maps.procedural import generate_map
from platoon_env.task.formation import FormationPhase, FormationSchedule
from platoon_env.task.scenarios.base import Scenario, Setup, route_from_waypoints, start_arc_length

__all__ = ["ProceduralScenario", "RANDOM"]

OFFSETS_M = (-1.0, -0.5, 0.0, 0.0, 0.5, 1.0)  # [m] the offsets a phase draws from (0 twice as often)


@dataclass(frozen=True)
class ProceduralScenario(Scenario):
    """A new procedural map, leader speed and formation every episode (see the module docstring)."""

    name: str = "random"
    duration_s: float = 120.0
    n_followers: int = 2

    def build(self, rng: np.random.Generator, n_followers: int | None = None) -> Setup:
        n = int(n_followers or self.n_followers)
        occ_map, waypoints, closed = generate_map(rng)
        speed = float(rng.uniform(0.1, 0.25))
        phases = []
        t = 0.0
        while t < self.duration_s:
            spacing = float(rng.uniform(1.3, 2.0))
            first = float(rng.uniform(1.5, 2.5))
            d2 = tuple(first + spacing * k for k in range(n))
            d1 = tuple(float(rng.choice(OFFSETS_M)) if t > 0 else 0.0 for _ in range(n))
            phases.append(FormationPhase(t, d1, d2))
            t += float(rng.uniform(30.0, 60.0))
        schedule = FormationSchedule(tuple(phases))
        start = start_arc_length(schedule)
        route = route_from_waypoints(waypoints, closed, speed, self.duration_s, start)
        return Setup(self.name, occ_map, route, speed, self.duration_s, schedule, start, closed)


RANDOM = ProceduralScenario()
