"""Scalar SE(2) helpers for single poses on the per-scan hot path.

Same conventions and results as :mod:`platoon_env.util.geometry` (angles wrapped to ``(-pi, pi]``),
without numpy's per-call overhead.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["wrap", "relative3", "compose3"]

_TWO_PI = 2.0 * math.pi


def wrap(angle: float) -> float:
    """``angle`` [rad] wrapped to ``(-pi, pi]``."""
    a = math.remainder(angle, _TWO_PI)
    return math.pi if a == -math.pi else a


def relative3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``⊖a ⊕ b``: pose ``b`` in the frame of pose ``a`` (an odometry increment)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, wrap(b[2] - a[2])])


def compose3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a ⊕ b``: pose ``b`` given in the frame of ``a``, in ``a``'s parent frame."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], wrap(a[2] + b[2])])
