"""The leader's broadcast channel (wireless LAN in the paper).

Each scan period the leader broadcasts its scan, its odometry pose and its current speed
(§3.1 step 1, eq. (9)'s ``v_t``). The channel delivers each message to each follower after
``latency_scans`` scan periods, or drops it with probability ``loss_probability`` (independently
per follower). Followers then have to do without that scan; the next message carries cumulative
odometry, so nothing else is lost.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from platoon_env.config import CommsSpec

__all__ = ["LeaderBroadcast", "BroadcastChannel"]


@dataclass(frozen=True)
class LeaderBroadcast:
    """One message from the leader."""

    seq: int  # message number, from 0
    stamp_s: float  # [s] time the scan was taken
    ranges_m: np.ndarray  # (n_beams,) the leader's scan
    odom_pose: np.ndarray  # (3,) the leader's odometry pose (x, y, theta) at the scan
    speed_mps: float  # [m/s] the leader's current speed (from its wheel encoders)


class BroadcastChannel:
    """Lossy, delayed one-to-many channel from the leader to ``n_receivers`` followers."""

    def __init__(self, spec: CommsSpec, n_receivers: int) -> None:
        self.spec = spec
        self.n_receivers = n_receivers
        self._queues: list[deque] = [deque() for _ in range(n_receivers)]

    def reset(self) -> None:
        for q in self._queues:
            q.clear()

    def send(self, msg: LeaderBroadcast, rng: np.random.Generator) -> None:
        """Queue ``msg`` for every receiver (each copy may be lost)."""
        p = self.spec.loss_probability
        lost = rng.random(self.n_receivers) < p if p > 0 else np.zeros(self.n_receivers, dtype=bool)
        for k, q in enumerate(self._queues):
            q.append(None if lost[k] else msg)

    def receive(self, receiver: int) -> LeaderBroadcast | None:
        """The message due for ``receiver`` at this scan period (``None`` if lost or not yet due)."""
        q = self._queues[receiver]
        if len(q) <= self.spec.latency_scans:
            return None
        return q.popleft()
