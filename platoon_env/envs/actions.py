"""Actions at the boundary: the one validation and the one residual path every env uses.

An action is the normalised command ``(v, omega)`` in [-1, 1]^2 (scaled by the robot's limits in
the step). :func:`validated_action` checks one agent's action (PettingZoo, AEC, Gymnasium);
:func:`validated_batch` a batch of them (vector envs). A wrong shape or a non-finite value raises
``ValueError`` naming the agent (and the world) and the value; finite values outside [-1, 1] are
clipped. In residual mode a policy's action corrects the paper controller's:
``clip(a_law + scale * a_policy, -1, 1)`` (:func:`combine_residual`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["validated_action", "validated_batch", "real_array", "combine_residual", "check_residual_scale"]


def real_array(what: str, value) -> np.ndarray:
    """``value`` as a float64 array; ``ValueError`` naming ``what`` and the value unless it holds
    ints or floats (complex, bool, string and object arrays are refused)."""
    raw = np.asarray(value)
    if raw.dtype.kind not in "iuf":
        raise ValueError(f"{what} must hold real numbers (ints or floats), got {value!r} (dtype {raw.dtype})")
    return raw.astype(np.float64)


def validated_action(agent: str, action) -> np.ndarray:
    """``action`` as a float64 ``(2,)`` array clipped to [-1, 1]. Raises ``ValueError`` naming the
    agent and the value for a wrong shape, a non-finite value or a value that is not a real number:
    complex, bool, string and object arrays are refused (a bool is not a command, and a complex
    number would silently lose its imaginary part); Python and numpy ints and floats are taken."""
    a = real_array(f"action of {agent!r}", action).reshape(-1)
    if a.shape != (2,):
        raise ValueError(f"action of {agent!r} must have shape (2,), got {np.shape(action)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action of {agent!r} must be finite, got {a.tolist()}")
    return np.clip(a, -1.0, 1.0)


def validated_batch(actions, shape: tuple[int, ...], agents: Sequence[str]) -> np.ndarray:
    """``actions`` as float64 of ``shape`` (worlds x agents x 2), finite, clipped to [-1, 1]; errors
    name the world and the agent (``agents[j]`` is column ``j``)."""
    a = real_array("actions", actions)
    if a.shape != shape:
        raise ValueError(f"actions must have shape {shape} (worlds x learning followers x 2), got "
                         f"{np.shape(actions)}")
    bad = ~np.isfinite(a).all(axis=-1)
    if bad.any():
        e, j = (int(i) for i in np.argwhere(bad.reshape(shape[0], -1))[0])
        raise ValueError(f"action of world {e}, agent {agents[j]!r} must be finite, got "
                         f"{a.reshape(shape[0], -1, 2)[e, j].tolist()}")
    return np.clip(a, -1.0, 1.0)


def combine_residual(base_action: np.ndarray, policy_action: np.ndarray, scale: float) -> np.ndarray:
    """Residual actions ``clip(base + scale * policy, -1, 1)`` as float32 (any shape)."""
    a = np.asarray(base_action, dtype=np.float64) + scale * np.asarray(policy_action, dtype=np.float64)
    return np.clip(a, -1.0, 1.0).astype(np.float32)


def check_residual_scale(residual_scale: float | None) -> float:
    """The residual scale as a float (0: direct control); ValueError unless None or finite >= 0."""
    if residual_scale is not None and not (isinstance(residual_scale, (int, float, np.floating))
                                           and not isinstance(residual_scale, bool)
                                           and np.isfinite(residual_scale) and residual_scale >= 0):
        raise ValueError(f"residual_scale must be None or a finite number >= 0, got {residual_scale!r}")
    return float(residual_scale or 0.0)
