"""Trivial reference policies (for tests and as lower bounds in evaluations)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

__all__ = ["RandomPolicy", "ZeroPolicy"]


class RandomPolicy:
    """Uniform random actions in [-1, 1]^2 from an explicit generator."""

    def __init__(self, rng: np.random.Generator | None = None) -> None:
        self.rng = rng if rng is not None else np.random.default_rng()

    def reset(self) -> None:
        pass

    def act(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {a: self.rng.uniform(-1.0, 1.0, size=2).astype(np.float32) for a in observations}


class ZeroPolicy:
    """Stands still."""

    def reset(self) -> None:
        pass

    def act(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {a: np.zeros(2, dtype=np.float32) for a in observations}
