"""Several vector envs as one SB3 ``VecEnv``: the worlds of a training mix (``TrainConfig.mix``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

__all__ = ["MixedVecEnv"]


class MixedVecEnv(VecEnv):
    """Several ``PlatoonVecEnv`` as one SB3 ``VecEnv``: their entries side by side (part 0's first).
    Every part must give observations of the same shape (the same observation layout); their
    platoon sizes may differ."""

    def __init__(self, parts: Sequence[Any], names: Sequence[str]) -> None:
        if not parts or len(parts) != len(names):
            raise ValueError("MixedVecEnv needs one name per part and at least one part")
        space = parts[0].observation_space
        for part, name in zip(parts, names):
            if part.observation_space.shape != space.shape:
                raise ValueError(f"TrainConfig.mix[{name}]: observations of shape {part.observation_space.shape}, "
                                 f"the mix's first part gives {space.shape} (the observation layouts differ)")
        self.parts, self.names = list(parts), list(names)
        self._bounds = np.cumsum([0] + [p.num_envs for p in parts])
        self._world_offsets = np.cumsum([0] + [p.n_worlds for p in parts])
        self.render_mode = None
        super().__init__(int(self._bounds[-1]), space, parts[0].action_space)

    def _split(self, array: np.ndarray) -> list[np.ndarray]:
        return [array[self._bounds[k]:self._bounds[k + 1]] for k in range(len(self.parts))]

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """World ``e`` of the whole mix is reset with ``seed + e`` at the next :meth:`reset`."""
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1)[0])
        return [s for part, first in zip(self.parts, self._world_offsets) for s in part.seed(int(seed) + int(first))]

    def reset(self) -> np.ndarray:
        obs = [part.reset() for part in self.parts]
        self.reset_infos = [info for part in self.parts for info in part.reset_infos]
        return np.concatenate(obs)

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        if actions.shape[0] != self.num_envs:
            raise ValueError(f"actions must have one row per entry ({self.num_envs}), got shape {actions.shape}")
        for part, chunk in zip(self.parts, self._split(actions)):
            part.step_async(chunk)

    def step_wait(self):
        results = [part.step_wait() for part in self.parts]
        self.reset_infos = [info for part in self.parts for info in part.reset_infos]
        obs, rewards, dones = (np.concatenate([r[k] for r in results]) for k in range(3))
        return obs, rewards, dones, [info for r in results for info in r[3]]

    def close(self) -> None:
        for part in self.parts:
            part.close()

    def _entries(self, indices) -> list[tuple[int, int]]:
        """(part, entry within the part) of every index."""
        out = []
        for j in self._get_indices(indices):
            k = int(np.searchsorted(self._bounds, j, side="right") - 1)
            out.append((k, int(j - self._bounds[k])))
        return out

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        if attr_name in self.__dict__ or hasattr(type(self), attr_name):
            return [getattr(self, attr_name)] * len(list(self._get_indices(indices)))
        return [self.parts[k].get_attr(attr_name, [j])[0] for k, j in self._entries(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError(f"MixedVecEnv attributes cannot be set per entry (tried {attr_name!r})")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        raise AttributeError(f"MixedVecEnv has no per-entry env to call {method_name!r} on")

    def env_is_wrapped(self, wrapper_class: type, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
