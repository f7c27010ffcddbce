"""The one converter from the batch's per-step arrays to the ``info`` every env API returns.

``info[agent]`` holds the record fields marked for info (:data:`platoon_env.task.record.INFO_FIELDS`,
flags as bool), ``reward_terms`` (each reward term's weighted value this step, by name; their sum is
the reward) and ``ended_by`` (the rule that ended the follower's episode at this step, "" while it
runs). PettingZoo and Gymnasium's single env get one dict per agent, SB3 a list of dicts, and
Gymnasium's vector env dicts of arrays with the ``_key`` masks.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from platoon_env.task.record import INDEX, INFO_FIELDS, RECORD_FIELDS

__all__ = ["InfoConverter"]


class InfoConverter:
    """Info dicts / arrays of one task (its reward-term and rule names)."""

    def __init__(self, reward_names: tuple[str, ...], rule_names: tuple[str, ...]) -> None:
        self.reward_names = tuple(reward_names)
        self.rule_names = tuple(rule_names)
        self._columns = np.array([INDEX[k] for k in INFO_FIELDS], dtype=np.int64)
        self._flag = tuple(RECORD_FIELDS[INDEX[k]].flag for k in INFO_FIELDS)

    @classmethod
    def for_core(cls, core: Any) -> InfoConverter:
        return cls(core.plan.reward_names, core.plan.rule_names)

    def _ended(self, index: int) -> str:
        return self.rule_names[index] if index >= 0 else ""

    def dicts(self, record: np.ndarray, terms: np.ndarray, ended_by: np.ndarray) -> list[dict[str, Any]]:
        """One dict per row of ``record (N, K)``, ``terms (N, T)``, ``ended_by (N,)``."""
        rows = record[:, self._columns].tolist()
        term_rows = terms.tolist()
        flags = self._flag
        out = []
        for row, t, ended in zip(rows, term_rows, ended_by.tolist()):
            d = {k: (bool(v) if fl else v) for k, v, fl in zip(INFO_FIELDS, row, flags)}
            d["reward_terms"] = dict(zip(self.reward_names, t))
            d["ended_by"] = self._ended(ended)
            out.append(d)
        return out

    def one(self, record: np.ndarray, terms: np.ndarray, ended_by: int) -> dict[str, Any]:
        """The dict of one follower (``record (K,)``, ``terms (T,)``)."""
        return self.dicts(record[None], terms[None], np.array([ended_by]))[0]

    def arrays(self, record: np.ndarray, terms: np.ndarray, ended_by: np.ndarray,
               mask: np.ndarray) -> dict[str, Any]:
        """Gymnasium vector infos ``{key: (N,) array, "_key": mask}`` (``reward_terms`` a nested dict
        of the same form) from ``record (N, K)``, ``terms (N, T)``, ``ended_by (N,)``."""
        out: dict[str, Any] = {}
        for k, i, fl in zip(INFO_FIELDS, self._columns, self._flag):
            col = record[:, i]
            out[k] = col != 0.0 if fl else col.copy()
            out[f"_{k}"] = mask.copy()
        nested: dict[str, Any] = {}
        for j, name in enumerate(self.reward_names):
            nested[name] = terms[:, j].copy()
            nested[f"_{name}"] = mask.copy()
        out["reward_terms"] = nested
        out["_reward_terms"] = mask.copy()
        out["ended_by"] = np.array([self._ended(int(i)) for i in ended_by], dtype=object)
        out["_ended_by"] = mask.copy()
        return out
