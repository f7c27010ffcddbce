"""The paper's laser SLAM pose estimator (§3), independent of the simulator and of PettingZoo.

* :mod:`.config` — :class:`SlamConfig` (paper defaults), :func:`preset` (``"paper"``, ``"improved"``);
* :mod:`.scan` — :class:`ScanGeometry`, reading classification, scan → robot-frame points;
* :mod:`.measurement` — measurement maps (LMM / FMM), eq. (1);
* :mod:`.matching` — correlation λ, eqs. (2)-(5), random candidates, :func:`match_scan`;
* :mod:`.envmap` — the environmental map, Bayes update eqs. (6)-(7), clamped log-odds, auto-growing;
* :mod:`.tracker` — prediction + matching of one robot's pose (and the improved preset's recovery search);
* :mod:`.refinement` — ICP refinement against the EM's hit centroids (improved preset, beyond the paper);
* :mod:`.estimators` — :class:`ScanMatcherSLAM` (one robot), :class:`FollowerSLAM` (§3.1, five steps);
* :mod:`.carmen`, :mod:`.logrun` — real CARMEN logs, ``platoon slam-log``;
* :mod:`.fused` — one GIL-free compiled call per update of both estimators (same results as the
  Python path of :mod:`.tracker` / :mod:`.matching` / :mod:`.envmap`, which ``sampling="gaussian"``
  still uses);
* :mod:`.kernels` — the numba hot loops; :mod:`.synthetic` — a tiny ray caster for tests/benchmarks.

Heavy modules are imported on first use so that ``platoon_env.config`` stays light.
"""

from __future__ import annotations

import importlib

import platoon_env.config  # noqa: F401  (first: it imports slam.config itself; the other order is a cycle)
from platoon_env.slam.config import PRESETS, SlamConfig, preset

__all__ = [
    "SlamConfig", "PRESETS", "preset",
    "ScanGeometry", "MeasurementMap", "build_measurement_map", "EnvironmentalMap",
    "correlation", "match_scan", "MatchResult",
    "ScanMatcherSLAM", "SlamStep", "FollowerSLAM", "FollowerUpdate",
    "read_carmen_log", "read_reference_poses", "run_log", "compare_trajectories",
]

_LAZY = {
    "ScanGeometry": "scan", "MeasurementMap": "measurement", "build_measurement_map": "measurement",
    "EnvironmentalMap": "envmap", "correlation": "matching", "match_scan": "matching",
    "MatchResult": "matching", "ScanMatcherSLAM": "estimators", "SlamStep": "estimators",
    "FollowerSLAM": "estimators", "FollowerUpdate": "estimators", "read_carmen_log": "carmen",
    "read_reference_poses": "carmen", "run_log": "logrun", "compare_trajectories": "logrun",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(f"platoon_env.slam.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'platoon_env.slam' has no attribute {name!r}")
