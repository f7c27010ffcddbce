"""The Gymnasium spaces of the envs, built from the task's observation layout."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from platoon_env.task.observation import ObservationLayout

__all__ = ["observation_space", "action_space"]


def observation_space(layout: ObservationLayout) -> spaces.Box:
    """The ``Box`` of one follower's observation (float32, the layout's bounds)."""
    low, high = layout.bounds()
    return spaces.Box(low, high, dtype=np.float32)


def action_space() -> spaces.Box:
    """The ``Box(-1, 1, (2,), float32)`` of one follower's normalised action ``(v, omega)``."""
    return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
