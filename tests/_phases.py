"""Test helper: the settled part of every Table-1 phase of an episode log."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from platoon_env.task.formation import PAPER_TABLE_1

SETTLE_S = 20.0  # [s] left out after each phase start


def settled_phases(log) -> Iterator[tuple[str, float, float, float, dict[str, np.ndarray], np.ndarray]]:
    """``(agent, start_s, d1, d2, infos, mask)`` for every follower and Table-1 phase, ``mask``
    selecting that phase's steps from ``SETTLE_S`` after its start to its end."""
    ends = [row[0] for row in PAPER_TABLE_1[1:]] + [722.0]
    for k, agent in enumerate(log.agents):
        inf = log.infos[agent]
        t = inf["time_s"]
        for (start, d1, d2), end in zip(PAPER_TABLE_1, ends):
            yield agent, start, d1[k], d2[k], inf, (t > start + SETTLE_S) & (t < end)
