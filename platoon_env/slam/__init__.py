"""The paper's laser SLAM pose estimator (§3): measurement maps (eq. 1), correlation matching
(eqs. 2-5), the Bayes-filtered environmental map (eqs. 6-7) and the estimators built on them.

Nothing here knows about the simulator or PettingZoo.
"""

from platoon_env.slam.config import PRESETS, SlamConfig, preset

__all__ = ["SlamConfig", "PRESETS", "preset"]
