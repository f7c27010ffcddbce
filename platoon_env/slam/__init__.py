"""The paper's laser SLAM pose estimator (§3), independent of the simulator and of PettingZoo.

* :mod:`.config` — :class:`SlamConfig` (paper defaults, one frozen dataclass per stage), :func:`preset`
  (``"paper"``, ``"improved"``, ``"full"``);
* :mod:`.scan` — :class:`ScanGeometry`, reading classification, scan → robot-frame points;
* :mod:`.measurement` — measurement maps (LMM / FMM), eq. (1);
* :mod:`.matching` — correlation λ, eqs. (2)-(5), the candidates' Halton points, :class:`MatchResult`;
* :mod:`.envmap` — the environmental map, Bayes update eqs. (6)-(7), clamped log-odds, auto-growing;
* :mod:`.estimators` — :class:`ScanMatcherSLAM` (one robot), :class:`FollowerSLAM` (§3.1, five steps);
* :mod:`.fused` — the update of both estimators as one GIL-free compiled call: prediction, candidate
  search, guard, recovery, ICP refinement, EM merge;
* :mod:`.submaps`, :mod:`.correlative`, :mod:`.posegraph` — the correlative front end of the
  ``"full"`` preset (one robot: submaps, loop closure);
* :mod:`.carmen`, :mod:`.logrun` — real CARMEN logs, ``platoon slam-log``;
* :mod:`.kernels` — the numba loops of scans and measurement maps; :mod:`.synthetic` — a tiny ray
  caster for tests and benchmarks.

Heavy modules are imported on first use so that ``platoon_env.config`` stays light.
"""

from __future__ import annotations

import importlib

import platoon_env.config  # noqa: F401  (first: it imports slam.config itself; the other order is a cycle)
from platoon_env.slam.config import PRESETS, SlamConfig, preset

__all__ = [
    "SlamConfig", "PRESETS", "preset",
    "ScanGeometry", "MeasurementMap", "build_measurement_map", "EnvironmentalMap",
    "correlation", "MatchResult",
    "ScanMatcherSLAM", "SlamStep", "FollowerSLAM", "FollowerUpdate",
    "read_carmen_log", "read_reference_poses", "run_log", "compare_trajectories",
]

_LAZY = {
    "ScanGeometry": "scan", "MeasurementMap": "measurement", "build_measurement_map": "measurement",
    "EnvironmentalMap": "envmap", "correlation": "matching", "MatchResult": "matching",
    "ScanMatcherSLAM": "estimators", "SlamStep": "estimators", "FollowerSLAM": "estimators",
    "FollowerUpdate": "estimators", "read_carmen_log": "carmen",
    "read_reference_poses": "carmen", "run_log": "logrun", "compare_trajectories": "logrun",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(f"platoon_env.slam.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'platoon_env.slam' has no attribute {name!r}")
