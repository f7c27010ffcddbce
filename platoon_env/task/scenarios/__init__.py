"""Scenarios by name: the built-in ones and yours.

=============  ===========================================================================
name           what it is
=============  ===========================================================================
``paper``      lab floor loop, 0.15 m/s, 722 s, Table 1 (2 followers; more continue the column)
``corridor``   long straight corridor, 0.2 m/s, to its end, followers in a column 1.5 m apart
``office``     office hallways loop, 0.15 m/s, 300 s, column with an offset phase
``random``     a procedural corridor-loop map drawn from the episode's seed, random leader
               speed (0.1-0.25 m/s) and a random formation schedule, 120 s
=============  ===========================================================================

Your own scenario runs by name everywhere a built-in one runs (``EnvConfig(scenario=...)``,
``platoon train --scenario ...``, the vector envs) once it is registered::

    from platoon_env.task.scenarios import RouteScenario, register_scenario, uniform

    register_scenario(RouteScenario("my_lab", map="my_lab.yaml", route=[(1, 1), (20, 1), (20, 8), (1, 8)],
                                    closed=True, duration_s=300.0, leader_speed_mps=uniform(0.1, 0.2)))

A name is found, in this order: among the registered scenarios; among the entry points of the
group ``platoon_env.scenarios`` of the installed packages (``my_lab = "mypkg.scenarios:MY_LAB"``,
loaded on first use); or, as ``"module:attr"``, by importing it. Processes that only get the name
(Ray workers, ``platoon`` commands) find a scenario through the last two, or ``platoon --import
MODULE`` importing the module that registers it.
"""

from __future__ import annotations

from importlib import metadata
from typing import Any

import numpy as np

from platoon_env.config import ConfigError
from platoon_env.config._validate import imported_instance
from platoon_env.task.scenarios.base import (
    ROUTE_FILLET_RADIUS_M,
    RouteScenario,
    Scenario,
    Setup,
    route_from_waypoints,
)
from platoon_env.task.scenarios.corridor import CORRIDOR
from platoon_env.task.scenarios.office import OFFICE
from platoon_env.task.scenarios.paper import PAPER
from platoon_env.task.scenarios.random import RANDOM, ProceduralScenario
from platoon_env.task.scenarios.samplers import Sampler, choice, integers, normal, uniform

__all__ = ["Scenario", "Setup", "RouteScenario", "ProceduralScenario", "register_scenario", "get_scenario",
           "scenario_names", "make_scenario", "Sampler", "uniform", "choice", "normal", "integers",
           "route_from_waypoints", "ROUTE_FILLET_RADIUS_M", "ENTRY_POINT_GROUP", "BUILTIN_SCENARIOS"]

ENTRY_POINT_GROUP = "platoon_env.scenarios"
BUILTIN_SCENARIOS = ("paper", "corridor", "office", "random")
_REGISTRY: dict[str, Scenario] = {s.name: s for s in (PAPER, CORRIDOR, OFFICE, RANDOM)}


def register_scenario(scenario: Scenario | str, *, replace: bool = False) -> Any:
    """Register ``scenario`` under its name and return it. As a decorator, ``@register_scenario(NAME)``
    registers what the decorated function (called once, with no arguments) or class returns /
    builds, under ``NAME``. A built-in name, or a taken one without ``replace``, is refused."""
    if isinstance(scenario, str):
        name = scenario

        def decorate(factory: Any) -> Any:
            made = factory() if callable(factory) else factory
            if not isinstance(made, Scenario):
                raise ConfigError(f"register_scenario({name!r}): the decorated object must make a Scenario, got "
                                  f"{made!r}")
            if made.name != name:
                raise ConfigError(f"register_scenario({name!r}): the scenario is named {made.name!r}")
            register_scenario(made, replace=replace)
            return factory

        return decorate
    if not isinstance(scenario, Scenario):
        raise ConfigError(f"register_scenario takes a Scenario (e.g. RouteScenario(...)), got {scenario!r}")
    name = scenario.name
    if not isinstance(name, str) or not name or ":" in name:
        raise ConfigError(f"a scenario's name must be a non-empty string without ':', got {name!r}")
    if name in BUILTIN_SCENARIOS:
        raise ConfigError(f"register_scenario: {name!r} is a built-in scenario; choose another name")
    if name in _REGISTRY and _REGISTRY[name] != scenario and not replace:
        raise ConfigError(f"register_scenario: a scenario named {name!r} is registered already (replace=True "
                          "replaces it)")
    _REGISTRY[name] = scenario
    return scenario


def _from_entry_points(name: str) -> Scenario | None:
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.name != name:
            continue
        obj = ep.load()
        if isinstance(obj, type) and issubclass(obj, Scenario):
            obj = obj()
        elif callable(obj) and not isinstance(obj, Scenario):
            obj = obj()
        if not isinstance(obj, Scenario):
            raise ConfigError(f"entry point {ENTRY_POINT_GROUP}:{name} = {ep.value!r} is not a Scenario")
        _REGISTRY.setdefault(name, obj)
        return _REGISTRY[name]
    return None


def _from_import_path(path: str) -> Scenario:
    return imported_instance("EnvConfig.scenario", path, Scenario)


def get_scenario(spec: Scenario | str) -> Scenario:
    """The scenario ``spec`` names (see the module docstring for where names are looked up), or
    ``spec`` itself when it is a :class:`Scenario`."""
    if isinstance(spec, Scenario):
        return spec
    if not isinstance(spec, str) or not spec:
        raise ConfigError(f"EnvConfig.scenario must be a scenario name or a Scenario, got {spec!r}")
    if spec in _REGISTRY:
        return _REGISTRY[spec]
    if ":" in spec:
        return _from_import_path(spec)
    found = _from_entry_points(spec)
    if found is None:
        raise ConfigError(f"EnvConfig.scenario must be one of {scenario_names()} (or a registered scenario, an "
                          f"entry point of {ENTRY_POINT_GROUP!r}, 'module:attr'), got {spec!r}")
    return found


def scenario_names() -> tuple[str, ...]:
    """The registered names (built-in first)."""
    return tuple(_REGISTRY)


def make_scenario(spec: Scenario | str, rng: np.random.Generator, n_followers: int | None = None) -> Setup:
    """One episode of scenario ``spec``: ``get_scenario(spec).build(rng, n_followers)``."""
    return get_scenario(spec).build(rng, n_followers)
